/* test_controller.c - the two-rate controller by hand: the one-time check, the outer step's law, tail, brake and hold. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "flexbeam.h"

static int failures = 0;

#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (!(cond)) {                                                               \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            ++failures;                                                              \
        }                                                                            \
    } while (0)

#define T 0.1

/* the inner law: identity weights, a 4-state model [q, q', p, v] */
static const double K[4] = {1.0, 1.0, 1.0, 1.0}, PB[4] = {0.0, 0.0, 0.0, 1.0};
static const double I4[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
static const double step_row[4] = {0.0, 0.0, 0.0, 0.0};
/* the reference model at T: p += T v + T^2/2 u, v += T u (the mode is still) */
static const double Ad_T[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, T, 0, 0, 0, 1};
static const double Bd_T[4] = {0.0, 0.0, T * T / 2, T};
static const double lower[4] = {-1, -1, -1, -1}, upper[4] = {1, 1, 2, 1};
/* the law: one region (no rows) on the box |theta_i| <= 1, u = -0.5 theta_p - v */
static const int row_start[2] = {0, 0}, horizon[1] = {3}, node_dim[1] = {-1};
static const int node_left[1] = {0}, node_right[1] = {1}, leaf_items[1] = {0};
static const double gain[4] = {0.0, 0.0, -0.5, -1.0}, offset[1] = {0.0};
static const double box_lo[4] = {-1, -1, -1, -1}, box_hi[4] = {1, 1, 1, 1};
static const double node_split[1] = {0.0}, node_normal[4] = {0, 0, 0, 0};
static const double base_lo[1] = {-1.0}, base_hi[1] = {1.0}, travel_lo[1] = {-1.0};
static const double travel_hi[1] = {1.0}, dummy[1] = {0.0};
/* its plan tails: u_1 = 0.1 + 0.01 theta_p, u_2 = 0.2 */
static const int tail_start[2] = {0, 2};
static const double tail_gain[8] = {0, 0, 0.01, 0, 0, 0, 0, 0}, tail_offset[2] = {0.1, 0.2};

int main(void)
{
    flexbeam_inner_params ip;
    flexbeam_pwa law;
    flexbeam_controller c;
    static flexbeam_controller_state s;
    flexbeam_outer_output oo;
    flexbeam_inner_output io;
    double x0[4] = {0.0, 0.0, 0.0, 0.0}, meas[4] = {0.0, 0.0, 0.0, 0.0}, nan_k[4];
    int status, k;

    memset(&ip, 0, sizeof ip);
    ip.n = 4;
    ip.K = K;
    ip.P = I4;
    ip.Q = I4;
    ip.PB = PB;
    ip.step_row = step_row;
    ip.c1 = 1.0;
    ip.c2 = 2.0;
    ip.dt = T / 4;
    ip.input_limit = 10.0;
    memset(&law, 0, sizeof law);
    law.n_params = 4;
    law.n_regions = 1;
    law.row_start = row_start;
    law.A_rows = dummy;
    law.b = dummy;
    law.gain = gain;
    law.offset = offset;
    law.horizon = horizon;
    law.lower = box_lo;
    law.upper = box_hi;
    law.node_dim = node_dim;
    law.node_split = node_split;
    law.node_left = node_left;
    law.node_right = node_right;
    law.leaf_items = leaf_items;
    law.base_lo = base_lo;
    law.base_hi = base_hi;
    law.travel_lo = travel_lo;
    law.travel_hi = travel_hi;
    law.base_lower = -10.0;
    law.base_upper = 10.0;
    law.base_index = 2;
    law.tolerance = 1e-9;
    law.n_nodes = 1;
    law.n_leaf_items = 1;
    law.input_bound = 1.0;
    law.node_normal = node_normal;
    memset(&c, 0, sizeof c);
    c.inner = &ip;
    c.law = &law;
    c.n_ref = 4;
    c.Ad_ref = I4;
    c.Bd_ref = PB;
    c.Ad_period = Ad_T;
    c.Bd_period = Bd_T;
    c.steps_per_period = 4;
    c.base_index = 2;
    c.velocity_index = 3;
    c.n_constraints = 4;
    c.H = I4;
    c.ref_lower = lower;
    c.ref_upper = upper;
    c.budget = 1.0;
    c.tail_start = tail_start;
    c.tail_gain = tail_gain;
    c.tail_offset = tail_offset;
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_OK);

    /* the one-time check refuses what the steps would trip over */
    ip.c1 = 3.0;
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_BAD_PARAMS);
    ip.c1 = 1.0;
    memcpy(nan_k, K, sizeof nan_k);
    nan_k[2] = NAN;
    ip.K = nan_k;
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_BAD_PARAMS);
    ip.K = K;
    c.steps_per_period = 0;
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_BAD_SIZE);
    c.steps_per_period = 4;
    c.Ad_period = NULL;
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_BAD_PARAMS);
    c.Ad_period = Ad_T;
    c.budget = 0.5;             /* below the law's budget */
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_BAD_LAW);
    c.budget = 1.0;
    law.n_params = 3;
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_BAD_LAW);
    law.n_params = 4;
    c.n_constraints = FLEXBEAM_MAX_CONSTRAINTS + 1;
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_BAD_SIZE);
    c.n_constraints = 4;
    CHECK(flexbeam_controller_init(&c, &s, x0, NAN) == FLEXBEAM_NONFINITE_INPUT);
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_OK);

    /* init, one period of inner steps, then a fifth one is refused */
    CHECK(flexbeam_controller_init(&c, &s, x0, 0.5) == FLEXBEAM_OK);
    for (k = 0; k < 4; ++k) {
        status = flexbeam_controller_inner_step(&c, &s, meas, &io);
        CHECK(status == FLEXBEAM_OK && io.u == 0.0);
    }
    CHECK(flexbeam_controller_inner_step(&c, &s, meas, &io) == FLEXBEAM_BAD_SIZE && io.u == 0.0);

    /* the law serves at theta = (0, 0, -0.5, 0): u_r = 0.25; the tail is stored */
    status = flexbeam_controller_outer_step(&c, &s, 0.5, &oo);
    CHECK(status == FLEXBEAM_OK && oo.action == FLEXBEAM_OUTER_LAW && oo.region == 0);
    CHECK(fabs(oo.u_r - 0.25) < 1e-15 && s.u_r == oo.u_r && s.sample == 0);
    CHECK(s.plan_length == 2 && fabs(s.plan[0] - (0.1 - 0.005)) < 1e-15 && s.plan[1] == 0.2);

    /* outside the box, same target: the tail, twice, then the brake (inside X') */
    s.x_period[2] = -0.8;       /* theta_p = -0.8 + T^2/2 0.25 - 0.5 < -1 */
    s.u_r = 0.0;
    status = flexbeam_controller_outer_step(&c, &s, 0.5, &oo);
    CHECK(status == (FLEXBEAM_FALLBACK_TAIL | FLEXBEAM_OUTSIDE_PARTITION));
    CHECK(oo.action == FLEXBEAM_OUTER_TAIL && fabs(oo.u_r - 0.095) < 1e-15 && oo.region == -1);
    CHECK(strcmp(flexbeam_status_message(status),
                 "the explicit law did not serve; u_r continues its last plan") == 0);
    status = flexbeam_controller_outer_step(&c, &s, 0.5, &oo);
    CHECK(oo.action == FLEXBEAM_OUTER_TAIL && oo.u_r == 0.2);
    status = flexbeam_controller_outer_step(&c, &s, 0.5, &oo);
    CHECK(status == (FLEXBEAM_FALLBACK_BRAKE | FLEXBEAM_OUTSIDE_PARTITION));
    CHECK(oo.action == FLEXBEAM_OUTER_BRAKE);
    /* the brake cancels the next velocity within the budget: v_next = v + T u = 0 */
    CHECK(fabs(s.x_period[3] + T * oo.u_r) < 1e-15 && fabs(oo.u_r) <= 1.0);

    /* a new target: no tail; braking would leave X' (p < -1): hold */
    s.x_period[2] = -1.5;
    s.x_period[3] = 0.0;
    s.u_r = 0.0;
    status = flexbeam_controller_outer_step(&c, &s, 0.4, &oo);
    CHECK(status == (FLEXBEAM_FALLBACK_HOLD | FLEXBEAM_OUTSIDE_PARTITION));
    CHECK(oo.action == FLEXBEAM_OUTER_HOLD && oo.u_r == 0.0 && s.u_r == 0.0);

    /* at rest at the target (outside the box for this law: theta = 0 lies inside, so move
     * the box): u_r = 0, status OK */
    {
        static const double far_lo[4] = {5, 5, 5, 5}, far_hi[4] = {6, 6, 6, 6};
        double rest[4] = {0.0, 0.0, 0.3, 0.0};
        law.lower = far_lo;
        law.upper = far_hi;
        CHECK(flexbeam_controller_hold(&c, &s, rest, 0.0) == FLEXBEAM_OK);
        status = flexbeam_controller_outer_step(&c, &s, 0.3, &oo);
        CHECK(status == FLEXBEAM_OK && oo.action == FLEXBEAM_OUTER_AT_REST && oo.u_r == 0.0);
        law.lower = box_lo;
        law.upper = box_hi;
    }
    /* a non-finite target: the law refuses it, no tail for it: a fallback, never NaN */
    status = flexbeam_controller_outer_step(&c, &s, NAN, &oo);
    CHECK((status & FLEXBEAM_NONFINITE_INPUT) && isfinite(oo.u_r) && isfinite(s.u_r));
    CHECK(flexbeam_controller_hold(&c, &s, x0, INFINITY) == FLEXBEAM_NONFINITE_INPUT);

    /* without a law the outer step is the caller's */
    c.law = NULL;
    c.tail_start = NULL;
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_OK);
    CHECK(flexbeam_controller_outer_step(&c, &s, 0.5, &oo) == FLEXBEAM_BAD_PARAMS);
    c.tail_start = tail_start;
    CHECK(flexbeam_controller_check(&c) == FLEXBEAM_BAD_PARAMS);

    printf("test_controller: %d failures\n", failures);
    return failures != 0;
}
