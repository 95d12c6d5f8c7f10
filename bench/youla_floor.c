/* youla_floor.c - the default config's Youla step alone (111 states on QA's bands), timed:
 * how far the 30 s run's 150 000 steps can go down with the estimator, the law and the plant
 * left out (docs/paper-notes.md N39, session 16).
 *
 *   cc -std=c99 -O3 -mavx2 bench/youla_floor.c -o build/youla_floor && build/youla_floor
 *
 * Rows: one case with the output QC xq summed with i rising (session 15's order, the
 * baseline), one case with it in eight lanes (flexbeam's order since session 16), and 4 and
 * 8 cases side by side in vector lanes (state i of lane l at xq[i L + l]), each lane summed
 * with i rising (each case keeps its bits). The coefficients are random of the filter's sizes; every variant runs the same
 * 150 000 steps and prints its output so that the compiler keeps the work. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define NQ 111
#define STEPS 150000
#define MAXL 8

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

typedef struct {
    double sub[NQ], diag[NQ], sup[NQ], b0[NQ], b1[NQ], b2[NQ], qc[NQ];
} filter;

/* one step of lanes l < L: xn = bands(xq) + QB iota, r = QC xq (i rising, or eight lanes);
 * inlined into each caller with L and eight constant, as the runtime's fixed kernels are */
static inline __attribute__((always_inline)) void step(const filter *restrict f, int L,
                                                       int eight,
                                                       const double *restrict xq,
                                                       const double *restrict n0,
                                                       const double *restrict n1, double ur,
                                                       double *restrict xn,
                                                       double *restrict r)
{
    int i, l, m;
    for (l = 0; l < L; ++l) {
        if (eight) {
            double s[8] = {0, 0, 0, 0, 0, 0, 0, 0};
            for (i = 0; i + 8 <= NQ; i += 8) {
                for (m = 0; m < 8; ++m) {
                    s[m] += f->qc[i + m] * xq[(i + m) * L + l];
                }
            }
            for (m = 0; m < 8; ++m) {
                if (i + m < NQ) {
                    s[m] += f->qc[i + m] * xq[(i + m) * L + l];
                }
            }
            r[l] = ((s[0] + s[4]) + (s[1] + s[5])) + ((s[2] + s[6]) + (s[3] + s[7]));
        } else {
            double a = 0.0;
            for (i = 0; i < NQ; ++i) {
                a += f->qc[i] * xq[i * L + l];
            }
            r[l] = a;
        }
    }
    for (l = 0; l < L; ++l) {
        double a = 0.0;
        a += f->diag[0] * xq[0 * L + l];
        a += f->sup[0] * xq[1 * L + l];
        xn[0 * L + l] = ((a + f->b0[0] * n0[l]) + f->b1[0] * n1[l]) + f->b2[0] * ur;
    }
    for (i = 1; i < NQ - 1; ++i) {
        for (l = 0; l < L; ++l) {
            double a = 0.0;
            a += f->sub[i] * xq[(i - 1) * L + l];
            a += f->diag[i] * xq[i * L + l];
            a += f->sup[i] * xq[(i + 1) * L + l];
            xn[i * L + l] = ((a + f->b0[i] * n0[l]) + f->b1[i] * n1[l]) + f->b2[i] * ur;
        }
    }
    for (l = 0; l < L; ++l) {
        double a = 0.0;
        a += f->sub[NQ - 1] * xq[(NQ - 2) * L + l];
        a += f->diag[NQ - 1] * xq[(NQ - 1) * L + l];
        xn[(NQ - 1) * L + l] = ((a + f->b0[NQ - 1] * n0[l]) + f->b1[NQ - 1] * n1[l])
                        + f->b2[NQ - 1] * ur;
    }
}

static double run(const filter *f, int L, int eight, double *out)
{
    static double x[2][NQ * MAXL];
    double r[MAXL] = {0}, n0[MAXL], n1[MAXL], t0;
    long s;
    int i, l;
    srand(7);
    for (i = 0; i < NQ; ++i) {
        for (l = 0; l < MAXL; ++l) {
            x[0][i * MAXL + l] = (double)rand() / RAND_MAX;
        }
    }
    t0 = now();
    for (s = 0; s < STEPS; ++s) {
        for (l = 0; l < L; ++l) {
            n0[l] = 1e-3 * r[l] + 1e-3 * (l + 1);
            n1[l] = 0.5 * n0[l];
        }
        const double *xs = x[s & 1];
        double *xd = x[(s + 1) & 1];
        if (L == 1 && !eight) {
            step(f, 1, 0, xs, n0, n1, 0.1, xd, r);
        } else if (L == 1) {
            step(f, 1, 1, xs, n0, n1, 0.1, xd, r);
        } else if (L == 4) {
            step(f, 4, 0, xs, n0, n1, 0.1, xd, r);
        } else {
            step(f, 8, 0, xs, n0, n1, 0.1, xd, r);
        }
    }
    *out = r[0];
    return (now() - t0) / STEPS / L * 1e9;
}

int main(void)
{
    static filter f;
    double out, base = 0.0;
    int i, k;
    const struct { const char *name; int lanes, eight; } rows[] = {
        {"one case, QC xq with i rising (session 15, baseline)", 1, 0},
        {"one case, QC xq in eight lanes (flexbeam since session 16)", 1, 1},
        {"4 cases in vector lanes, each with i rising", 4, 0},
        {"8 cases in vector lanes, each with i rising", 8, 0},
    };
    srand(3);
    for (i = 0; i < NQ; ++i) {
        double *c[] = {f.sub, f.diag, f.sup, f.b0, f.b1, f.b2, f.qc};
        for (k = 0; k < 7; ++k) {
            c[k][i] = (k < 3 ? 0.3 : 0.01) * ((double)rand() / RAND_MAX - 0.5);
        }
    }
    printf("The Youla step alone (%d states, bands), %d steps, best of 5\n", NQ, STEPS);
    printf("%-60s %14s %10s %12s\n", "", "ns/case-step", "x baseline", "output");
    for (i = 0; i < 4; ++i) {
        double best = 1e30;
        for (k = 0; k < 5; ++k) {
            double t = run(&f, rows[i].lanes, rows[i].eight, &out);
            best = t < best ? t : best;
        }
        if (i == 0) {
            base = best;
        }
        printf("%-60s %14.1f %10.2f %12.5g\n", rows[i].name, best, base / best, out);
    }
    return 0;
}
