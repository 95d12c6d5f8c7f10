/* sim.c - the simulator's fast loop: sensors, inner law, saturation, friction, exact ZOH steps. */
#include <math.h>

#include "flexbeam.h"

static double quantise(double v, double q)
{
    return q > 0.0 ? q * floor(v / q + 0.5) : v;
}

static double dot(int n, const double *a, const double *b)
{
    double s = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        s += a[i] * b[i];
    }
    return s;
}

int flexbeam_sim_run(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                     flexbeam_inner_state *is, flexbeam_sim_state *st, int steps,
                     const double *u_r, const double *delta, const double *noise,
                     double *log)
{
    const int n = sp->n_truth, nr = sp->n_ref;
    const int ib = n - 2, iv = n - 1;            /* base position / velocity in the truth */
    double meas[FLEXBEAM_MAX_STATES], x_before[FLEXBEAM_MAX_STATES];
    flexbeam_inner_output out;
    int k, status_all = FLEXBEAM_OK;

    if (n < 4 || n > FLEXBEAM_MAX_STATES || nr != ip->n || nr < 4 || steps < 0) {
        return FLEXBEAM_BAD_SIZE;
    }
    for (k = 0; k < steps; ++k) {
        double tip = dot(n, sp->tip_row, st->x), base = st->x[ib];
        double w, w_rate = 0.0, v_base = 0.0;
        double u, s_u, drive, fric = 0.0, v_before = st->x[iv], p_before = st->x[ib];
        int status, i;
        if (noise) {
            tip += noise[2 * k];
            base += noise[2 * k + 1];
        }
        tip = quantise(tip, sp->quantum);
        base = quantise(base, sp->quantum);
        w = tip - base;
        if (sp->exact_velocity) {
            for (i = 0; i + 1 < ib; i += 2) {
                w_rate += sp->tip_row[i] * st->x[i + 1];
            }
            v_base = st->x[iv];
        } else if (st->primed) {
            w_rate = (w - (st->last_tip - st->last_base)) / sp->dt;
            v_base = (base - st->last_base) / sp->dt;
        }
        st->last_tip = tip;
        st->last_base = base;
        st->primed = 1;
        /* the controller's state: q1 = w / phi1(L), q1' = w' / phi1(L), p_b, p_b' */
        for (i = 0; i < nr; ++i) {
            meas[i] = 0.0;
        }
        meas[0] = w / sp->phi1_tip;
        meas[1] = w_rate / sp->phi1_tip;
        meas[nr - 2] = base;
        meas[nr - 1] = v_base;
        status = flexbeam_inner_step(ip, is, meas, st->x_ref, u_r[k], &out);
        status_all |= status;
        u = out.u;
        s_u = flexbeam_saturate(u, sp->input_limit);
        drive = s_u + delta[k];
        if (sp->adversarial > 0.0 && out.zPB != 0.0) {
            drive += out.zPB > 0.0 ? sp->adversarial : -sp->adversarial;
        }
        if (log) {
            double *row = log + (long)k * FLEXBEAM_SIM_LOG;
            double pe = dot(n, sp->tip_row, st->x), wr = 0.0;
            for (i = 0; i + 1 < ib; i += 2) {
                wr += sp->tip_row[i] * st->x[i + 1];
            }
            row[0] = u;
            row[1] = s_u;
            row[2] = pe;
            row[3] = pe - st->x[ib];
            row[4] = wr;
            row[5] = st->x[ib];
            row[6] = st->x[iv];
            row[7] = out.V;
            row[8] = (double)status;
        }
        /* Coulomb friction, in volts: opposes the velocity; holds a slow stage whose drive
         * is below it (the modal coupling is neglected in that test). Its force never exceeds
         * the Coulomb level, so the friction stays a matched disturbance |F| <= F_c. */
        if (sp->coulomb > 0.0) {
            if (st->stuck || fabs(v_before) < sp->stick_velocity) {
                if (fabs(drive) <= sp->coulomb) {
                    fric = -drive;
                    st->stuck = 1;
                } else {
                    fric = drive > 0.0 ? -sp->coulomb : sp->coulomb;
                    st->stuck = 0;
                }
            } else {
                fric = v_before > 0.0 ? -sp->coulomb : sp->coulomb;
            }
        }
        for (i = 0; i < n; ++i) {
            x_before[i] = st->x[i];
        }
        flexbeam_propagate(n, sp->Ad, sp->Bd, drive + fric, st->x);
        if (sp->coulomb > 0.0) {
            if (st->stuck) {
                st->x[iv] = 0.0;                /* a stuck stage stays stuck */
                st->x[ib] = p_before;
            } else if (v_before != 0.0 && st->x[iv] * v_before < 0.0) {
                if (fabs(drive) <= sp->coulomb) {
                    st->x[iv] = 0.0;            /* friction stops the stage and holds it */
                    st->stuck = 1;
                } else {
                    /* the stage reverses within the step: the friction changes sign at the
                     * crossing (fraction theta of the step); redo the step with its mean */
                    double theta = v_before / (v_before - st->x[iv]);
                    fric = (v_before > 0.0 ? sp->coulomb : -sp->coulomb) * (1.0 - 2.0 * theta);
                    for (i = 0; i < n; ++i) {
                        st->x[i] = x_before[i];
                    }
                    flexbeam_propagate(n, sp->Ad, sp->Bd, drive + fric, st->x);
                }
            }
        }
        flexbeam_propagate(nr, sp->Ad_ref, sp->Bd_ref, u_r[k], st->x_ref);
    }
    return status_all;
}
