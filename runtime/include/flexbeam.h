/* flexbeam.h - public API of the flexbeam C99 real-time runtime. */
#ifndef FLEXBEAM_H
#define FLEXBEAM_H

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @file flexbeam.h
 * @brief Real-time parts of the two-loop tip-tracking controller.
 *
 * Every function works on caller-owned memory: no allocation, no I/O, no global state.
 * Matrices are dense, row-major, double precision. All sizes are bounded by
 * ::FLEXBEAM_MAX_STATES so that scratch space lives on the stack.
 */

/** @name Defaults and limits (the one place where they are defined) */
/**@{*/
/** Largest state dimension 2l+2 handled by the runtime (l <= 20 modes). */
#define FLEXBEAM_MAX_STATES 42
/** Version of the shared data layouts; Python refuses a library with another value. */
#define FLEXBEAM_LAYOUT_VERSION 1
/**@}*/

/** Status codes returned by runtime functions (bit flags may be combined). */
typedef enum {
    FLEXBEAM_OK = 0,                /**< Normal operation. */
    FLEXBEAM_BAD_SIZE = 1,          /**< A size argument is out of range; outputs untouched. */
    FLEXBEAM_NONFINITE_INPUT = 2,   /**< A non-finite input was replaced by the safe output. */
    FLEXBEAM_OUTSIDE_OMEGA = 4,     /**< The tracking error left Omega (V > c2). */
    FLEXBEAM_OUTSIDE_PARTITION = 8  /**< A point lies outside the explicit law's partition. */
} flexbeam_status;

/**
 * @brief Saturation S(u) of (2).
 * @param u      Input (V).
 * @param u_max  Saturation limit u_M > 0 (V).
 * @return u if |u| <= u_M, else u_M sign(u); 0 if u is NaN.
 */
double flexbeam_saturate(double u, double u_max);

/**
 * @brief One exact ZOH step x <- Ad x + Bd u of a linear model.
 * @param n   State dimension, 1 <= n <= ::FLEXBEAM_MAX_STATES.
 * @param Ad  n x n matrix, row-major.
 * @param Bd  n vector.
 * @param u   Input held over the step.
 * @param x   State, updated in place.
 * @return ::FLEXBEAM_OK, or ::FLEXBEAM_BAD_SIZE (x unchanged).
 */
int flexbeam_propagate(int n, const double *Ad, const double *Bd, double u, double *x);

/**
 * @brief Size of a shared struct, for the layout check of the Python binding.
 * @param which 0: ::flexbeam_layout_version itself (returns the version number).
 * @return sizeof the struct, the layout version, or -1 for an unknown index.
 */
long flexbeam_layout_info(int which);

#ifdef __cplusplus
}
#endif
#endif /* FLEXBEAM_H */
