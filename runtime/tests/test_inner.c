/* test_inner.c - replay the Python reference of the inner-loop law; edge cases by hand. */
#include "flexbeam.h"
#include "vectors.h"

static flexbeam_inner_params params;

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "vectors";
    int failures = 0, status;
    long count, k, n, cases, pos, checked = 0;
    flexbeam_inner_state st;
    flexbeam_inner_output out;
    double *v = read_vectors(dir, "inner.bin", &count);

    n = (long)v[0];
    cases = (long)v[1];
    pos = load_inner_params(v, &params);
    CHECK(count == pos + cases * (2 * n + 7), "inner.bin has %ld doubles", count);

    for (k = 0; k < cases; ++k) {
        const double *c = v + pos + k * (2 * n + 7);
        const double *x = c, *xr = c + n;
        double ur = c[2 * n], dh = c[2 * n + 1];
        double want_u = c[2 * n + 2], want_dh = c[2 * n + 3], want_V = c[2 * n + 5];
        int want_status = (int)c[2 * n + 4];
        st.delta_hat = dh;
        status = flexbeam_inner_step(&params, &st, x, xr, ur, &out);
        CHECK(status == want_status, "case %ld: status %d want %d", k, status, want_status);
        CHECK(close_enough(out.u, want_u, 1e-12, 1e-12), "case %ld: u %a want %a", k, out.u, want_u);
        CHECK(close_enough(st.delta_hat, want_dh, 1e-12, 1e-15), "case %ld: dh %a want %a", k,
              st.delta_hat, want_dh);
        CHECK(close_enough(out.V, want_V, 1e-12, 1e-300), "case %ld: V %a want %a", k, out.V, want_V);
        ++checked;
    }

    /* non-finite inputs: u = 0, estimate unchanged, status flag */
    {
        double x[FLEXBEAM_MAX_STATES] = {0}, xr[FLEXBEAM_MAX_STATES] = {0};
        x[1] = NAN;
        st.delta_hat = 0.25;
        status = flexbeam_inner_step(&params, &st, x, xr, 1.0, &out);
        CHECK(status == FLEXBEAM_NONFINITE_INPUT && out.u == 0.0 && st.delta_hat == 0.25,
              "NaN state: status %d u %g", status, out.u);
        x[1] = 0.0;
        status = flexbeam_inner_step(&params, &st, x, xr, INFINITY, &out);
        CHECK(status == FLEXBEAM_NONFINITE_INPUT && out.u == 0.0, "inf u_r: status %d", status);
        /* z = 0: u = u_r - delta_hat exactly */
        status = flexbeam_inner_step(&params, &st, x, xr, 1.0, &out);
        CHECK(status == FLEXBEAM_OK && out.u == 1.0 - 0.25 && st.delta_hat == 0.25,
              "z = 0: u %a", out.u);
        params.n = 0;
        CHECK(flexbeam_inner_step(&params, &st, x, xr, 1.0, &out) == FLEXBEAM_BAD_SIZE, "n = 0");
        params.n = (int)n;
    }
    free(v);
    printf("test_inner: %ld cases, %d failures\n", checked, failures);
    return failures != 0;
}
