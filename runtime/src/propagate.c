/* propagate.c - saturation (2) and exact ZOH state propagation (the reference model, the plant). */
#include "flexbeam.h"

flexbeam_real flexbeam_saturate(flexbeam_real u, flexbeam_real u_max)
{
    if (u != u) {
        return 0.0;
    }
    if (u > u_max) {
        return u_max;
    }
    if (u < -u_max) {
        return -u_max;
    }
    return u;
}

int flexbeam_propagate(int n, const flexbeam_real *Ad, const flexbeam_real *Bd, flexbeam_real u, flexbeam_real *x)
{
    flexbeam_real next[FLEXBEAM_MAX_STATES];
    int i, j;
    if (n < 1 || n > FLEXBEAM_MAX_STATES) {
        return FLEXBEAM_BAD_SIZE;
    }
    for (i = 0; i < n; ++i) {
        flexbeam_real acc = Bd[i] * u;
        const flexbeam_real *row = Ad + (long)i * n;
        for (j = 0; j < n; ++j) {
            acc += row[j] * x[j];
        }
        next[i] = acc;
    }
    for (i = 0; i < n; ++i) {
        x[i] = next[i];
    }
    return FLEXBEAM_OK;
}
