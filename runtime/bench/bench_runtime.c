/* bench_runtime.c - time the runtime's real-time functions on the reference vectors.
 * Prints one line per function: name, ns per call (median of 7 repeats). */
#define _POSIX_C_SOURCE 199309L
#include <time.h>

#include "flexbeam_sim.h"
#include "../tests/vectors.h"

static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static flexbeam_inner_params params;

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "vectors";
    long iters = argc > 2 ? atol(argv[2]) : 2000000;
    long count, i, n, cases, pos, k;
    int r;
    double t[7], sink = 0.0;
    double *v = read_vectors(dir, "inner.bin", &count);
    flexbeam_inner_state st = {0.0};
    flexbeam_inner_output out;
    double Ad[16], Bd[4];

    n = (long)v[0];
    cases = (long)v[1];
    pos = load_inner_params(v, &params);
    for (i = 0; i < 16; ++i) Ad[i] = (i % 5 == 0) ? 0.999 : 1e-4;
    for (i = 0; i < 4; ++i) Bd[i] = 1e-5;

    for (r = 0; r < 7; ++r) {
        double t0 = now_ns();
        for (k = 0; k < iters; ++k) {
            const double *c = v + pos + (k % cases) * (2 * n + 7);
            flexbeam_inner_step(&params, &st, c, c + n, c[2 * n], &out);
            sink += out.u;
        }
        t[r] = (now_ns() - t0) / (double)iters;
    }
    qsort(t, 7, sizeof t[0], cmp);
    printf("flexbeam_inner_step %.3f\n", t[3]);

    for (r = 0; r < 7; ++r) {
        double x[4] = {1e-4, 1e-3, 0.1, 0.2};
        double t0 = now_ns();
        for (k = 0; k < iters; ++k) {
            flexbeam_propagate(4, Ad, Bd, (double)(k & 7), x);
        }
        sink += x[0];
        t[r] = (now_ns() - t0) / (double)iters;
    }
    qsort(t, 7, sizeof t[0], cmp);
    printf("flexbeam_propagate_n4 %.3f\n", t[3]);
    free(v);

    /* explicit law: per-call times over the reference queries (timer overhead included) */
    {
        long pp, nq, q, rep, total = 0;
        int k, ireg, *ints[6];
        double uu, *times;
        flexbeam_pwa law;
        double *w = read_vectors(dir, "pwa.bin", &count);
        pp = (long)w[0];
        nq = (long)w[2];
        pos = load_pwa(w, &law, ints);
        times = (double *)malloc((size_t)(nq * 200) * sizeof(double));
        for (rep = 0; rep < 200; ++rep) {
            for (q = 0; q < nq; ++q) {
                double t0 = now_ns();
                const double *c = w + pos + q * (pp + 4);
                flexbeam_pwa_reference_input(&law, c, c[pp], &uu, &ireg);
                times[total++] = now_ns() - t0;
                sink += uu;
            }
        }
        qsort(times, (size_t)total, sizeof times[0], cmp);
        printf("flexbeam_pwa_evaluate_median %.3f\n", times[total / 2]);
        printf("flexbeam_pwa_evaluate_p999 %.3f\n", times[(long)(0.999 * (double)total)]);
        printf("flexbeam_pwa_evaluate_max %.3f\n", times[total - 1]);
        printf("flexbeam_pwa_regions %d\n", law.n_regions);
        for (k = 0; k < 6; ++k) free(ints[k]);
        free(times);
        free(w);
    }
    fprintf(stderr, "sink %g\n", sink);
    return 0;
}
