/* test_plant.c - replay Python-generated vectors for saturation (2) and the ZOH step. */
#include "flexbeam.h"
#include "vectors.h"

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "vectors";
    int failures = 0;
    long count, k, i, cases, n;
    double *v = read_vectors(dir, "saturate.bin", &count);
    cases = (long)v[0];
    CHECK(count == 1 + 3 * cases, "saturate.bin has %ld doubles", count);
    for (k = 0; k < cases; ++k) {
        const double *c = v + 1 + 3 * k;
        double got = flexbeam_saturate(c[0], c[1]);
        CHECK(got == c[2], "saturate case %ld: got %a want %a", k, got, c[2]);
    }
    free(v);

    v = read_vectors(dir, "propagate.bin", &count);
    n = (long)v[0];
    cases = (long)v[1];
    {
        const long stride = n * n + n + 1 + 2 * n;
        double x[FLEXBEAM_MAX_STATES];
        CHECK(count == 2 + cases * stride, "propagate.bin has %ld doubles", count);
        for (k = 0; k < cases; ++k) {
            const double *c = v + 2 + k * stride;
            const double *Ad = c, *Bd = c + n * n, *x0 = c + n * n + n + 1, *x1 = x0 + n;
            memcpy(x, x0, (size_t)n * sizeof(double));
            CHECK(flexbeam_propagate((int)n, Ad, Bd, c[n * n + n], x) == FLEXBEAM_OK, "status");
            for (i = 0; i < n; ++i) {
                CHECK(close_enough(x[i], x1[i], 1e-13, 1e-300), "propagate case %ld x[%ld]: %a vs %a",
                      k, i, x[i], x1[i]);
            }
        }
        CHECK(flexbeam_propagate(0, v, v, 0.0, x) == FLEXBEAM_BAD_SIZE, "n = 0 must be refused");
        CHECK(flexbeam_propagate(FLEXBEAM_MAX_STATES + 1, v, v, 0.0, x) == FLEXBEAM_BAD_SIZE,
              "n too large must be refused");
    }
    free(v);
    printf("test_plant: %d failures\n", failures);
    return failures != 0;
}
