/* test_locate.c - replay the Python point location of a small explicit law. */
#include "flexbeam.h"
#include "vectors.h"

#define N_INT 6

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "vectors";
    int failures = 0, status, region, k, inside = 0;
    long count, pos, q, nq;
    double *v = read_vectors(dir, "pwa.bin", &count);
    int *ints[N_INT];
    flexbeam_pwa law;
    double u;
    int p = (int)v[0];

    nq = (long)v[2];
    pos = load_pwa(v, &law, ints);
    CHECK(count == pos + nq * (p + 4), "pwa.bin has %ld doubles, expected %ld", count, pos + nq * (p + 4));
    for (q = 0; q < nq; ++q) {
        const double *c = v + pos + q * (p + 4);
        status = flexbeam_pwa_reference_input(&law, c, c[p], &u, &region);
        CHECK(region == (int)c[p + 2], "query %ld: region %d want %d", q, region, (int)c[p + 2]);
        CHECK(status == (int)c[p + 3], "query %ld: status %d want %d", q, status, (int)c[p + 3]);
        CHECK(close_enough(u, c[p + 1], 1e-12, 1e-12), "query %ld: u %a want %a", q, u, c[p + 1]);
        inside += region >= 0;
    }
    {
        double bad[16] = {0};
        bad[0] = NAN;
        status = flexbeam_pwa_evaluate(&law, bad, &u, &region);
        CHECK(status == FLEXBEAM_NONFINITE_INPUT && u == 0.0 && region == -1, "NaN theta");
        bad[0] = 0.0;
        status = flexbeam_pwa_reference_input(&law, bad, NAN, &u, &region);
        CHECK(status == FLEXBEAM_NONFINITE_INPUT && region == -1, "NaN target");
    }
    CHECK(inside > 10, "only %d queries inside the partition", inside);
    for (k = 0; k < N_INT; ++k) free(ints[k]);
    free(v);
    printf("test_locate: %ld queries (%d inside), %d failures\n", nq, inside, failures);
    return failures != 0;
}
