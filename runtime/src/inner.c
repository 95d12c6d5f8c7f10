/* inner.c - the inner-loop law (16)-(18) with the projection integral action (24)-(26). */
#include <math.h>

#include "flexbeam.h"

static int all_finite(int n, const double *v)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

/* sigma_1 of (18) with D' = D + epsilon; zero when z^T P B = 0 or z^T Q z >= 2 |z^T P B| D'. */
static double sigma_1(double zQz, double zPB, double d_total)
{
    double a = fabs(zPB);
    if (a == 0.0 || zQz >= 2.0 * a * d_total) {
        return 0.0;
    }
    return (zPB > 0.0 ? d_total : -d_total) - zQz / (2.0 * zPB);
}

int flexbeam_inner_step(const flexbeam_inner_params *p, flexbeam_inner_state *s,
                        const double *x, const double *x_r, double u_r,
                        flexbeam_inner_output *out)
{
    double z[FLEXBEAM_MAX_STATES];
    double V = 0.0, zQz = 0.0, zPB = 0.0, Kz = 0.0, sig, u;
    int n = p->n, i, j, status = FLEXBEAM_OK;

    out->u = 0.0;
    out->V = 0.0;
    out->sigma = 0.0;
    out->zPB = 0.0;
    out->Kz = 0.0;
    if (n < 1 || n > FLEXBEAM_MAX_STATES) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (!all_finite(n, x) || !all_finite(n, x_r) || !isfinite(u_r)) {
        return FLEXBEAM_NONFINITE_INPUT;
    }
    for (i = 0; i < n; ++i) {
        z[i] = x[i] - x_r[i];
    }
    for (i = 0; i < n; ++i) {
        const double *Pi = p->P + i * n, *Qi = p->Q + i * n;
        double pz = 0.0, qz = 0.0;
        for (j = 0; j < n; ++j) {
            pz += Pi[j] * z[j];
            qz += Qi[j] * z[j];
        }
        V += z[i] * pz;
        zQz += z[i] * qz;
        zPB += z[i] * p->PB[i];
        Kz += p->K[i] * z[i];
    }
    if (V <= p->c1) {
        sig = Kz;
    } else {
        double s1 = sigma_1(zQz, zPB, p->sigma_disturbance + p->epsilon);
        if (V <= p->c2) {
            sig = ((V - p->c1) * s1 + (p->c2 - V) * Kz) / (p->c2 - p->c1);
        } else {
            status |= FLEXBEAM_OUTSIDE_OMEGA;
            if (p->c_relax <= p->c2) {
                sig = s1;
            } else if (V < p->c_relax) {
                sig = ((p->c_relax - V) * s1 + (V - p->c2) * Kz) / (p->c_relax - p->c2);
            } else {
                sig = Kz;
            }
        }
    }
    u = u_r - sig;
    if (p->integrator) {
        double dh;
        u -= s->delta_hat;
        dh = s->delta_hat + p->dt * 2.0 * p->integrator_gain * zPB;
        if (dh > p->integrator_bound) {
            dh = p->integrator_bound;
        } else if (dh < -p->integrator_bound) {
            dh = -p->integrator_bound;
        }
        s->delta_hat = dh;
    }
    if (fabs(u) > p->input_limit) {
        status |= FLEXBEAM_SATURATED;
    }
    out->u = u;
    out->V = V;
    out->sigma = sig;
    out->zPB = zPB;
    out->Kz = Kz;
    return status;
}
