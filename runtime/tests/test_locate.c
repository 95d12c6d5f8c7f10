/* test_locate.c - replay the Python point location of a small explicit law. */
#include "flexbeam.h"
#include "vectors.h"

#define N_INT 6

/* Evaluate the law at the first query and a spread of points; whatever the data, the call must
 * return (bounded walk) without reading out of bounds (ASan in ctest) and never answer a
 * region with |u| above the budget. */
static int probe_all(const flexbeam_pwa *law, const double *queries, int p, const char *what,
                     int never_inside)
{
    int failures = 0, q, region, status;
    double u;
    for (q = 0; q < 40; ++q) {
        const double *c = queries + (long)q * (p + 4);
        status = flexbeam_pwa_reference_input(law, c, c[p], &u, &region);
        CHECK(region == -1 || (fabs(u) <= law->input_bound * (1.0 + 1e-6) && status == 0),
              "%s: query %d answered region %d, u %g, status %d", what, q, region, u, status);
        CHECK(region >= 0 || u == 0.0, "%s: u = %g outside", what, u);
        CHECK(!never_inside || region == -1, "%s: query %d matched region %d", what, q, region);
    }
    return failures;
}

static int probe(const flexbeam_pwa *law, const double *queries, int p, const char *what)
{
    return probe_all(law, queries, p, what, 0);
}

/* The corrupt tables of issue 12: each is refused by flexbeam_pwa_check, and evaluating it
 * anyway neither hangs, nor reads out of bounds, nor answers with u beyond the budget. */
static int corrupt_tables(const flexbeam_pwa *good, const double *queries, int *ints[N_INT])
{
    int failures = 0, p = good->n_params, k, inner = -1, saved;
    flexbeam_pwa law = *good;
    double *A = (double *)malloc((size_t)good->n_rows * (size_t)p * sizeof(double));
    double *gain = (double *)malloc((size_t)good->n_regions * (size_t)p * sizeof(double));
    for (k = 0; k < good->n_rows * p; ++k) A[k] = good->A_rows[k];
    for (k = 0; k < good->n_regions * p; ++k) gain[k] = good->gain[k];
    CHECK(flexbeam_pwa_check(good) == FLEXBEAM_OK, "the valid law is refused");
    for (k = 0; k < good->n_nodes; ++k) {
        if (good->node_dim[k] >= 0) {
            inner = k;
            break;
        }
    }
    CHECK(inner >= 0, "the test law has no inner node");
    if (inner >= 0) {
        int *left = ints[3];
        saved = left[inner];
        left[inner] = good->n_nodes + 1000;         /* child out of range */
        CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_LAW, "child out of range accepted");
        failures += probe(&law, queries, p, "child out of range");
        left[inner] = inner;                        /* a cycle */
        CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_LAW, "cycle accepted");
        failures += probe(&law, queries, p, "cycle");
        left[inner] = saved;
        saved = ints[4][inner];
        ints[4][inner] = 0;                         /* a cycle to the root on the other side */
        CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_LAW, "cycle to the root accepted");
        failures += probe(&law, queries, p, "cycle to the root");
        ints[4][inner] = saved;
    }
    saved = ints[2][inner];
    ints[2][inner] = p + 5;                         /* a node kind that is neither -1 nor 0 */
    CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_LAW, "node kind accepted");
    failures += probe(&law, queries, p, "node kind");
    ints[2][inner] = saved;
    {
        double *normal = (double *)malloc((size_t)good->n_nodes * (size_t)p * sizeof(double));
        for (k = 0; k < good->n_nodes * p; ++k) normal[k] = good->node_normal[k];
        normal[(long)inner * p] = NAN;              /* a NaN hyperplane */
        law.node_normal = normal;
        CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_LAW, "NaN hyperplane accepted");
        failures += probe(&law, queries, p, "NaN hyperplane");
        law.node_normal = good->node_normal;
        free(normal);
    }
    saved = ints[0][1];
    ints[0][1] = good->n_rows + 50000;              /* row_start past the arrays */
    CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_LAW, "row_start past the arrays accepted");
    failures += probe(&law, queries, p, "row_start");
    ints[0][1] = saved;
    saved = ints[5][0];
    ints[5][0] = good->n_regions + 7;               /* leaf item out of range */
    CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_LAW, "leaf item accepted");
    failures += probe(&law, queries, p, "leaf item");
    ints[5][0] = saved;
    for (k = 0; k < good->n_rows * p; ++k) A[k] = NAN;  /* NaN rows: no region may match */
    law.A_rows = A;
    CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_LAW, "NaN rows accepted");
    failures += probe_all(&law, queries, p, "NaN rows", 1);
    law.A_rows = good->A_rows;
    for (k = 0; k < good->n_regions * p; ++k) gain[k] = 1e3 * good->gain[k] + 1.0;
    law.gain = gain;                                /* gains far beyond the budget */
    CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_OK, "finite gains refused by the check");
    failures += probe(&law, queries, p, "gains beyond the budget");
    law.gain = good->gain;
    law.n_nodes = 0;
    CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_SIZE, "no nodes accepted");
    failures += probe(&law, queries, p, "no nodes");
    law.n_nodes = good->n_nodes;
    law.input_bound = NAN;
    CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_BAD_LAW, "NaN budget accepted");
    law.input_bound = good->input_bound;
    CHECK(flexbeam_pwa_check(&law) == FLEXBEAM_OK, "the restored law is refused");
    CHECK(strcmp(flexbeam_status_message(FLEXBEAM_BAD_LAW | FLEXBEAM_SATURATED),
                 flexbeam_status_message(FLEXBEAM_BAD_LAW)) == 0, "message of a combination");
    CHECK(strcmp(flexbeam_status_message(0), "ok") == 0, "message of OK");
    free(A);
    free(gain);
    return failures;
}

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

    memset(&law, 0, sizeof law);                 /* no exact base rows: the ranges */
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
    failures += corrupt_tables(&law, v + pos, ints);
    for (k = 0; k < N_INT; ++k) free(ints[k]);
    free(v);
    printf("test_locate: %ld queries (%d inside), %d failures\n", nq, inside, failures);
    return failures != 0;
}
