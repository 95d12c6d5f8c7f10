/* locate.c - point location in the explicit piecewise-affine law (29): a search tree over the
 * regions' hyperplanes, then the half-spaces of the leaf's regions.
 * Every index is checked where it is followed, so no data make the walk loop or leave its arrays. */
#include <math.h>

#include "flexbeam.h"

/* Whether theta satisfies the rows of region i; a NaN row never matches. */
static int inside(const flexbeam_pwa *law, int i, const flexbeam_real *theta)
{
    int r, j, p = law->n_params;
    for (r = law->row_start[i]; r < law->row_start[i + 1]; ++r) {
        const flexbeam_real *a = law->A_rows + (long)r * p;
        flexbeam_real s = 0.0;
        for (j = 0; j < p; ++j) {
            s += a[j] * theta[j];
        }
        if (!(s <= law->b[r] + law->tolerance)) {
            return 0;
        }
    }
    return 1;
}

static int all_finite(const flexbeam_real *v, long n)
{
    long i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

static int none_nan(const flexbeam_real *v, long n)
{
    long i;
    for (i = 0; i < n; ++i) {
        if (isnan(v[i])) {
            return 0;
        }
    }
    return 1;
}

static int sizes_ok(const flexbeam_pwa *law)
{
    return law != 0 && law->n_params >= 1 && law->n_params <= FLEXBEAM_MAX_STATES
           && law->n_regions >= 0 && law->n_rows >= 0 && law->n_nodes >= 1
           && law->n_leaf_items >= 0 && law->base_index >= 0 && law->base_index < law->n_params;
}

int flexbeam_pwa_check(const flexbeam_pwa *law)
{
    int i, k, p;
    long nr, np;
    if (!sizes_ok(law)) {
        return FLEXBEAM_BAD_SIZE;
    }
    p = law->n_params;
    nr = law->n_regions;
    np = (long)law->n_rows * p;
    if (!law->row_start || !law->lower || !law->upper || !law->node_dim || !law->node_split
        || !law->node_left || !law->node_right || !law->node_normal
        || (nr > 0 && (!law->gain || !law->offset || !law->horizon || !law->base_lo
                       || !law->base_hi || !law->travel_lo || !law->travel_hi))
        || (law->n_rows > 0 && (!law->A_rows || !law->b))
        || (law->n_leaf_items > 0 && !law->leaf_items)) {
        return FLEXBEAM_BAD_LAW;
    }
    if (!(isfinite(law->tolerance) && law->tolerance >= 0.0 && isfinite(law->input_bound)
          && law->input_bound > 0.0 && isfinite(law->base_lower) && isfinite(law->base_upper)
          && law->base_lower < law->base_upper)) {
        return FLEXBEAM_BAD_LAW;
    }
    for (k = 0; k < p; ++k) {
        if (!(isfinite(law->lower[k]) && isfinite(law->upper[k]) && law->lower[k] < law->upper[k])) {
            return FLEXBEAM_BAD_LAW;
        }
    }
    if (law->row_start[0] != 0 || law->row_start[nr] != law->n_rows) {
        return FLEXBEAM_BAD_LAW;
    }
    for (i = 0; i < nr; ++i) {
        if (law->row_start[i + 1] < law->row_start[i] || law->horizon[i] < 0) {
            return FLEXBEAM_BAD_LAW;
        }
    }
    if ((np > 0 && !all_finite(law->A_rows, np)) || !all_finite(law->b, law->n_rows)
        || (nr > 0 && (!all_finite(law->gain, nr * p) || !all_finite(law->offset, nr)
                       || !none_nan(law->base_lo, nr) || !none_nan(law->base_hi, nr)
                       || !none_nan(law->travel_lo, nr) || !none_nan(law->travel_hi, nr)))) {
        return FLEXBEAM_BAD_LAW;
    }
    for (k = 0; k < law->n_nodes; ++k) {
        int d = law->node_dim[k], l = law->node_left[k], r = law->node_right[k];
        if (d < 0) {
            if (d != -1 || l < 0 || l > r || r > law->n_leaf_items) {
                return FLEXBEAM_BAD_LAW;
            }
        } else if (d != 0 || !isfinite(law->node_split[k])
                   || !all_finite(law->node_normal + (long)k * p, p) || l <= k || r <= k
                   || l >= law->n_nodes || r >= law->n_nodes) {
            return FLEXBEAM_BAD_LAW;
        }
    }
    for (k = 0; k < law->n_leaf_items; ++k) {
        if (law->leaf_items[k] < 0 || law->leaf_items[k] >= law->n_regions) {
            return FLEXBEAM_BAD_LAW;
        }
    }
    if (law->base_start) {
        if (law->n_base_rows < 0 || law->base_start[0] != 0
            || law->base_start[nr] != law->n_base_rows
            || (law->n_base_rows > 0 && (!law->base_rows
                || !all_finite(law->base_rows, (long)law->n_base_rows * (p + 1))))) {
            return FLEXBEAM_BAD_LAW;
        }
        for (i = 0; i < nr; ++i) {
            if (law->base_start[i + 1] < law->base_start[i]) {
                return FLEXBEAM_BAD_LAW;
            }
        }
    }
    return FLEXBEAM_OK;
}

/* Whether the plan of region i from x_r to target keeps the base in the limits: exactly at
 * theta with the region's base rows, else by its region-wide ranges. */
static int base_limits_hold(const flexbeam_pwa *law, int i, const flexbeam_real *x_r,
                            const flexbeam_real *theta, flexbeam_real target)
{
    int p = law->n_params;
    if (law->base_start && law->base_start[i] >= 0 && law->base_start[i] < law->base_start[i + 1]
        && law->base_start[i + 1] <= law->n_base_rows) {
        int r, j;
        for (r = law->base_start[i]; r < law->base_start[i + 1]; ++r) {
            const flexbeam_real *c = law->base_rows + (long)r * (p + 1);
            flexbeam_real y = target + c[0];
            for (j = 0; j < p; ++j) {
                y += c[1 + j] * theta[j];
            }
            if (!(law->base_lower <= y && y <= law->base_upper)) {
                return 0;
            }
        }
        return 1;
    }
    {
        flexbeam_real pb = x_r[law->base_index];
        flexbeam_real hi1 = target + law->base_hi[i], hi2 = pb + law->travel_hi[i];
        flexbeam_real lo1 = target + law->base_lo[i], lo2 = pb + law->travel_lo[i];
        flexbeam_real hi = hi1 < hi2 ? hi1 : hi2, lo = lo1 > lo2 ? lo1 : lo2;
        return law->base_lower <= lo && hi <= law->base_upper;
    }
}

int flexbeam_pwa_evaluate(const flexbeam_pwa *law, const flexbeam_real *theta, flexbeam_real *u, int *region)
{
    int j, k = 0, it, steps, p;
    *u = 0.0;
    *region = -1;
    if (!sizes_ok(law)) {
        return FLEXBEAM_BAD_SIZE;
    }
    p = law->n_params;
    for (j = 0; j < p; ++j) {
        if (!isfinite(theta[j])) {
            return FLEXBEAM_NONFINITE_INPUT;
        }
        if (!(theta[j] >= law->lower[j] - law->tolerance
              && theta[j] <= law->upper[j] + law->tolerance)) {
            return FLEXBEAM_OUTSIDE_PARTITION;
        }
    }
    if (law->n_regions <= 0) {
        return FLEXBEAM_OUTSIDE_PARTITION;
    }
    /* the walk: children have larger indices than their parent, so n_nodes steps suffice */
    for (steps = 0; law->node_dim[k] >= 0; ++steps) {
        const flexbeam_real *a = law->node_normal + (long)k * p;
        flexbeam_real s = 0.0;
        int next;
        for (j = 0; j < p; ++j) {
            s += a[j] * theta[j];
        }
        next = s <= law->node_split[k] ? law->node_left[k] : law->node_right[k];
        if (next <= k || next >= law->n_nodes || steps >= law->n_nodes) {
            return FLEXBEAM_BAD_LAW;
        }
        k = next;
    }
    if (law->node_dim[k] != -1 || law->node_left[k] < 0 || law->node_right[k] > law->n_leaf_items) {
        return FLEXBEAM_BAD_LAW;
    }
    for (it = law->node_left[k]; it < law->node_right[k]; ++it) {
        int i = law->leaf_items[it];
        if (i < 0 || i >= law->n_regions || law->row_start[i] < 0
            || law->row_start[i + 1] > law->n_rows || law->row_start[i] > law->row_start[i + 1]) {
            return FLEXBEAM_BAD_LAW;
        }
        if (inside(law, i, theta)) {
            const flexbeam_real *f = law->gain + (long)i * p;
            flexbeam_real s = law->offset[i];
            for (j = 0; j < p; ++j) {
                s += f[j] * theta[j];
            }
            if (!(FLEXBEAM_FABS(s) <= law->input_bound * (1.0 + 1e-6))) {
                return FLEXBEAM_BAD_LAW;
            }
            *u = s;
            *region = i;
            return FLEXBEAM_OK;
        }
    }
    return FLEXBEAM_OUTSIDE_PARTITION;
}

int flexbeam_pwa_reference_input(const flexbeam_pwa *law, const flexbeam_real *x_r, flexbeam_real target,
                                 flexbeam_real *u, int *region)
{
    flexbeam_real theta[FLEXBEAM_MAX_STATES];
    int j, status, p;
    *u = 0.0;
    *region = -1;
    if (!sizes_ok(law)) {
        return FLEXBEAM_BAD_SIZE;
    }
    p = law->n_params;
    if (!isfinite(target)) {
        return FLEXBEAM_NONFINITE_INPUT;
    }
    for (j = 0; j < p; ++j) {
        theta[j] = x_r[j];
    }
    theta[law->base_index] -= target;
    status = flexbeam_pwa_evaluate(law, theta, u, region);
    if (status == FLEXBEAM_OK) {
        if (base_limits_hold(law, *region, x_r, theta, target)) {
            return status;
        }
        *u = 0.0;
        *region = -1;
        return FLEXBEAM_OUTSIDE_PARTITION;
    }
    return status;
}
