/* locate.c - point location in the explicit piecewise-affine law (29): kd-tree, then half-spaces. */
#include <math.h>

#include "flexbeam.h"

static int inside(const flexbeam_pwa *law, int i, const double *theta)
{
    int r, j, p = law->n_params;
    for (r = law->row_start[i]; r < law->row_start[i + 1]; ++r) {
        const double *a = law->A_rows + (long)r * p;
        double s = 0.0;
        for (j = 0; j < p; ++j) {
            s += a[j] * theta[j];
        }
        if (s > law->b[r] + law->tolerance) {
            return 0;
        }
    }
    return 1;
}

int flexbeam_pwa_evaluate(const flexbeam_pwa *law, const double *theta, double *u, int *region)
{
    int j, k = 0, it, p = law->n_params;
    *u = 0.0;
    *region = -1;
    for (j = 0; j < p; ++j) {
        if (!isfinite(theta[j])) {
            return FLEXBEAM_NONFINITE_INPUT;
        }
        if (theta[j] < law->lower[j] - law->tolerance || theta[j] > law->upper[j] + law->tolerance) {
            return FLEXBEAM_OUTSIDE_PARTITION;
        }
    }
    if (law->n_regions <= 0) {
        return FLEXBEAM_OUTSIDE_PARTITION;
    }
    while (law->node_dim[k] >= 0) {
        k = theta[law->node_dim[k]] <= law->node_split[k] ? law->node_left[k] : law->node_right[k];
    }
    for (it = law->node_left[k]; it < law->node_right[k]; ++it) {
        int i = law->leaf_items[it];
        if (inside(law, i, theta)) {
            const double *f = law->gain + (long)i * p;
            double s = law->offset[i];
            for (j = 0; j < p; ++j) {
                s += f[j] * theta[j];
            }
            *u = s;
            *region = i;
            return FLEXBEAM_OK;
        }
    }
    return FLEXBEAM_OUTSIDE_PARTITION;
}

int flexbeam_pwa_reference_input(const flexbeam_pwa *law, const double *x_r, double target,
                                 double *u, int *region)
{
    double theta[FLEXBEAM_MAX_STATES];
    int j, status, p = law->n_params;
    *u = 0.0;
    *region = -1;
    if (p < 1 || p > FLEXBEAM_MAX_STATES || law->base_index < 0 || law->base_index >= p) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (!isfinite(target)) {
        return FLEXBEAM_NONFINITE_INPUT;
    }
    for (j = 0; j < p; ++j) {
        theta[j] = x_r[j];
    }
    theta[law->base_index] -= target;
    status = flexbeam_pwa_evaluate(law, theta, u, region);
    if (status == FLEXBEAM_OK) {
        double pb = x_r[law->base_index];
        double hi1 = target + law->base_hi[*region], hi2 = pb + law->travel_hi[*region];
        double lo1 = target + law->base_lo[*region], lo2 = pb + law->travel_lo[*region];
        double hi = hi1 < hi2 ? hi1 : hi2, lo = lo1 > lo2 ? lo1 : lo2;
        if (law->base_lower <= lo && hi <= law->base_upper) {
            return status;
        }
        *u = 0.0;
        *region = -1;
        return FLEXBEAM_OUTSIDE_PARTITION;
    }
    return status;
}
