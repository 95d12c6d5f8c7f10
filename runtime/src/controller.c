/* controller.c - the two-rate controller: one-time check, inner sample, outer step with the explicit law and its fallback. */
#include <math.h>

#include "flexbeam.h"

static int finite_array(const flexbeam_real *v, long n)
{
    long i;
    if (!v) {
        return 0;
    }
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

static int finite_nonneg(flexbeam_real v)
{
    return isfinite(v) && v >= 0.0;
}

static int check_inner(const flexbeam_inner_params *p)
{
    long n = p->n;
    if (n < 1 || n > FLEXBEAM_MAX_STATES) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (!finite_array(p->K, n) || !finite_array(p->P, n * n) || !finite_array(p->Q, n * n)
        || !finite_array(p->PB, n)
        || (p->switching == FLEXBEAM_SWITCHING_ONE_STEP && !finite_array(p->step_row, n))
        || (p->switching != FLEXBEAM_SWITCHING_PAPER
            && p->switching != FLEXBEAM_SWITCHING_ONE_STEP)
        || (p->integrator != 0 && p->integrator != 1)) {
        return FLEXBEAM_BAD_PARAMS;
    }
    if (!(isfinite(p->c1) && isfinite(p->c2) && p->c1 >= 0.0 && p->c1 < p->c2
          && isfinite(p->c_relax) && finite_nonneg(p->epsilon)
          && finite_nonneg(p->sigma_disturbance) && finite_nonneg(p->integrator_bound)
          && finite_nonneg(p->integrator_gain) && isfinite(p->dt) && p->dt > 0.0
          && isfinite(p->input_limit) && p->input_limit > 0.0)) {
        return FLEXBEAM_BAD_PARAMS;
    }
    return FLEXBEAM_OK;
}

static int check_estimator(const flexbeam_estimator_params *e, int n_ref)
{
    long n = e->n;
    int i;
    if (n < 1 || n > FLEXBEAM_MAX_STATES || e->n_ref != n_ref || e->disturbance_index < 0
        || e->disturbance_index >= n || !e->ref_index) {
        return FLEXBEAM_BAD_SIZE;
    }
    for (i = 0; i < n_ref; ++i) {
        if (e->ref_index[i] < 0 || e->ref_index[i] >= n) {
            return FLEXBEAM_BAD_SIZE;
        }
    }
    if (!finite_array(e->A, n * n) || !finite_array(e->B, n)
        || !finite_array(e->C, FLEXBEAM_ESTIMATOR_OUTPUTS * n)
        || !finite_array(e->L, FLEXBEAM_ESTIMATOR_OUTPUTS * n) || !finite_array(e->K_modes, n)
        || !finite_nonneg(e->modes_limit) || !(isfinite(e->input_limit) && e->input_limit > 0.0)) {
        return FLEXBEAM_BAD_PARAMS;
    }
    if (e->nq < 0 || e->nq > FLEXBEAM_MAX_YOULA_STATES || (!e->QD && e->nq != 0)) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (e->QD && (!finite_array(e->QD, FLEXBEAM_YOULA_INPUTS)
                  || (e->nq > 0 && (!finite_array(e->QA, (long)e->nq * e->nq)
                                    || !finite_array(e->QB, FLEXBEAM_YOULA_INPUTS * (long)e->nq)
                                    || !finite_array(e->QC, e->nq))))) {
        return FLEXBEAM_BAD_PARAMS;
    }
    return flexbeam_youla_blocks_check(e);
}

int flexbeam_controller_check(const flexbeam_controller *c)
{
    long n, m;
    int status, i;
    if (!c || !c->inner) {
        return FLEXBEAM_BAD_PARAMS;
    }
    n = c->n_ref;
    m = c->n_constraints;
    if (n < 1 || n > FLEXBEAM_MAX_STATES || c->inner->n != n || c->steps_per_period < 1
        || c->base_index < 0 || c->base_index >= n || c->velocity_index < 0
        || c->velocity_index >= n || m < 1 || m > FLEXBEAM_MAX_CONSTRAINTS) {
        return FLEXBEAM_BAD_SIZE;
    }
    status = check_inner(c->inner);
    if (status) {
        return status;
    }
    if (c->estimator) {
        status = check_estimator(c->estimator, (int)n);
        if (status) {
            return status;
        }
    }
    if (!finite_array(c->Ad_ref, n * n) || !finite_array(c->Bd_ref, n)
        || !finite_array(c->Ad_period, n * n) || !finite_array(c->Bd_period, n)
        || !finite_array(c->H, m * n) || !finite_array(c->ref_lower, m)
        || !finite_array(c->ref_upper, m) || !(isfinite(c->budget) && c->budget > 0.0)
        || !(c->Bd_period[c->velocity_index] != 0.0)) {
        return FLEXBEAM_BAD_PARAMS;
    }
    for (i = 0; i < m; ++i) {
        if (!(c->ref_lower[i] < c->ref_upper[i])) {
            return FLEXBEAM_BAD_PARAMS;
        }
    }
    if (c->law) {
        status = flexbeam_pwa_check(c->law);
        if (status) {
            return status;
        }
        if (c->law->n_params != n || c->law->base_index != c->base_index
            || !(c->law->input_bound <= c->budget)) {
            return FLEXBEAM_BAD_LAW;
        }
        if (c->tail_start) {
            int r, nr = c->law->n_regions;
            long rows;
            if (c->tail_start[0] != 0) {
                return FLEXBEAM_BAD_LAW;
            }
            for (r = 0; r < nr; ++r) {
                int len = c->tail_start[r + 1] - c->tail_start[r];
                if (len < 0 || len > FLEXBEAM_MAX_PLAN) {
                    return FLEXBEAM_BAD_LAW;
                }
            }
            rows = c->tail_start[nr];
            if (rows > 0 && (!finite_array(c->tail_gain, rows * n)
                             || !finite_array(c->tail_offset, rows))) {
                return FLEXBEAM_BAD_LAW;
            }
        }
    } else if (c->tail_start) {
        return FLEXBEAM_BAD_PARAMS;
    }
    return FLEXBEAM_OK;
}

static int vector_finite(const flexbeam_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

static void start_period(const flexbeam_controller *c, flexbeam_controller_state *s,
                         const flexbeam_real *x_period, flexbeam_real u_r)
{
    int i;
    for (i = 0; i < c->n_ref; ++i) {
        s->x_period[i] = x_period[i];
        s->x_ref[i] = x_period[i];
    }
    s->u_r = u_r;
    s->sample = 0;
}

int flexbeam_controller_init(const flexbeam_controller *c, flexbeam_controller_state *s,
                             const flexbeam_real *x_ref0, flexbeam_real target)
{
    int i, status = flexbeam_controller_check(c);
    if (status) {
        return status;
    }
    if (!vector_finite(x_ref0, c->n_ref) || !isfinite(target)) {
        return FLEXBEAM_NONFINITE_INPUT;
    }
    s->inner.delta_hat = 0.0;
    s->estimator.u_held = 0.0;
    for (i = 0; i < FLEXBEAM_MAX_STATES; ++i) {
        s->estimator.x[i] = 0.0;
        s->x_ref[i] = 0.0;
        s->x_period[i] = 0.0;
    }
    for (i = 0; i < FLEXBEAM_MAX_YOULA_STATES; ++i) {
        s->estimator.xq[i] = 0.0;
    }
    if (c->estimator) {
        for (i = 0; i < c->n_ref; ++i) {
            s->estimator.x[c->estimator->ref_index[i]] = x_ref0[i];
        }
    }
    start_period(c, s, x_ref0, 0.0);
    s->target = target;
    s->region = -1;
    s->plan_length = 0;
    s->plan_next = 0;
    s->plan_target = target;
    return FLEXBEAM_OK;
}

int flexbeam_controller_inner_step(const flexbeam_controller *c, flexbeam_controller_state *s,
                                   const flexbeam_real *measurement, flexbeam_inner_output *out)
{
    int status;
    if (s->sample < 0 || s->sample >= c->steps_per_period) {
        out->u = 0.0;
        out->V = 0.0;
        out->sigma = 0.0;
        out->zPB = 0.0;
        out->Kz = 0.0;
        return FLEXBEAM_BAD_SIZE;
    }
    if (c->estimator) {
        status = flexbeam_estimated_inner_step(c->inner, c->estimator, &s->estimator, &s->inner,
                                               measurement, s->x_ref, s->u_r, out);
    } else {
        status = flexbeam_inner_step(c->inner, &s->inner, measurement, s->x_ref, s->u_r, out);
    }
    flexbeam_propagate(c->n_ref, c->Ad_ref, c->Bd_ref, s->u_r, s->x_ref);
    s->sample += 1;
    return status;
}

/* Whether y = H x lies inside [ref_lower, ref_upper]. */
static int inside_reference_set(const flexbeam_controller *c, const flexbeam_real *x)
{
    int i, j, n = c->n_ref;
    for (i = 0; i < c->n_constraints; ++i) {
        const flexbeam_real *h = c->H + (long)i * n;
        flexbeam_real y = 0.0;
        for (j = 0; j < n; ++j) {
            y += h[j] * x[j];
        }
        if (!(y >= c->ref_lower[i] && y <= c->ref_upper[i])) {
            return 0;
        }
    }
    return 1;
}

/* Store the rest of region r's plan at theta = x - target e_base. */
static void store_tail(const flexbeam_controller *c, flexbeam_controller_state *s, int r,
                       const flexbeam_real *x, flexbeam_real target)
{
    int j, i, n = c->n_ref, first, len;
    s->plan_length = 0;
    s->plan_next = 0;
    s->plan_target = target;
    if (!c->tail_start) {
        return;
    }
    first = c->tail_start[r];
    len = c->tail_start[r + 1] - first;
    if (len < 0 || len > FLEXBEAM_MAX_PLAN) {
        return;                                 /* refused by the check; never followed */
    }
    for (j = 0; j < len; ++j) {
        const flexbeam_real *f = c->tail_gain + (long)(first + j) * n;
        flexbeam_real u = c->tail_offset[first + j];
        for (i = 0; i < n; ++i) {
            u += f[i] * (i == c->base_index ? x[i] - target : x[i]);
        }
        s->plan[j] = u;
    }
    s->plan_length = len;
}

int flexbeam_controller_outer_step(const flexbeam_controller *c, flexbeam_controller_state *s,
                                   flexbeam_real target, flexbeam_outer_output *out)
{
    flexbeam_real x_next[FLEXBEAM_MAX_STATES], x_try[FLEXBEAM_MAX_STATES], u = 0.0;
    int i, n = c->n_ref, region = -1, law_status = FLEXBEAM_OK, action, status = FLEXBEAM_OK;
    int at_rest = isfinite(target);

    if (!c->law) {
        return FLEXBEAM_BAD_PARAMS;
    }
    for (i = 0; i < n; ++i) {
        x_next[i] = s->x_period[i];
    }
    flexbeam_propagate(n, c->Ad_period, c->Bd_period, s->u_r, x_next);
    for (i = 0; i < n && at_rest; ++i) {
        flexbeam_real rest = i == c->base_index ? target : 0.0;
        at_rest = FLEXBEAM_FABS(x_next[i] - rest) <= FLEXBEAM_REST_TOLERANCE;
    }
    law_status = flexbeam_pwa_reference_input(c->law, x_next, target, &u, &region);
    if (region >= 0) {
        action = FLEXBEAM_OUTER_LAW;
        store_tail(c, s, region, x_next, target);
    } else if (at_rest) {
        action = FLEXBEAM_OUTER_AT_REST;
        u = 0.0;
        s->plan_length = 0;
    } else if (s->plan_next < s->plan_length && target == s->plan_target
               && FLEXBEAM_FABS(s->plan[s->plan_next]) <= c->budget * (1.0 + 1e-6)) {
        action = FLEXBEAM_OUTER_TAIL;
        u = s->plan[s->plan_next];
        s->plan_next += 1;
        status = FLEXBEAM_FALLBACK_TAIL | law_status;
    } else {
        /* the brake, if the next grid state stays in X'; else hold */
        flexbeam_real v_free = 0.0;
        const flexbeam_real *row = c->Ad_period + (long)c->velocity_index * n;
        s->plan_length = 0;
        for (i = 0; i < n; ++i) {
            v_free += row[i] * x_next[i];
        }
        u = -v_free / c->Bd_period[c->velocity_index];
        if (!(u <= c->budget)) {
            u = u > c->budget ? c->budget : 0.0;        /* NaN (non-finite state): 0 */
        } else if (u < -c->budget) {
            u = -c->budget;
        }
        for (i = 0; i < n; ++i) {
            x_try[i] = x_next[i];
        }
        flexbeam_propagate(n, c->Ad_period, c->Bd_period, u, x_try);
        if (inside_reference_set(c, x_try)) {
            action = FLEXBEAM_OUTER_BRAKE;
            status = FLEXBEAM_FALLBACK_BRAKE | law_status;
        } else {
            action = FLEXBEAM_OUTER_HOLD;
            status = FLEXBEAM_FALLBACK_HOLD | law_status;
            u = 0.0;
        }
    }
    start_period(c, s, x_next, u);
    if (isfinite(target)) {
        s->target = target;
    }
    s->region = region;
    if (out) {
        out->u_r = u;
        out->region = region;
        out->action = action;
        out->law_status = law_status;
    }
    return status;
}

int flexbeam_controller_hold(const flexbeam_controller *c, flexbeam_controller_state *s,
                             const flexbeam_real *x_period, flexbeam_real u_r)
{
    if (!vector_finite(x_period, c->n_ref) || !isfinite(u_r)) {
        return FLEXBEAM_NONFINITE_INPUT;
    }
    start_period(c, s, x_period, u_r);
    s->region = -1;
    return FLEXBEAM_OK;
}
