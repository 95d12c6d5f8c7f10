/* test_fixed_kernels.c - the fixed-size kernels (C1's and the baselines' loops, the filter, the reference step) equal the generic bodies bit for bit. */
#include "vectors.h"

/* A second copy of the runtime's bodies with the fixed-size kernels switched off, under
 * other names: the reference each fixed-size kernel is compared with (memcmp). */
#define FLEXBEAM_GENERIC_KERNELS_ONLY 1
#define flexbeam_saturate generic_saturate
#define flexbeam_propagate generic_propagate
#define flexbeam_inner_step generic_inner_step
#define flexbeam_estimated_inner_step generic_estimated_inner_step
#define flexbeam_youla_blocks_check generic_youla_blocks_check
#define flexbeam_plant_measure generic_plant_measure
#define flexbeam_plant_strain generic_plant_strain
#define flexbeam_plant_log_row generic_plant_log_row
#define flexbeam_plant_advance generic_plant_advance
#define flexbeam_sim_run generic_sim_run
#define flexbeam_sim_run_estimated generic_sim_run_estimated
#define flexbeam_sim_run_periods generic_sim_run_periods
#define flexbeam_pid_run generic_pid_run
#define flexbeam_linear_run generic_linear_run
#include "../src/propagate.c"
#include "../src/inner.c"
#include "../src/sim.c"
#undef flexbeam_saturate
#undef flexbeam_propagate
#undef flexbeam_inner_step
#undef flexbeam_estimated_inner_step
#undef flexbeam_youla_blocks_check
#undef flexbeam_plant_measure
#undef flexbeam_plant_strain
#undef flexbeam_plant_log_row
#undef flexbeam_plant_advance
#undef flexbeam_sim_run
#undef flexbeam_sim_run_estimated
#undef flexbeam_sim_run_periods
#undef flexbeam_pid_run
#undef flexbeam_linear_run

enum { N = 8, NR = 4, NE = 9, PERIODS = 40, PERIOD_STEPS = 100, STEPS = PERIODS * PERIOD_STEPS };

static unsigned long long lcg_state = 12345u;

/* Uniform in [-1, 1) from a fixed linear congruential sequence (the same data every run). */
static double uniform(void)
{
    lcg_state = (lcg_state * 6364136223846793005ull + 1442695040888963407ull) & 0xffffffffffffull;
    return (double)(lcg_state >> 8) / (double)(1ull << 39) - 1.0;
}

/* A damped 3-mode beam on a stage (modal pairs, then base position and velocity), dense
 * through small couplings, at dt = 2e-4 s. */
static void make_plant(flexbeam_sim_params *sp)
{
    static const double omega[3] = {72.5, 490.0, 1567.0}, zeta[3] = {0.05, 0.05, 0.3};
    const double dt = 2e-4;
    int i, j;
    memset(sp, 0, sizeof *sp);
    sp->n_truth = N;
    sp->n_ref = NR;
    for (i = 0; i < N * N; ++i) {
        sp->Ad[i] = 1e-6 * uniform();
    }
    for (i = 0; i < 3; ++i) {
        sp->Ad[(2 * i) * N + 2 * i] += 1.0;
        sp->Ad[(2 * i) * N + 2 * i + 1] += dt;
        sp->Ad[(2 * i + 1) * N + 2 * i] += -omega[i] * omega[i] * dt;
        sp->Ad[(2 * i + 1) * N + 2 * i + 1] += 1.0 - 2.0 * zeta[i] * omega[i] * dt;
        sp->Bd[2 * i + 1] = -0.5 * dt;
        sp->tip_row[2 * i] = i % 2 ? -6.2 : 6.2;
    }
    sp->Ad[6 * N + 6] += 1.0;
    sp->Ad[6 * N + 7] += dt;
    sp->Ad[7 * N + 7] += 1.0 - 2.0 * dt;
    sp->Bd[7] = 3.0 * dt;
    sp->tip_row[6] = 1.0;
    for (i = 0; i < N; ++i) {
        sp->strain_row[i] = 1e-3 * uniform();
    }
    for (i = 0; i < NR; ++i) {
        for (j = 0; j < NR; ++j) {
            sp->Ad_ref[i * NR + j] = (i == j ? 1.0 : 0.0) + (j == i + 1 ? dt : 0.0)
                                     + 1e-5 * uniform();
        }
        sp->Bd_ref[i] = 1e-4 * uniform();
    }
    sp->phi1_tip = 6.2;
    sp->input_limit = 10.0;
    sp->dt = dt;
    sp->stick_velocity = 1e-4;
}

/* A 9-state filter (the plant's modes and stage, then a disturbance state). */
static void make_estimator(flexbeam_estimator_params *ep, double *A, double *B, double *C,
                           double *L, double *K_modes, int *ref_index,
                           const flexbeam_sim_params *sp)
{
    int i, j;
    memset(ep, 0, sizeof *ep);
    for (i = 0; i < NE; ++i) {
        for (j = 0; j < NE; ++j) {
            A[i * NE + j] = (i < N && j < N ? sp->Ad[i * N + j] : (i == j ? 1.0 : 0.0))
                            + 1e-7 * uniform();
        }
        B[i] = i < N ? sp->Bd[i] : 0.0;
        L[2 * i] = 1e-2 * uniform();
        L[2 * i + 1] = 1e-2 * uniform();
        K_modes[i] = i >= 2 && i < 6 ? 5.0 * uniform() : 0.0;
    }
    A[7 * NE + 8] = sp->Bd[7];       /* the disturbance enters as an input */
    for (j = 0; j < NE; ++j) {
        C[j] = j < 6 ? sp->tip_row[j] : 0.0;
        C[NE + j] = j == 6 ? 1.0 : 0.0;
    }
    ref_index[0] = 0;
    ref_index[1] = 1;
    ref_index[2] = 6;
    ref_index[3] = 7;
    ep->n = NE;
    ep->n_ref = NR;
    ep->ref_index = ref_index;
    ep->disturbance_index = 8;
    ep->A = A;
    ep->B = B;
    ep->C = C;
    ep->L = L;
    ep->K_modes = K_modes;
    ep->modes_limit = 1.0;
    ep->input_limit = sp->input_limit;
}

enum { QCH = 3, QBASIS = 10, NQ = QCH * QBASIS, NQ_BLOCKS = QCH * 6 };

/* A Youla filter like inner/youla.py's, per input (the two innovations and u_r): three
 * low-passes (1 x 1 blocks), two resonances (2 x 2, one with an exact zero inside) and a
 * dense 3 x 3 block (the generic block body); QA's zeros outside the blocks of both signs.
 * With `banded`, the 3 x 3 block is three more low-passes (its off-diagonal entries -0.0)
 * and the step runs on QA_bands, filled from QA and QB (make_bands). */
static void make_youla(flexbeam_estimator_params *ep, double *QA, double *QB, double *QC,
                       double *QD, int *blocks, int banded)
{
    static const double corner[3] = {0.9, 0.99, 0.999};
    int c, i, j, b = 0;
    memset(QA, 0, sizeof(double) * NQ * NQ);
    memset(QB, 0, sizeof(double) * NQ * FLEXBEAM_YOULA_INPUTS);
    for (i = 0; i < NQ * NQ; i += 7) {
        QA[i] = -0.0;
    }
    for (c = 0; c < QCH; ++c) {
        const int o = c * QBASIS;
        for (i = 0; i < 3; ++i) {
            QA[(o + i) * NQ + o + i] = corner[i];
            QB[(o + i) * FLEXBEAM_YOULA_INPUTS + c] = 1.0 - corner[i];
            blocks[b++] = o + i;
        }
        for (i = 0; i < 2; ++i) {
            const int k = o + 3 + 2 * i;
            const double r = 0.995, a = 0.05 + 0.03 * i;
            QA[k * NQ + k] = r * cos(a);
            QA[k * NQ + k + 1] = -r * sin(a);
            QA[(k + 1) * NQ + k] = r * sin(a);
            QA[(k + 1) * NQ + k + 1] = i ? 0.0 : r * cos(a);
            QB[k * FLEXBEAM_YOULA_INPUTS + c] = 0.01 * (1.0 + uniform());
            QB[(k + 1) * FLEXBEAM_YOULA_INPUTS + c] = 0.01 * uniform();
            blocks[b++] = k;
        }
        for (i = 0; i < 3; ++i) {
            for (j = 0; j < 3; ++j) {
                const double entry = (i == j ? 0.9 : 0.0) + 0.03 * uniform();
                QA[(o + 7 + i) * NQ + o + 7 + j] = banded && i != j ? -0.0 : entry;
            }
            QB[(o + 7 + i) * FLEXBEAM_YOULA_INPUTS + c] = 0.1 * uniform();
            if (banded || i == 0) {
                blocks[b++] = o + 7 + i;
            }
        }
    }
    blocks[b] = NQ;
    for (i = 0; i < NQ; ++i) {
        QC[i] = 300.0 * uniform();
    }
    QD[0] = 50.0 * uniform();
    QD[1] = 50.0 * uniform();
    QD[2] = 0.0;
    ep->nq = NQ;
    ep->QA = QA;
    ep->QB = QB;
    ep->QC = QC;
    ep->QD = QD;
    ep->nq_blocks = b;
    ep->QA_blocks = blocks;
    ep->QA_bands = NULL;
}

/* QA_bands of a filter whose blocks have 1 or 2 states: QA's three diagonals within the
 * blocks (0.0 outside) and QB's columns. */
static void make_bands(flexbeam_estimator_params *ep, double *bands)
{
    const int nq = ep->nq;
    int b, i, j;
    for (b = 0; b < ep->nq_blocks; ++b) {
        const int lo = ep->QA_blocks[b], hi = ep->QA_blocks[b + 1];
        for (i = lo; i < hi; ++i) {
            bands[i] = i > lo ? ep->QA[i * nq + i - 1] : 0.0;
            bands[nq + i] = ep->QA[i * nq + i];
            bands[2 * nq + i] = i + 1 < hi ? ep->QA[i * nq + i + 1] : 0.0;
            for (j = 0; j < FLEXBEAM_YOULA_INPUTS; ++j) {
                bands[(3 + j) * nq + i] = ep->QB[i * FLEXBEAM_YOULA_INPUTS + j];
            }
        }
    }
    ep->QA_bands = bands;
}

static int same(const void *a, const void *b, size_t bytes)
{
    return memcmp(a, b, bytes) == 0;
}

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "vectors";
    int failures = 0, variant, k, i;
    long icount;
    double *iv = read_vectors(dir, "inner.bin", &icount);
    static flexbeam_sim_params sp;
    static flexbeam_inner_params ip;
    static flexbeam_estimator_params ep;
    static double A[NE * NE], B[NE], C[2 * NE], L[2 * NE], K_modes[NE];
    static double u_r[STEPS], delta[STEPS], noise[2 * STEPS], starts[PERIODS * FLEXBEAM_MAX_STATES];
    static double log_a[STEPS * FLEXBEAM_SIM_LOG], log_b[STEPS * FLEXBEAM_SIM_LOG];
    static double QA[NQ * NQ], QB[NQ * FLEXBEAM_YOULA_INPUTS], QC[NQ], QD[FLEXBEAM_YOULA_INPUTS];
    static int QA_blocks[NQ_BLOCKS + 1], QA_blocks_banded[NQ_BLOCKS + 2 * QCH + 1];
    static double QA_banded[NQ * NQ], QB_banded[NQ * FLEXBEAM_YOULA_INPUTS];
    static double QC_banded[NQ], QD_banded[FLEXBEAM_YOULA_INPUTS], bands[6 * NQ];
    flexbeam_estimator_params ep_plain, ep_banded;
    int ref_index[NR], youla_variants = 0;
    long regions[3] = {0, 0, 0}, saturated = 0, stuck = 0;

    load_inner_params(iv, &ip);
    CHECK(ip.n == NR, "inner.bin: n = %d, the fixed kernels need 4", ip.n);
    make_plant(&sp);
    make_estimator(&ep, A, B, C, L, K_modes, ref_index, &sp);
    ep_plain = ep;
    ep_banded = ep;
    make_youla(&ep, QA, QB, QC, QD, QA_blocks, 0);
    CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_OK, "the test's Youla blocks refused");
    make_youla(&ep_banded, QA_banded, QB_banded, QC_banded, QD_banded, QA_blocks_banded, 1);
    CHECK(ep_banded.nq_blocks == NQ_BLOCKS + 2 * QCH, "banded: %d blocks", ep_banded.nq_blocks);
    make_bands(&ep_banded, bands);
    CHECK(flexbeam_youla_blocks_check(&ep_banded) == FLEXBEAM_OK, "the test's bands refused");
    ep.QA_bands = bands;              /* bands beside a 3 x 3 block: refused */
    CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_BAD_SIZE, "bands with a 3 x 3 block");
    ep.QA_bands = NULL;
    bands[NQ + 4] *= 1.0 + 1e-15;     /* a band entry that is not QA's: refused */
    CHECK(flexbeam_youla_blocks_check(&ep_banded) == FLEXBEAM_BAD_PARAMS, "a wrong band entry");
    bands[NQ + 4] = QA_banded[4 * NQ + 4];
    bands[4 * NQ + 2] = 1.0;          /* a band entry that is not QB's: refused */
    CHECK(flexbeam_youla_blocks_check(&ep_banded) == FLEXBEAM_BAD_PARAMS, "a wrong QB band");
    bands[4 * NQ + 2] = QB_banded[2 * FLEXBEAM_YOULA_INPUTS + 1];
    CHECK(flexbeam_youla_blocks_check(&ep_banded) == FLEXBEAM_OK, "the bands restored");
    for (k = 0; k < STEPS; ++k) {
        u_r[k] = 0.5 * sin(2e-3 * k) + 0.2 * uniform();
        delta[k] = 0.05 * uniform();
        noise[2 * k] = 1e-8 * uniform();
        noise[2 * k + 1] = 1e-8 * uniform();
    }
    for (k = 0; k < PERIODS; ++k) {
        for (i = 0; i < NR; ++i) {
            starts[k * FLEXBEAM_MAX_STATES + i] = 2e-5 * uniform();
        }
    }
    /* variants: bit 0 the estimator, bit 1 quantum and noise, bit 2 friction, bit 3 delay,
     * bit 4 the adversarial push and exact velocities, bit 5 (with bit 0) the Youla filter:
     * its block step (fixed) against the dense product (generic), bit 6 (with bit 5) the
     * filter of 1 and 2 blocks on its bands */
    for (variant = 0; variant < 128; ++variant) {
        const int est = variant & 1;
        const flexbeam_estimator_params ep_saved = ep;
        if (((variant & 32) && !est) || ((variant & 64) && !(variant & 32))) {
            continue;
        }
        if (!(variant & 32)) {
            ep = ep_plain;
        } else if (variant & 64) {
            ep = ep_banded;
        }
        youla_variants += (variant & 32) != 0;
        flexbeam_sim_state sa, sb;
        flexbeam_inner_state ia = {0.0}, ib = {0.0};
        flexbeam_estimator_state ea, eb;
        const double *nz = variant & 2 ? noise : NULL;
        double xr[PERIODS * NR];
        int ra, rb;
        sp.quantum = variant & 2 ? 1e-8 : 0.0;
        sp.coulomb = variant & 4 ? 0.8 : 0.0;
        sp.delay = ep.delay = variant & 8 ? 1 : 0;
        sp.adversarial = variant & 16 ? 0.2 : 0.0;
        sp.exact_velocity = variant & 16 ? 1 : 0;
        memset(&sa, 0, sizeof sa);
        memset(&ea, 0, sizeof ea);
        for (i = 0; i < N; ++i) {
            sa.x[i] = 2e-5 * uniform();
        }
        for (i = 0; i < NE; ++i) {
            ea.x[i] = i < N ? sa.x[i] : 0.0;
        }
        sb = sa;
        eb = ea;
        for (k = 0; k < PERIODS; ++k) {
            for (i = 0; i < NR; ++i) {
                xr[k * NR + i] = starts[k * FLEXBEAM_MAX_STATES + i];
            }
        }
        ra = flexbeam_sim_run_periods(&sp, &ip, est ? &ep : NULL, est ? &ea : NULL, &ia, &sa,
                                      PERIODS, PERIOD_STEPS, xr, u_r, delta, nz, log_a);
        rb = generic_sim_run_periods(&sp, &ip, est ? &ep : NULL, est ? &eb : NULL, &ib, &sb,
                                     PERIODS, PERIOD_STEPS, xr, u_r, delta, nz, log_b);
        CHECK(ra == rb && ra != FLEXBEAM_BAD_SIZE, "variant %d: status %d vs %d", variant, ra, rb);
        CHECK(same(log_a, log_b, sizeof log_a), "variant %d: the logs differ", variant);
        CHECK(same(&sa, &sb, sizeof sa), "variant %d: the plant states differ", variant);
        CHECK(same(&ia, &ib, sizeof ia), "variant %d: the law states differ", variant);
        CHECK(same(&ea, &eb, sizeof ea), "variant %d: the filter states differ", variant);
        if (variant & 32) {
            double xq_size = 0.0;
            for (i = 0; i < NQ; ++i) {
                xq_size = fmax(xq_size, fabs(ea.xq[i]));
            }
            CHECK(xq_size > 1e-9 && isfinite(xq_size), "variant %d: the Youla state %g",
                  variant, xq_size);
        }
        ep = ep_saved;
        for (k = 0; k < STEPS; ++k) {
            const double V = log_a[k * FLEXBEAM_SIM_LOG + 7];
            CHECK(isfinite(log_a[k * FLEXBEAM_SIM_LOG]), "variant %d step %d: u not finite",
                  variant, k);
            regions[V <= ip.c1 ? 0 : (V <= ip.c2 ? 1 : 2)] += 1;
            saturated += ((int)log_a[k * FLEXBEAM_SIM_LOG + 8] & FLEXBEAM_SATURATED) != 0;
            stuck += log_a[k * FLEXBEAM_SIM_LOG + 6] == 0.0;
        }
    }
    /* the runs cover each branch of the law, the saturation and the friction's stick */
    CHECK(regions[0] > 0 && regions[1] > 0 && regions[2] > 0,
          "V regions not all visited: %ld %ld %ld", regions[0], regions[1], regions[2]);
    CHECK(saturated > 0 && stuck > 0, "saturated %ld, stuck %ld", saturated, stuck);
    for (variant = 0; variant < 8; ++variant) {
        /* the baselines' loops: PID (bit 0: with C4's strain term) or the linear law (bit 1),
         * bit 2 quantum, noise and friction */
        static double ref[NR * STEPS];
        double gains[FLEXBEAM_PID_GAINS] = {2000.0, 3000.0, 50.0, 0.25, 0.0, 1.0};
        double KL[NR] = {30.0, 0.5, 9000.0, 100.0}, PBL[NR] = {1.0, 0.1, 2.0, 0.3};
        double ia[NR] = {0.0, 0.0, 0.0, 0.0}, ib[NR] = {0.0, 0.0, 0.0, 0.0};
        flexbeam_sim_state sa, sb;
        const double *nz = variant & 4 ? noise : NULL;
        int ra, rb;
        sp.quantum = variant & 4 ? 1e-8 : 0.0;
        sp.coulomb = variant & 4 ? 0.8 : 0.0;
        sp.delay = 0;
        sp.adversarial = 0.0;
        sp.exact_velocity = 0;
        gains[FLEXBEAM_PID_STRAIN_GAIN] = variant & 1 ? 40.0 : 0.0;
        gains[FLEXBEAM_PID_STRAIN_UNIT] = 1e-6;
        for (k = 0; k < NR * STEPS; ++k) {
            ref[k] = 1e-5 * sin(1e-3 * k) + 1e-6 * uniform();
        }
        memset(&sa, 0, sizeof sa);
        for (i = 0; i < N; ++i) {
            sa.x[i] = 2e-5 * uniform();
        }
        sb = sa;
        if (variant & 2) {
            ra = flexbeam_linear_run(&sp, KL, PBL, 0.5, ia, &sa, STEPS, ref, delta, nz, log_a);
            rb = generic_linear_run(&sp, KL, PBL, 0.5, ib, &sb, STEPS, ref, delta, nz, log_b);
        } else {
            ra = flexbeam_pid_run(&sp, gains, ia, &sa, STEPS, ref, delta, nz, log_a);
            rb = generic_pid_run(&sp, gains, ib, &sb, STEPS, ref, delta, nz, log_b);
        }
        CHECK(ra == rb && ra != FLEXBEAM_BAD_SIZE, "baseline variant %d: status %d vs %d",
              variant, ra, rb);
        CHECK(same(log_a, log_b, sizeof log_a), "baseline variant %d: the logs differ", variant);
        CHECK(same(&sa, &sb, sizeof sa), "baseline variant %d: the plant states differ", variant);
        CHECK(same(ia, ib, sizeof ia), "baseline variant %d: the integrals differ", variant);
        CHECK(isfinite(log_a[(STEPS - 1) * FLEXBEAM_SIM_LOG]), "baseline variant %d: u", variant);
    }
    {
        /* the Youla step on a non-finite state takes the dense product (NaN spreads to
           every row as before): inf, -inf and NaN in each position, one step */
        static const double bad[3] = {INFINITY, -INFINITY, NAN};
        flexbeam_inner_state ia = {0.0}, ib = {0.0};
        flexbeam_inner_output oa, ob;
        double y[2] = {1e-6, -2e-6}, xr[NR] = {1e-6, 0.0, 2e-6, 0.0};
        int q, which;
        ep.delay = 0;
        for (q = 0; q < NQ; ++q) {
            for (which = 0; which < 3; ++which) {
                static flexbeam_estimator_state ea, eb;
                int ra, rb;
                memset(&ea, 0, sizeof ea);
                for (i = 0; i < NQ; ++i) {
                    ea.xq[i] = 1e-6 * uniform();
                }
                ea.xq[q] = bad[which];
                eb = ea;
                ra = flexbeam_estimated_inner_step(&ip, &ep, &ea, &ia, y, xr, 0.3, &oa);
                rb = generic_estimated_inner_step(&ip, &ep, &eb, &ib, y, xr, 0.3, &ob);
                CHECK(ra == rb && same(&ea, &eb, sizeof ea) && same(&oa, &ob, sizeof oa)
                      && same(&ia, &ib, sizeof ia),
                      "non-finite xq[%d] (%g): the steps differ", q, bad[which]);
                CHECK(isnan(ea.xq[(q + QBASIS) % NQ]), "xq[%d] = %g: NaN did not spread", q,
                      bad[which]);
            }
        }
    }
    {
        /* the reference step alone at n = 4, on states of many magnitudes */
        double xa[NR], xb[NR], Ad[NR * NR], Bd[NR];
        for (k = 0; k < 10000; ++k) {
            const double u = 10.0 * uniform();
            for (i = 0; i < NR * NR; ++i) Ad[i] = uniform() * pow(10.0, 3.0 * uniform());
            for (i = 0; i < NR; ++i) {
                Bd[i] = uniform();
                xa[i] = xb[i] = uniform() * pow(10.0, 6.0 * uniform());
            }
            flexbeam_propagate(NR, Ad, Bd, u, xa);
            generic_propagate(NR, Ad, Bd, u, xb);
            if (!same(xa, xb, sizeof xa)) {
                CHECK(0, "propagate %d differs", k);
                break;
            }
        }
    }
    free(iv);
    printf("test_fixed_kernels: 48 C1 (%d with a Youla filter) and 8 baseline variants x %d "
           "steps, V regions %ld / %ld / %ld, saturated %ld, stuck %ld, %d failures\n",
           youla_variants, STEPS, regions[0], regions[1], regions[2], saturated, stuck,
           failures);
    return failures != 0;
}
