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

/* The ZOH step's body with its size as an argument: flexbeam_propagate runs it with n fixed
 * at 4 (the one-mode reference model of every shipped config; the constant unrolls the loops,
 * the same operations in the same order) or with any other n. */
#ifndef FLEXBEAM_GENERIC_KERNELS_ONLY  /* 1: the generic bodies only (test_fixed_kernels.c) */
#define FLEXBEAM_GENERIC_KERNELS_ONLY 0
#endif
#if defined(__GNUC__) || defined(__clang__)
static inline __attribute__((always_inline))
#else
static inline
#endif
void zoh_step(int n, const flexbeam_real *Ad, const flexbeam_real *Bd, flexbeam_real u,
              flexbeam_real *x)
{
    flexbeam_real next[FLEXBEAM_MAX_STATES];
    int i, j;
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
}

int flexbeam_propagate(int n, const flexbeam_real *Ad, const flexbeam_real *Bd, flexbeam_real u, flexbeam_real *x)
{
    if (n < 1 || n > FLEXBEAM_MAX_STATES) {
        return FLEXBEAM_BAD_SIZE;
    }
    if (n == 4 && !FLEXBEAM_GENERIC_KERNELS_ONLY) {
        zoh_step(4, Ad, Bd, u, x);
    } else {
        zoh_step(n, Ad, Bd, u, x);
    }
    return FLEXBEAM_OK;
}
