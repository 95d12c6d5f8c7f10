/* sim.c - the simulator's fast loops (C1's inner law, the baselines' motor PID): sensors, friction, exact ZOH steps. */
#include <math.h>
#include <stddef.h>

#include "flexbeam_sim.h"

/* The plant's pieces are written once, as inline bodies with the sizes as arguments. The
 * public functions call them with the parameters' sizes; the fast loops call them from one
 * function per fixed size (the constants unroll the loops and keep the scratch in
 * registers: the same operations in the same order, so the same bits) and from a generic
 * fallback for every other size. */
#ifndef FLEXBEAM_GENERIC_KERNELS_ONLY  /* 1: the generic bodies only (test_fixed_kernels.c) */
#define FLEXBEAM_GENERIC_KERNELS_ONLY 0
#endif
#if defined(__GNUC__) || defined(__clang__)
#define SIM_INLINE static inline __attribute__((always_inline))
#else
#define SIM_INLINE static inline
#endif

SIM_INLINE double quantise(double v, double q)
{
    return q > 0.0 ? q * floor(v / q + 0.5) : v;
}

/* The truth plant's exact ZOH step x <- Ad x + Bd u, in double whatever the controller's
 * real type (the plant is the simulator's, not the target's). */
SIM_INLINE void plant_step(int n, const double *Ad, const double *Bd, double u, double *x)
{
    double next[FLEXBEAM_MAX_STATES];
    int i, j;
    for (i = 0; i < n; ++i) {
        double acc = Bd[i] * u;
        const double *row = Ad + (long)i * n;
        for (j = 0; j < n; ++j) {
            acc += row[j] * x[j];
        }
        next[i] = acc;
    }
    for (i = 0; i < n; ++i) {
        x[i] = next[i];
    }
}

SIM_INLINE double dot(int n, const double *a, const double *b)
{
    double s = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        s += a[i] * b[i];
    }
    return s;
}

/* The sensors: quantised tip and base positions (noise added first), velocities by backward
 * differences (or exact); the controller's one-mode state q1 = w / phi1(L), q1', p_b, p_b'. */
/* Returns the true tip position tip_row x (the log row's, before noise and quantum). */
SIM_INLINE double measure(const flexbeam_sim_params *sp, int n, int nr, flexbeam_sim_state *st,
                          const double *noise_k, double *meas, double *y)
{
    const int ib = n - 2, iv = n - 1;
    const double tip_true = dot(n, sp->tip_row, st->x);
    double tip = tip_true, base = st->x[ib];
    double w, w_rate = 0.0, v_base = 0.0;
    int i;
    if (noise_k) {
        tip += noise_k[0];
        base += noise_k[1];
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
    for (i = 0; i < nr; ++i) {
        meas[i] = 0.0;
    }
    meas[0] = w / sp->phi1_tip;
    meas[1] = w_rate / sp->phi1_tip;
    meas[nr - 2] = base;
    meas[nr - 1] = v_base;
    y[0] = w;
    y[1] = base;
    return tip_true;
}

void flexbeam_plant_measure(const flexbeam_sim_params *sp, flexbeam_sim_state *st,
                            const double *noise_k, double *meas, double *y)
{
    (void)measure(sp, sp->n_truth, sp->n_ref, st, noise_k, meas, y);
}

double flexbeam_plant_strain(const flexbeam_sim_params *sp, const flexbeam_sim_state *st)
{
    return dot(sp->n_truth, sp->strain_row, st->x);
}

/* One log row: u, S(u), then the true tip position, deflection, its rate, base position and
 * velocity, V and the status. */
SIM_INLINE void log_row(const flexbeam_sim_params *sp, int n, const flexbeam_sim_state *st,
                        double pe, double u, double s_u, double V, int status, double *row)
{
    const int ib = n - 2, iv = n - 1;
    double wr = 0.0;
    int i;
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
    row[7] = V;
    row[8] = (double)status;
}

void flexbeam_plant_log_row(const flexbeam_sim_params *sp, const flexbeam_sim_state *st, double u,
                            double s_u, double V, int status, double *row)
{
    log_row(sp, sp->n_truth, st, dot(sp->n_truth, sp->tip_row, st->x), u, s_u, V, status, row);
}

/* The truth plant over one step with `drive` = S(u) + Delta' (V) held, plus Coulomb friction,
 * in volts: it opposes the velocity and holds a slow stage whose drive is below it (the
 * modal coupling is neglected in that test). Its force never exceeds the Coulomb level, so
 * the friction stays a matched disturbance |F| <= F_c. */
SIM_INLINE void advance(const flexbeam_sim_params *sp, int n, flexbeam_sim_state *st, double drive)
{
    const int ib = n - 2, iv = n - 1;
    const double fc = sp->coulomb;
    double x_before[FLEXBEAM_MAX_STATES], fric = 0.0;
    double v_before = st->x[iv], p_before = st->x[ib];
    int i;
    if (fc > 0.0) {
        if (st->stuck || fabs(v_before) < sp->stick_velocity) {
            if (fabs(drive) <= fc) {
                fric = -drive;
                st->stuck = 1;
            } else {
                fric = drive > 0.0 ? -fc : fc;
                st->stuck = 0;
            }
        } else {
            fric = v_before > 0.0 ? -fc : fc;
        }
    }
    if (fc > 0.0) {
        for (i = 0; i < n; ++i) {
            x_before[i] = st->x[i];     /* for a step redone after a reversal */
        }
    }
    plant_step(n, sp->Ad, sp->Bd, drive + fric, st->x);
    if (fc > 0.0) {
        if (st->stuck) {
            st->x[iv] = 0.0;                /* a stuck stage stays stuck */
            st->x[ib] = p_before;
        } else if (v_before != 0.0 && st->x[iv] * v_before < 0.0) {
            if (fabs(drive) <= fc) {
                st->x[iv] = 0.0;            /* friction stops the stage and holds it */
                st->stuck = 1;
            } else {
                /* the stage reverses within the step: the friction changes sign at the
                 * crossing (fraction theta of the step); redo the step with its mean */
                double theta = v_before / (v_before - st->x[iv]);
                fric = (v_before > 0.0 ? fc : -fc) * (1.0 - 2.0 * theta);
                for (i = 0; i < n; ++i) {
                    st->x[i] = x_before[i];
                }
                plant_step(n, sp->Ad, sp->Bd, drive + fric, st->x);
            }
        }
    }
}

void flexbeam_plant_advance(const flexbeam_sim_params *sp, flexbeam_sim_state *st, double drive)
{
    advance(sp, sp->n_truth, st, drive);
}

#ifndef FLEXBEAM_FLOAT   /* the fast loops call the controller with double arrays */
static int sizes_ok(const flexbeam_sim_params *sp, int steps)
{
    return sp->n_truth >= 4 && sp->n_truth <= FLEXBEAM_MAX_STATES && sp->n_ref >= 4
           && sp->n_ref <= FLEXBEAM_MAX_STATES && steps >= 0 && (sp->delay == 0 || sp->delay == 1);
}

/* The fast loop of C1: the inner law on the differenced measurements or (estimated = 1:
 * ep != NULL) on the estimated state (ep, es); n = sp->n_truth and nr = sp->n_ref. With the
 * law on the estimated state the differenced measurements are computed and never read, and
 * a constant `estimated` lets the compiler drop them (four divisions a step). */
SIM_INLINE int run_c1_sized(const flexbeam_sim_params *sp, int n, int nr, int estimated,
                            const flexbeam_inner_params *ip, const flexbeam_estimator_params *ep,
                            flexbeam_estimator_state *es, flexbeam_inner_state *is,
                            flexbeam_sim_state *st, int steps, const double *u_r,
                            const double *delta, const double *noise, double *log)
{
    double meas[FLEXBEAM_MAX_STATES], y[FLEXBEAM_ESTIMATOR_OUTPUTS];
    flexbeam_inner_output out;
    int k, status_all = FLEXBEAM_OK;

    for (k = 0; k < steps; ++k) {
        double u, s_u, drive, tip;
        int status;
        tip = measure(sp, n, nr, st, noise ? noise + 2 * k : NULL, meas, y);
        if (estimated) {
            status = flexbeam_estimated_inner_step(ip, ep, es, is, y, st->x_ref, u_r[k], &out);
            if (status & FLEXBEAM_BAD_SIZE) {
                return FLEXBEAM_BAD_SIZE;
            }
        } else {
            status = flexbeam_inner_step(ip, is, meas, st->x_ref, u_r[k], &out);
        }
        status_all |= status;
        u = out.u;
        s_u = flexbeam_saturate(u, sp->input_limit);
        if (sp->delay) {            /* computed now, applied from the next sample on */
            double held = st->u_held;
            st->u_held = s_u;
            s_u = held;
        }
        drive = s_u + delta[k];
        if (sp->adversarial > 0.0 && out.zPB != 0.0) {
            drive += out.zPB > 0.0 ? sp->adversarial : -sp->adversarial;
        }
        if (log) {
            log_row(sp, n, st, tip, u, s_u, out.V, status, log + (long)k * FLEXBEAM_SIM_LOG);
        }
        advance(sp, n, st, drive);
        flexbeam_propagate(nr, sp->Ad_ref, sp->Bd_ref, u_r[k], st->x_ref);
    }
    return status_all;
}

/* One fixed-size kernel: the 3-mode truth (n = 8) under the one-mode law (nr = 4), every
 * shipped config's; every other size runs the generic fallback. */
static int run_c1_8_4(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                      const flexbeam_estimator_params *ep, flexbeam_estimator_state *es,
                      flexbeam_inner_state *is, flexbeam_sim_state *st, int steps,
                      const double *u_r, const double *delta, const double *noise, double *log)
{
    return ep ? run_c1_sized(sp, 8, 4, 1, ip, ep, es, is, st, steps, u_r, delta, noise, log)
              : run_c1_sized(sp, 8, 4, 0, ip, ep, es, is, st, steps, u_r, delta, noise, log);
}

static int run_c1_any(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                      const flexbeam_estimator_params *ep, flexbeam_estimator_state *es,
                      flexbeam_inner_state *is, flexbeam_sim_state *st, int steps,
                      const double *u_r, const double *delta, const double *noise, double *log)
{
    return run_c1_sized(sp, sp->n_truth, sp->n_ref, ep != NULL, ip, ep, es, is, st, steps, u_r,
                        delta, noise, log);
}

static int run_c1(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                  const flexbeam_estimator_params *ep, flexbeam_estimator_state *es,
                  flexbeam_inner_state *is, flexbeam_sim_state *st, int steps,
                  const double *u_r, const double *delta, const double *noise, double *log)
{
    if (!sizes_ok(sp, steps) || sp->n_ref != ip->n) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (sp->n_truth == 8 && sp->n_ref == 4 && !FLEXBEAM_GENERIC_KERNELS_ONLY) {
        return run_c1_8_4(sp, ip, ep, es, is, st, steps, u_r, delta, noise, log);
    }
    return run_c1_any(sp, ip, ep, es, is, st, steps, u_r, delta, noise, log);
}

int flexbeam_sim_run(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                     flexbeam_inner_state *is, flexbeam_sim_state *st, int steps,
                     const double *u_r, const double *delta, const double *noise,
                     double *log)
{
    return run_c1(sp, ip, NULL, NULL, is, st, steps, u_r, delta, noise, log);
}

int flexbeam_sim_run_estimated(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                               const flexbeam_estimator_params *ep,
                               flexbeam_estimator_state *es, flexbeam_inner_state *is,
                               flexbeam_sim_state *st, int steps, const double *u_r,
                               const double *delta, const double *noise, double *log)
{
    if (!ep || !es) {
        return FLEXBEAM_BAD_SIZE;
    }
    return run_c1(sp, ip, ep, es, is, st, steps, u_r, delta, noise, log);
}

int flexbeam_sim_run_periods(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                             const flexbeam_estimator_params *ep, flexbeam_estimator_state *es,
                             flexbeam_inner_state *is, flexbeam_sim_state *st, int periods,
                             int period_steps, const double *x_ref_start, const double *u_r,
                             const double *delta, const double *noise, double *log)
{
    const int nr = sp->n_ref;
    int p, i, status_all = FLEXBEAM_OK;
    if (periods < 0 || period_steps < 0 || !sizes_ok(sp, 0) || (ep && !es)) {
        return FLEXBEAM_BAD_SIZE;
    }
    for (p = 0; p < periods; ++p) {
        const long at = (long)p * period_steps;
        int status;
        for (i = 0; i < nr; ++i) {
            st->x_ref[i] = x_ref_start[(long)p * nr + i];
        }
        status = run_c1(sp, ip, ep, es, is, st, period_steps, u_r + at, delta + at,
                        noise ? noise + 2 * at : NULL, log ? log + at * FLEXBEAM_SIM_LOG : NULL);
        if (status & FLEXBEAM_BAD_SIZE) {
            return FLEXBEAM_BAD_SIZE;
        }
        status_all |= status;
    }
    return status_all;
}

/* The baselines' loops after their law: a non-finite u stops the run; else S(u), the status
 * (saturated or 0), the log row and the plant step with S(u) + Delta' (tip: the true tip
 * position sensed at the start of the sample). */
SIM_INLINE int apply_command(const flexbeam_sim_params *sp, int n, flexbeam_sim_state *st,
                             double tip, double u, double delta_k, double *row)
{
    double s_u;
    int status = FLEXBEAM_OK;
    if (!isfinite(u)) {
        return FLEXBEAM_NONFINITE_INPUT;
    }
    s_u = flexbeam_saturate(u, sp->input_limit);
    if (fabs(u) > sp->input_limit) {
        status = FLEXBEAM_SATURATED;
    }
    if (row) {
        log_row(sp, n, st, tip, u, s_u, 0.0, status, row);
    }
    advance(sp, n, st, s_u + delta_k);
    return status;
}

/* The motor PID loop (C3, C4, ZV, ZVD, Ruckig); n = sp->n_truth, nr = sp->n_ref. */
SIM_INLINE int pid_sized(const flexbeam_sim_params *sp, int n, int nr, const double *gains,
                         double *integral, flexbeam_sim_state *st, int steps,
                         const double *reference, const double *delta, const double *noise,
                         double *log)
{
    const double kg = gains[FLEXBEAM_PID_STRAIN_GAIN];
    double meas[FLEXBEAM_MAX_STATES], y[FLEXBEAM_ESTIMATOR_OUTPUTS];
    int k, status_all = FLEXBEAM_OK;

    for (k = 0; k < steps; ++k) {
        const double *r = reference + 3 * k;
        double e, u, tip;
        int status;
        const double g = kg != 0.0 ? dot(n, sp->strain_row, st->x) / gains[FLEXBEAM_PID_STRAIN_UNIT]
                                   : 0.0;
        tip = measure(sp, n, nr, st, noise ? noise + 2 * k : NULL, meas, y);
        e = meas[nr - 2] - r[0];
        *integral += e * sp->dt;
        u = gains[FLEXBEAM_PID_FEEDFORWARD] * r[2] - gains[FLEXBEAM_PID_KP] * e
            - gains[FLEXBEAM_PID_KI] * *integral - gains[FLEXBEAM_PID_KD] * (meas[nr - 1] - r[1]);
        if (kg != 0.0) {        /* C4: u -= k_g g sgn(p_b') S, S += |p_b'| g dt */
            const double v = meas[nr - 1];
            const double sgn = v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0);
            integral[1] += fabs(v) * g * sp->dt;
            u -= kg * g * sgn * integral[1];
        }
        status = apply_command(sp, n, st, tip, u, delta[k],
                               log ? log + (long)k * FLEXBEAM_SIM_LOG : NULL);
        if (status == FLEXBEAM_NONFINITE_INPUT) {
            return status;
        }
        status_all |= status;
    }
    return status_all;
}

static int pid_8_4(const flexbeam_sim_params *sp, const double *gains, double *integral,
                   flexbeam_sim_state *st, int steps, const double *reference,
                   const double *delta, const double *noise, double *log)
{
    return pid_sized(sp, 8, 4, gains, integral, st, steps, reference, delta, noise, log);
}

static int pid_any(const flexbeam_sim_params *sp, const double *gains, double *integral,
                   flexbeam_sim_state *st, int steps, const double *reference,
                   const double *delta, const double *noise, double *log)
{
    return pid_sized(sp, sp->n_truth, sp->n_ref, gains, integral, st, steps, reference, delta,
                     noise, log);
}

int flexbeam_pid_run(const flexbeam_sim_params *sp, const double *gains, double *integral,
                     flexbeam_sim_state *st, int steps, const double *reference,
                     const double *delta, const double *noise, double *log)
{
    if (!sizes_ok(sp, steps)) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (sp->n_truth == 8 && sp->n_ref == 4 && !FLEXBEAM_GENERIC_KERNELS_ONLY) {
        return pid_8_4(sp, gains, integral, st, steps, reference, delta, noise, log);
    }
    return pid_any(sp, gains, integral, st, steps, reference, delta, noise, log);
}

/* The linear output-feedback loop (C2); n = sp->n_truth, nr = sp->n_ref. */
SIM_INLINE int linear_sized(const flexbeam_sim_params *sp, int n, int nr, const double *K,
                            const double *PB, double gamma, double *integral,
                            flexbeam_sim_state *st, int steps, const double *reference,
                            const double *delta, const double *noise, double *log)
{
    double meas[FLEXBEAM_MAX_STATES], y[FLEXBEAM_ESTIMATOR_OUTPUTS], e[FLEXBEAM_MAX_STATES];
    int k, i, status_all = FLEXBEAM_OK;

    for (k = 0; k < steps; ++k) {
        const double *r = reference + (long)nr * k;
        double u, tip;
        int status;
        tip = measure(sp, n, nr, st, noise ? noise + 2 * k : NULL, meas, y);
        for (i = 0; i < nr; ++i) {
            e[i] = meas[i] - r[i];
            integral[i] += e[i] * sp->dt;
        }
        u = -dot(nr, K, e) - gamma * dot(nr, PB, integral);
        status = apply_command(sp, n, st, tip, u, delta[k],
                               log ? log + (long)k * FLEXBEAM_SIM_LOG : NULL);
        if (status == FLEXBEAM_NONFINITE_INPUT) {
            return status;
        }
        status_all |= status;
    }
    return status_all;
}

static int linear_8_4(const flexbeam_sim_params *sp, const double *K, const double *PB,
                      double gamma, double *integral, flexbeam_sim_state *st, int steps,
                      const double *reference, const double *delta, const double *noise,
                      double *log)
{
    return linear_sized(sp, 8, 4, K, PB, gamma, integral, st, steps, reference, delta, noise,
                        log);
}

static int linear_any(const flexbeam_sim_params *sp, const double *K, const double *PB,
                      double gamma, double *integral, flexbeam_sim_state *st, int steps,
                      const double *reference, const double *delta, const double *noise,
                      double *log)
{
    return linear_sized(sp, sp->n_truth, sp->n_ref, K, PB, gamma, integral, st, steps,
                        reference, delta, noise, log);
}

int flexbeam_linear_run(const flexbeam_sim_params *sp, const double *K, const double *PB,
                        double gamma, double *integral, flexbeam_sim_state *st, int steps,
                        const double *reference, const double *delta, const double *noise,
                        double *log)
{
    if (!sizes_ok(sp, steps)) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (sp->n_truth == 8 && sp->n_ref == 4 && !FLEXBEAM_GENERIC_KERNELS_ONLY) {
        return linear_8_4(sp, K, PB, gamma, integral, st, steps, reference, delta, noise, log);
    }
    return linear_any(sp, K, PB, gamma, integral, st, steps, reference, delta, noise, log);
}
#endif
