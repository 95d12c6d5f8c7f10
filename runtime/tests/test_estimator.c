/* test_estimator.c - the inner law on the estimated state: bad sizes, bad indices, non-finite input. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "flexbeam_sim.h"

static int failures = 0;

#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (!(cond)) {                                                               \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            ++failures;                                                              \
        }                                                                            \
    } while (0)

int main(void)
{
    static flexbeam_inner_params ip;
    static flexbeam_estimator_params ep;
    flexbeam_estimator_state es;
    flexbeam_inner_state s = {0.0};
    flexbeam_inner_output out;
    static double P[16], Q[16], K[4], PB[4], A[25], B[5], C[10], L[10], K_modes[5];
    static int ref_index[4];
    double y[2] = {1e-6, 1e-3}, x_r[4] = {0.0, 0.0, 0.0, 0.0}, before[5];
    int i, status;

    memset(&ip, 0, sizeof ip);
    memset(&ep, 0, sizeof ep);
    memset(&es, 0, sizeof es);
    ip.P = P;
    ip.Q = Q;
    ip.K = K;
    ip.PB = PB;
    ip.step_row = NULL;
    ep.ref_index = ref_index;
    ep.A = A;
    ep.B = B;
    ep.C = C;
    ep.L = L;
    ep.K_modes = K_modes;
    ip.n = 4;
    ip.c1 = 1.0;
    ip.c2 = 2.0;
    ip.integrator_bound = 0.5;
    ip.input_limit = 10.0;
    for (i = 0; i < 4; ++i) {
        P[i * 4 + i] = 1.0;
        Q[i * 4 + i] = 1.0;
        K[i] = 1.0;
    }
    ep.n = 5;
    ep.n_ref = 4;
    ep.disturbance_index = 4;
    for (i = 0; i < 4; ++i) {
        ref_index[i] = i;
    }
    for (i = 0; i < 5; ++i) {
        A[i * 5 + i] = 1.0;
    }
    C[0] = 1.0;          /* w = xh[0] */
    C[5 + 2] = 1.0;      /* p_b = xh[2] */
    L[0] = 1.0;          /* xh[0] takes the measured w */
    L[2 * 2 + 1] = 1.0;  /* xh[2] takes the measured p_b */
    ep.input_limit = 10.0;
    es.x[4] = 3.0;          /* a disturbance estimate beyond dbar: clipped */

    status = flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out);
    CHECK(status == FLEXBEAM_OK);
    /* linear region: u = u_r - K z - clip(3, 0.5) = 1 - (1e-6 + 1e-3) - 0.5 */
    CHECK(fabs(out.u - (1.0 - 1e-6 - 1e-3 - 0.5)) < 1e-15);
    CHECK(s.delta_hat == 0.5);
    CHECK(fabs(es.x[0] - 1e-6) < 1e-18 && fabs(es.x[2] - 1e-3) < 1e-18);

    memcpy(before, es.x, sizeof before);
    y[0] = NAN;
    status = flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out);
    CHECK(status == FLEXBEAM_NONFINITE_INPUT && out.u == 0.0);
    CHECK(memcmp(before, es.x, sizeof before) == 0);
    y[0] = 0.0;

    ref_index[1] = 5;    /* past the estimator state */
    CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
          == FLEXBEAM_BAD_SIZE);
    ref_index[1] = 1;
    ep.disturbance_index = -1;
    CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
          == FLEXBEAM_BAD_SIZE);
    ep.disturbance_index = 4;
    ep.n_ref = 3;
    CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
          == FLEXBEAM_BAD_SIZE);
    ep.n_ref = 4;
    ep.n = FLEXBEAM_MAX_STATES + 1;
    CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
          == FLEXBEAM_BAD_SIZE);
    ep.n = 5;

    /* a one-state Youla filter on iota = (nu, u_r): r = QC xq + QD iota,
       xq+ = QA xq + QB iota, by hand (u_r = 1 here) */
    {
        static const double QA[1] = {0.5}, QB[3] = {1.0, 2.0, 0.125}, QC[1] = {3.0},
                            QD[3] = {4.0, 5.0, 0.0625};
        double nu0, nu1, u_plain;
        memset(&es, 0, sizeof es);
        y[0] = 1e-6;
        y[1] = 2e-6;
        status = flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out);
        CHECK(status == FLEXBEAM_OK);
        u_plain = out.u;
        memset(&es, 0, sizeof es);
        es.xq[0] = 0.25;
        ep.nq = 1;
        ep.QA = QA;
        ep.QB = QB;
        ep.QC = QC;
        ep.QD = QD;
        nu0 = y[0];          /* the prediction is 0: nu = y */
        nu1 = y[1];
        status = flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out);
        CHECK(status == FLEXBEAM_OK);
        CHECK(fabs(out.u - (u_plain + 3.0 * 0.25 + 4.0 * nu0 + 5.0 * nu1 + 0.0625)) < 1e-15);
        CHECK(fabs(es.xq[0] - (0.5 * 0.25 + 1.0 * nu0 + 2.0 * nu1 + 0.125)) < 1e-18);
        ep.nq = FLEXBEAM_MAX_YOULA_STATES + 1;
        CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
              == FLEXBEAM_BAD_SIZE);
        ep.nq = 1;
        ep.QA = NULL;
        CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
              == FLEXBEAM_BAD_SIZE);
        ep.QA = QA;
        ep.QD = NULL;        /* states without the filter */
        CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
              == FLEXBEAM_BAD_SIZE);
        ep.nq = 0;
        ep.QD = QD;
    }
    /* the Youla filter's diagonal blocks: the step refuses bounds out of range or order,
       the one-time check also a nonzero of QA outside the blocks */
    {
        static const double QA[9] = {0.5, 0.0, -0.0, 0.0, 0.25, 0.125, -0.0, 0.0625, 0.75},
                            QB[9] = {1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0},
                            QC[3] = {1.0, 2.0, 3.0}, QD[3] = {0.0, 0.0, 0.0};
        static const int good[3] = {0, 1, 3}, coarse[2] = {0, 3}, fine[4] = {0, 1, 2, 3},
                         unordered[3] = {0, 2, 2}, short_end[3] = {0, 1, 2};
        ep.nq = 3;
        ep.QA = QA;
        ep.QB = QB;
        ep.QC = QC;
        ep.QD = QD;
        ep.nq_blocks = 2;
        ep.QA_blocks = good;
        CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_OK);
        memset(&es, 0, sizeof es);
        CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
              == FLEXBEAM_OK);
        ep.nq_blocks = 1;
        ep.QA_blocks = coarse;          /* one dense block: also true */
        CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_OK);
        ep.nq_blocks = 3;
        ep.QA_blocks = fine;            /* QA[1][2] = 0.125 lies outside */
        CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_BAD_PARAMS);
        ep.nq_blocks = 2;
        ep.QA_blocks = unordered;
        CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_BAD_SIZE);
        CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
              == FLEXBEAM_BAD_SIZE);
        ep.QA_blocks = short_end;
        CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_BAD_SIZE);
        CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
              == FLEXBEAM_BAD_SIZE);
        ep.QA_blocks = NULL;
        CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_BAD_SIZE);
        CHECK(flexbeam_estimated_inner_step(&ip, &ep, &es, &s, y, x_r, 1.0, &out)
              == FLEXBEAM_BAD_SIZE);
        ep.nq_blocks = 4;               /* more blocks than states */
        ep.QA_blocks = fine;
        CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_BAD_SIZE);
        ep.nq_blocks = 0;
        ep.QA_blocks = NULL;
        CHECK(flexbeam_youla_blocks_check(&ep) == FLEXBEAM_OK);
        ep.nq = 0;
        ep.QD = NULL;
    }
    CHECK(flexbeam_sim_run_estimated(NULL, &ip, NULL, NULL, &s, NULL, 0, NULL, NULL, NULL,
                                     NULL) == FLEXBEAM_BAD_SIZE);
    if (failures) {
        fprintf(stderr, "%d failures\n", failures);
        return 1;
    }
    return 0;
}
