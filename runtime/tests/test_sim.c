/* test_sim.c - replay the Python step loop of the simulator's fast loop (sim.bin). */
#include "flexbeam.h"
#include "vectors.h"

static flexbeam_inner_params ip;
static flexbeam_sim_params sp;
static flexbeam_sim_state st;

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
    free(log);
    free(v);
    free(iv);
    printf("test_sim: %ld steps, %d failures\n", steps, failures);
    return failures != 0;
}
