/* test_locate.c - replay the Python point location of a small explicit law. */
#include "flexbeam.h"
#include "vectors.h"

#define N_INT 6
#define N_DBL 7

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "vectors";
    int failures = 0, status, region, k, inside = 0;
    long count, pos, len, i, q, nq;
    double *v = read_vectors(dir, "pwa.bin", &count);
    int *ints[N_INT];
    double *dbls[N_DBL];
    flexbeam_pwa law;
    double u;
    int p = (int)v[0];

    law.n_params = p;
    law.tolerance = v[1];
    nq = (long)v[2];
    pos = 3;
    for (k = 0; k < N_INT; ++k) {
        len = (long)v[pos++];
        ints[k] = (int *)malloc((size_t)(len + 1) * sizeof(int));
        for (i = 0; i < len; ++i) ints[k][i] = (int)v[pos + i];
        pos += len;
        if (k == 0) law.n_regions = (int)len - 1;
    }
    for (k = 0; k < N_DBL; ++k) {
        len = (long)v[pos++];
        dbls[k] = v + pos;
        pos += len;
    }
    law.row_start = ints[0];
    law.horizon = ints[1];
    law.node_dim = ints[2];
    law.node_left = ints[3];
    law.node_right = ints[4];
    law.leaf_items = ints[5];
    law.A_rows = dbls[0];
    law.b = dbls[1];
    law.gain = dbls[2];
    law.offset = dbls[3];
    law.lower = dbls[4];
    law.upper = dbls[5];
    law.node_split = dbls[6];
    CHECK(count == pos + nq * (p + 3), "pwa.bin has %ld doubles, expected %ld", count, pos + nq * (p + 3));
    for (q = 0; q < nq; ++q) {
        const double *c = v + pos + q * (p + 3);
        status = flexbeam_pwa_evaluate(&law, c, &u, &region);
        CHECK(region == (int)c[p + 1], "query %ld: region %d want %d", q, region, (int)c[p + 1]);
        CHECK(status == (int)c[p + 2], "query %ld: status %d want %d", q, status, (int)c[p + 2]);
        CHECK(close_enough(u, c[p], 1e-12, 1e-12), "query %ld: u %a want %a", q, u, c[p]);
        inside += region >= 0;
    }
    {
        double bad[16] = {0};
        bad[0] = NAN;
        status = flexbeam_pwa_evaluate(&law, bad, &u, &region);
        CHECK(status == FLEXBEAM_NONFINITE_INPUT && u == 0.0 && region == -1, "NaN theta");
    }
    CHECK(inside > 10, "only %d queries inside the partition", inside);
    for (k = 0; k < N_INT; ++k) free(ints[k]);
    free(v);
    printf("test_locate: %ld queries (%d inside), %d failures\n", nq, inside, failures);
    return failures != 0;
}
