/* test_sim.c - replay the Python reference of the simulator's fast loop (sim.bin); the whole run in one call; the PID and linear loops. */
#include "flexbeam_sim.h"
#include "vectors.h"

static flexbeam_inner_params ip;
static flexbeam_sim_params sp;
static flexbeam_sim_state st;

/* The PID loop on the same plant, exact velocities: (1) feedforward only, with a_r = u_r, is
 * the open-loop plant driven by u_r + delta (checked against flexbeam_propagate); (2) the PID
 * law, recomputed here from the logged true base position and velocity; (3) errors. */
static int check_pid(flexbeam_sim_params *p, const double *x0, const double *u_r,
                     const double *delta, long steps, double *log)
{
    int failures = 0, status;
    long i, k;
    double *ref = (double *)malloc((size_t)(3 * steps) * sizeof(double));
    double x[FLEXBEAM_MAX_STATES], integral = 0.0, I = 0.0;
    double ff_only[FLEXBEAM_PID_GAINS] = {0.0, 0.0, 0.0, 1.0};
    double pid[FLEXBEAM_PID_GAINS] = {2000.0, 3000.0, 50.0, 0.25};
    flexbeam_sim_state s;

    p->exact_velocity = 1;
    for (k = 0; k < steps; ++k) {
        ref[3 * k] = 1e-3 * (double)k / (double)steps;
        ref[3 * k + 1] = 1e-3 / ((double)steps * p->dt);
        ref[3 * k + 2] = u_r[k];
    }
    memset(&s, 0, sizeof s);
    for (i = 0; i < p->n_truth; ++i) s.x[i] = x[i] = x0[i];
    status = flexbeam_pid_run(p, ff_only, &integral, &s, (int)steps, ref, delta, NULL, log);
    CHECK((status & ~FLEXBEAM_SATURATED) == 0, "feedforward run: status %d", status);
    for (k = 0; k < steps; ++k) {
        double drive = flexbeam_saturate(u_r[k], p->input_limit) + delta[k];
        CHECK(log[k * FLEXBEAM_SIM_LOG] == u_r[k], "ff step %ld: u %a vs %a", k,
              log[k * FLEXBEAM_SIM_LOG], u_r[k]);
        flexbeam_propagate(p->n_truth, p->Ad, p->Bd, drive, x);
    }
    for (i = 0; i < p->n_truth; ++i) {
        CHECK(close_enough(s.x[i], x[i], 1e-12, 1e-15), "ff state %ld: %a vs %a", i, s.x[i], x[i]);
    }
    memset(&s, 0, sizeof s);
    for (i = 0; i < p->n_truth; ++i) s.x[i] = x0[i];
    integral = 0.0;
    flexbeam_pid_run(p, pid, &integral, &s, (int)steps, ref, delta, NULL, log);
    for (k = 0; k < steps; ++k) {
        const double *row = log + k * FLEXBEAM_SIM_LOG;
        double e = row[5] - ref[3 * k], u;
        I += e * p->dt;
        u = pid[3] * ref[3 * k + 2] - pid[0] * e - pid[1] * I - pid[2] * (row[6] - ref[3 * k + 1]);
        CHECK(close_enough(row[0], u, 1e-12, 1e-12), "pid step %ld: u %a vs %a", k, row[0], u);
        CHECK(row[8] == (fabs(u) > p->input_limit ? FLEXBEAM_SATURATED : 0), "status %ld", k);
    }
    CHECK(close_enough(integral, I, 1e-12, 1e-15), "integral %a vs %a", integral, I);
    pid[1] = NAN;
    CHECK(flexbeam_pid_run(p, pid, &integral, &s, 3, ref, delta, NULL, log)
          == FLEXBEAM_NONFINITE_INPUT, "non-finite gain");
    p->n_truth = 2;
    CHECK(flexbeam_pid_run(p, pid, &integral, &s, 3, ref, delta, NULL, log) == FLEXBEAM_BAD_SIZE,
          "n = 2");
    free(ref);
    return failures;
}

/* flexbeam_sim_run_periods equals one flexbeam_sim_run per period with x_ref set at each
 * period start (bit for bit), and refuses bad sizes. */
static int check_periods(const flexbeam_sim_params *p, const flexbeam_inner_params *law,
                         const double *x0, const double *u_r, const double *delta, long steps)
{
    enum { PERIODS = 3 };
    int failures = 0, k, i;
    const long ps = steps / PERIODS;
    double *a = (double *)malloc((size_t)(steps * FLEXBEAM_SIM_LOG) * sizeof(double));
    double *b = (double *)malloc((size_t)(steps * FLEXBEAM_SIM_LOG) * sizeof(double));
    double starts[PERIODS * FLEXBEAM_MAX_STATES];
    flexbeam_sim_state s1, s2;
    flexbeam_inner_state i1 = {0.0}, i2 = {0.0};

    memset(&s1, 0, sizeof s1);
    for (i = 0; i < p->n_truth; ++i) s1.x[i] = x0[i];
    s2 = s1;
    for (k = 0; k < PERIODS; ++k) {
        for (i = 0; i < p->n_ref; ++i) {
            s1.x_ref[i] = 1e-3 * (double)(k + i);          /* the outer loop's x_r(kT) */
            starts[k * p->n_ref + i] = s1.x_ref[i];
        }
        flexbeam_sim_run(p, law, &i1, &s1, (int)ps, u_r + k * ps, delta + k * ps, NULL,
                         a + k * ps * FLEXBEAM_SIM_LOG);
    }
    flexbeam_sim_run_periods(p, law, NULL, NULL, &i2, &s2, PERIODS, (int)ps, starts, u_r, delta,
                             NULL, b);
    CHECK(memcmp(a, b, (size_t)(PERIODS * ps * FLEXBEAM_SIM_LOG) * sizeof(double)) == 0,
          "run_periods differs from one run per period");
    CHECK(memcmp(s1.x, s2.x, sizeof s1.x) == 0 && i1.delta_hat == i2.delta_hat, "final state");
    CHECK(flexbeam_sim_run_periods(p, law, NULL, NULL, &i2, &s2, -1, (int)ps, starts, u_r, delta,
                                   NULL, b) == FLEXBEAM_BAD_SIZE, "periods = -1");
    free(a);
    free(b);
    return failures;
}

/* flexbeam_linear_run: u recomputed here from the logged true outputs (exact sensors). */
static int check_linear(flexbeam_sim_params *p, const double *x0, const double *delta, long steps,
                        double *log)
{
    int failures = 0, i;
    long k;
    const int nr = p->n_ref;
    double K[FLEXBEAM_MAX_STATES], PB[FLEXBEAM_MAX_STATES], I[FLEXBEAM_MAX_STATES];
    double J[FLEXBEAM_MAX_STATES], gamma = 0.002;
    double *ref = (double *)calloc((size_t)(nr * steps), sizeof(double));
    flexbeam_sim_state s;

    for (i = 0; i < nr; ++i) {
        K[i] = i == nr - 2 ? 2000.0 : (i == nr - 1 ? 80.0 : 5.0);
        PB[i] = 1.0 + i;
        I[i] = J[i] = 0.0;
    }
    for (k = 0; k < steps; ++k) ref[nr * k + nr - 2] = 1e-3;
    p->exact_velocity = 1;
    memset(&s, 0, sizeof s);
    for (i = 0; i < p->n_truth; ++i) s.x[i] = x0[i];
    CHECK((flexbeam_linear_run(p, K, PB, gamma, I, &s, (int)steps, ref, delta, NULL, log)
           & ~FLEXBEAM_SATURATED) == 0, "linear run status");
    for (k = 0; k < steps; ++k) {
        const double *row = log + k * FLEXBEAM_SIM_LOG;
        double m[4], u = 0.0, g = 0.0;
        m[0] = row[3] / p->phi1_tip;
        m[1] = row[4] / p->phi1_tip;
        m[2] = row[5];
        m[3] = row[6];
        for (i = 0; i < 4; ++i) {
            double e = m[i] - ref[nr * k + i];
            J[i] += e * p->dt;
            u -= K[i] * e;
            g += PB[i] * J[i];
        }
        u -= gamma * g;
        CHECK(close_enough(row[0], u, 1e-9, 1e-9), "linear step %ld: u %a vs %a", k, row[0], u);
    }
    K[0] = NAN;
    CHECK(flexbeam_linear_run(p, K, PB, gamma, I, &s, 3, ref, delta, NULL, log)
          == FLEXBEAM_NONFINITE_INPUT, "non-finite gain");
    free(ref);
    return failures;
}

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "vectors";
    int failures = 0, status;
    long count, icount, i, j, pos = 3, n, nr, steps;
    double *iv = read_vectors(dir, "inner.bin", &icount);
    double *v = read_vectors(dir, "sim.bin", &count);
    double *log;
    const double *u_r, *delta, *want;
    flexbeam_inner_state is = {0.0};

    load_inner_params(iv, &ip);
    n = (long)v[0];
    nr = (long)v[1];
    steps = (long)v[2];
    sp.n_truth = (int)n;
    sp.n_ref = (int)nr;
    for (i = 0; i < n * n; ++i) sp.Ad[i] = v[pos++];
    for (i = 0; i < n; ++i) sp.Bd[i] = v[pos++];
    for (i = 0; i < n; ++i) sp.tip_row[i] = v[pos++];
    for (i = 0; i < nr * nr; ++i) sp.Ad_ref[i] = v[pos++];
    for (i = 0; i < nr; ++i) sp.Bd_ref[i] = v[pos++];
    sp.phi1_tip = v[pos++];
    sp.quantum = v[pos++];
    sp.coulomb = v[pos++];
    sp.stick_velocity = v[pos++];
    sp.input_limit = v[pos++];
    sp.dt = v[pos++];
    sp.adversarial = v[pos++];
    sp.exact_velocity = (int)v[pos++];
    for (i = 0; i < n; ++i) st.x[i] = v[pos++];
    for (i = 0; i < nr; ++i) st.x_ref[i] = v[pos++];
    u_r = v + pos;
    delta = u_r + steps;
    want = delta + steps;
    CHECK(count == (want - v) + steps * FLEXBEAM_SIM_LOG, "sim.bin has %ld doubles", count);
    log = (double *)malloc((size_t)(steps * FLEXBEAM_SIM_LOG) * sizeof(double));
    status = flexbeam_sim_run(&sp, &ip, &is, &st, (int)steps, u_r, delta, NULL, log);
    CHECK(status != FLEXBEAM_BAD_SIZE, "sizes refused");
    for (i = 0; i < steps; ++i) {
        for (j = 0; j < FLEXBEAM_SIM_LOG; ++j) {
            double a = log[i * FLEXBEAM_SIM_LOG + j], b = want[i * FLEXBEAM_SIM_LOG + j];
            CHECK(close_enough(a, b, 1e-8, 1e-12), "step %ld field %ld: %a vs %a", i, j, a, b);
        }
    }
    sp.n_truth = 2;
    CHECK(flexbeam_sim_run(&sp, &ip, &is, &st, 1, u_r, delta, NULL, log) == FLEXBEAM_BAD_SIZE, "n = 2");
    sp.n_truth = (int)n;
    failures += check_periods(&sp, &ip, u_r - nr - n, u_r, delta, steps);
    if (nr == 4) {
        failures += check_linear(&sp, u_r - nr - n, delta, steps, log);
        sp.exact_velocity = 0;
    }
    failures += check_pid(&sp, u_r - nr - n, u_r, delta, steps, log);   /* x0 precedes x_ref0 */
    free(log);
    free(v);
    free(iv);
    printf("test_sim: %ld steps, %d failures\n", steps, failures);
    return failures != 0;
}
