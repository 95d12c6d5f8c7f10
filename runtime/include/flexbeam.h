/* flexbeam.h - the controller: the C99 part of the two-loop tip-tracking controller that runs on a target. */
#ifndef FLEXBEAM_H
#define FLEXBEAM_H

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @file flexbeam.h
 * @brief The controller of the two-loop tip-tracking scheme: the inner law (16)-(18),
 *        (24)-(26) on the measured or the estimated state, the explicit law's point location
 *        (29)/(31), the exact propagation of the reference (30), and the outer-loop step that
 *        takes u_r from the explicit law with a safe fallback.
 *
 * Every function works on caller-owned memory: no allocation, no I/O, no global or static
 * mutable state. Parameters are read-only structs of pointers to exact-size arrays (dense,
 * row-major, in ::flexbeam_real: double, or float with -DFLEXBEAM_FLOAT), so that a generated `static const` design
 * (`flexbeam export`) or the Python binding's arrays can be used alike; sizes are bounded by
 * ::FLEXBEAM_MAX_STATES so that scratch space lives on the stack (at most a few KiB).
 * The simulator (truth plant, sensors, friction, the fast loop) is in flexbeam_sim.h and is
 * not needed on a target.
 *
 * libm: the controller calls fabs() only (fabsf() with FLEXBEAM_FLOAT; isfinite and isnan are C99 classification macros of
 * <math.h>, which compilers expand inline). Every bare-metal C99 toolchain provides fabs
 * (newlib, picolibc, the compilers' builtins); nothing else of libm is linked. The simulator
 * uses floor() as well (the quantiser). Besides, an optimising compiler may turn the array
 * copies into calls to memcpy (gcc -O2 does, in locate.c and controller.c), as GCC requires of every
 * freestanding target; nothing else of the C library is called (checked with nm in
 * tests/test_export.py).
 */

/**
 * The controller's real type: double, or float when FLEXBEAM_FLOAT is defined (for a target
 * with a single-precision FPU; `flexbeam export --float float`). Every translation unit of a
 * program must see the same choice. The simulator (flexbeam_sim.h) and the Python binding use
 * the double controller.
 */
#ifdef FLEXBEAM_FLOAT
typedef float flexbeam_real;
#define FLEXBEAM_FABS fabsf
#else
typedef double flexbeam_real;
#define FLEXBEAM_FABS fabs
#endif

/** @name Defaults and limits (the one place where they are defined) */
/**@{*/
/** Largest state dimension 2l+2 handled by the runtime (l <= 20 modes). */
#define FLEXBEAM_MAX_STATES 42
/** Largest number of states of the Youla filter of the estimated law (40 per input). */
#define FLEXBEAM_MAX_YOULA_STATES 120
/** Largest number of constrained outputs of X' checked by the outer step's fallback. */
#define FLEXBEAM_MAX_CONSTRAINTS 8
/** Longest plan tail the controller state holds (the outer loop's max_horizon). */
#define FLEXBEAM_MAX_PLAN 512
/** Version of the shared data layouts; Python refuses a library with another value. */
#define FLEXBEAM_LAYOUT_VERSION 14
/** A reference state within this distance (each coordinate) of the rest state at the target
 *  is at rest: the outer step holds u_r = 0 there (the explicit law has no region at 0).
 *  In float, x_r reaches rest only to its rounding (about 1e-8 m at 0.4 m). */
#ifdef FLEXBEAM_FLOAT
#define FLEXBEAM_REST_TOLERANCE 1e-6f
#else
#define FLEXBEAM_REST_TOLERANCE 1e-12
#endif
/**@}*/

/** Status codes returned by runtime functions (bit flags may be combined). */
typedef enum {
    FLEXBEAM_OK = 0,                /**< Normal operation. */
    FLEXBEAM_BAD_SIZE = 1,          /**< A size argument is out of range; outputs untouched. */
    FLEXBEAM_NONFINITE_INPUT = 2,   /**< A non-finite input was replaced by the safe output. */
    FLEXBEAM_OUTSIDE_OMEGA = 4,     /**< The tracking error left Omega (V > c2). */
    FLEXBEAM_OUTSIDE_PARTITION = 8, /**< A point lies outside the explicit law's partition. */
    FLEXBEAM_SATURATED = 16,        /**< The command exceeds u_M; the actuator applies S(u). */
    FLEXBEAM_BAD_LAW = 32,          /**< The explicit law's data are inconsistent; u = 0. */
    FLEXBEAM_BAD_PARAMS = 64,       /**< A controller parameter is missing or out of range. */
    FLEXBEAM_FALLBACK_BRAKE = 128,  /**< Outer step: the law did not serve; u_r brakes the
                                         reference stage, next grid point inside X'. */
    FLEXBEAM_FALLBACK_HOLD = 256,   /**< Outer step: the law did not serve and braking would
                                         leave X' at the next grid point: u_r = 0. */
    FLEXBEAM_FALLBACK_TAIL = 512    /**< Outer step: the law did not serve; u_r continues the
                                         last plan the law gave (same target). */
} flexbeam_status;

/**
 * @brief A message for a status: for a combination of flags, the message of the most severe
 *        (BAD_SIZE, BAD_PARAMS, BAD_LAW, NONFINITE_INPUT, FALLBACK_HOLD, FALLBACK_BRAKE,
 *        FALLBACK_TAIL, OUTSIDE_PARTITION, OUTSIDE_OMEGA, SATURATED).
 * @param status A value returned by a runtime function.
 * @return A static, NUL-terminated string (never NULL).
 */
const char *flexbeam_status_message(int status);

/**
 * @brief Saturation S(u) of (2).
 * @param u      Input (V).
 * @param u_max  Saturation limit u_M > 0 (V).
 * @return u if |u| <= u_M, else u_M sign(u); 0 if u is NaN.
 */
flexbeam_real flexbeam_saturate(flexbeam_real u, flexbeam_real u_max);

/**
 * @brief One exact ZOH step x <- Ad x + Bd u of a linear model.
 * @param n   State dimension, 1 <= n <= ::FLEXBEAM_MAX_STATES.
 * @param Ad  n x n matrix, row-major.
 * @param Bd  n vector.
 * @param u   Input held over the step.
 * @param x   State, updated in place.
 * @return ::FLEXBEAM_OK, or ::FLEXBEAM_BAD_SIZE (x unchanged).
 */
int flexbeam_propagate(int n, const flexbeam_real *Ad, const flexbeam_real *Bd, flexbeam_real u, flexbeam_real *x);

/** The switching term that (17) uses beyond c1. */
typedef enum {
    FLEXBEAM_SWITCHING_PAPER = 0,   /**< sigma_1 of (18), a relay of amplitude D'. */
    FLEXBEAM_SWITCHING_ONE_STEP = 1 /**< clip(step_row z, -D', D'): the input that minimises V
                                         one sample ahead on the sampled model, so the relay
                                         cannot overshoot z'PB = 0 within a sample. */
} flexbeam_switching;

/**
 * @brief Parameters of the inner-loop law (16)-(18), (24)-(26); filled once, read-only after.
 *
 * The arrays are caller-owned: K, PB, step_row of n values, P and Q n x n row-major.
 */
typedef struct {
    int n;                     /**< State dimension 2l+2, 1..::FLEXBEAM_MAX_STATES. */
    int integrator;            /**< 1: use (24)-(26); 0: the law (16) alone. */
    const flexbeam_real *K;           /**< Feedback gain K, n values. */
    const flexbeam_real *P;           /**< Lyapunov solution P, n x n. */
    const flexbeam_real *Q;           /**< Lyapunov weight Q, n x n. */
    const flexbeam_real *PB;          /**< P B, n values. */
    flexbeam_real c1;                 /**< Inner level c1 of (17). */
    flexbeam_real c2;                 /**< Invariant level c2 of (17), Omega = {V <= c2}. */
    flexbeam_real c_relax;            /**< Beyond Omega, sigma returns from sigma_1 (V = c2) to Kz
                                    (V >= c_relax); c_relax <= c2: sigma_1 everywhere outside. */
    flexbeam_real epsilon;            /**< epsilon of (18). */
    flexbeam_real sigma_disturbance;  /**< D of (18): d, or d + dbar with the integrator. */
    flexbeam_real integrator_bound;   /**< Projection bound dbar of (26), |Delta_hat| <= dbar. */
    flexbeam_real integrator_gain;    /**< gamma of (25). */
    flexbeam_real dt;                 /**< Inner-loop sample period (s). */
    flexbeam_real input_limit;        /**< u_M (V), used only to flag ::FLEXBEAM_SATURATED. */
    const flexbeam_real *step_row;    /**< One-step switching: B_d'P A_d / (B_d'P B_d), n values
                                    (read only with ::FLEXBEAM_SWITCHING_ONE_STEP). */
    int switching;             /**< ::FLEXBEAM_SWITCHING_PAPER or ::FLEXBEAM_SWITCHING_ONE_STEP. */
} flexbeam_inner_params;

/** Mutable state of the inner loop: the disturbance estimate of (25). */
typedef struct {
    flexbeam_real delta_hat;          /**< Delta_hat (V). */
} flexbeam_inner_state;

/** Diagnostics of one inner step. */
typedef struct {
    flexbeam_real u;                  /**< Command u of (24) (V), before the actuator's S(u). */
    flexbeam_real V;                  /**< V = z^T P z. */
    flexbeam_real sigma;              /**< sigma(Kz) of (17). */
    flexbeam_real zPB;                /**< z^T P B. */
    flexbeam_real Kz;                 /**< K z. */
} flexbeam_inner_output;

/**
 * @brief One sample of the inner-loop law.
 *
 * With z = x - x_r: u = u_r - sigma(Kz) - Delta_hat (24), sigma of (17) with sigma_1 of (18)
 * (sigma_1 = 0 when z^T P B = 0 or z^T Q z >= 2 |z^T P B| D'; D' = D + epsilon). Outside
 * Omega (V > c2): sigma = ((c_relax - V) sigma_1 + (V - c2) Kz) / (c_relax - c2) up to
 * V = c_relax and Kz beyond (continuous; no relay far from Omega), or sigma_1 everywhere
 * outside when c_relax <= c2.
 * Then Delta_hat <- clip(Delta_hat + dt 2 gamma z^T P B, -dbar, dbar), the discrete
 * projection (25)-(26) (only when p->integrator).
 *
 * Non-finite x, x_r or u_r: out->u = 0 (no force), Delta_hat unchanged, the other outputs 0,
 * status ::FLEXBEAM_NONFINITE_INPUT.
 *
 * @return ::FLEXBEAM_OK, or a combination of ::FLEXBEAM_OUTSIDE_OMEGA and
 *         ::FLEXBEAM_SATURATED; ::FLEXBEAM_NONFINITE_INPUT or ::FLEXBEAM_BAD_SIZE alone.
 */
int flexbeam_inner_step(const flexbeam_inner_params *p, flexbeam_inner_state *s,
                        const flexbeam_real *x, const flexbeam_real *x_r, flexbeam_real u_r,
                        flexbeam_inner_output *out);

/** Number of measured signals of the modal state estimator: tip deflection w(L), base p_b. */
#define FLEXBEAM_ESTIMATOR_OUTPUTS 2

/** Inputs of the Youla filter of the estimated law: the two innovations, then u_r. */
#define FLEXBEAM_YOULA_INPUTS 3

/**
 * @brief A discrete-time modal state estimator (steady-state Kalman filter, current form) for
 *        the inner law: the controller's state and the matched disturbance estimated from the
 *        measured tip deflection and base position, with the beam's higher modes in its model.
 *
 * Estimator state xh (n values): the estimator model's modal and stage states and, at
 * disturbance_index, the matched disturbance Delta' (V). One sample, with y = (w, p_b):
 *   xh_k|k   = xh_k|k-1 + L (y - C xh_k|k-1)
 *   xh_k+1|k = A xh_k|k + B S(u_k)            (delay = 0)
 *   xh_k+1|k = A xh_k|k + B S(u_k-1)          (delay = 1: u_k acts from sample k+1 on, the
 *                                              one-sample computation delay; es->u_held)
 * The inner law uses z_i = xh_k|k[ref_index[i]] - x_r[i] and Delta_hat =
 * clip(xh_k|k[disturbance_index], -dbar, dbar) in place of the projection integrator, and
 * adds the active damping -clip(K_modes xh_k|k, +-modes_limit) of the modes that the
 * controller model leaves out. Optionally (QD not NULL) a Youla filter Q on the innovation
 * nu = y - C xh_k|k-1 and the reference input u_r, iota = (nu, u_r), adds r = QC xq + QD iota
 * to the input, with its state xq (nq values) advanced as xq+ = QA xq + QB iota. Arrays are
 * caller-owned: ref_index n_ref values, A n x n, B and K_modes n values, C 2 x n, L n x 2,
 * QA nq x nq, QB nq x 3, QC nq, QD 3 (row-major), QA_blocks nq_blocks + 1, QA_bands 6 x nq.
 */
typedef struct {
    int n;                     /**< Estimator states (modal, stage and disturbance), <= max. */
    int n_ref;                 /**< Controller states, equal to the inner law's n. */
    const int *ref_index;      /**< Estimator index of each controller state. */
    int disturbance_index;     /**< Estimator index of the disturbance state. */
    const flexbeam_real *A;           /**< ZOH matrix, n x n. */
    const flexbeam_real *B;           /**< ZOH input column, n values. */
    const flexbeam_real *C;           /**< Rows of w and p_b, 2 x n. */
    const flexbeam_real *L;           /**< Gain, n x 2. */
    const flexbeam_real *K_modes;     /**< Damping of the higher modes: u -= K_modes xh, */
    flexbeam_real modes_limit;        /**< clipped to +-modes_limit (V), which the budget reserves. */
    flexbeam_real input_limit;        /**< u_M: the prediction uses the applied S(u). */
    int delay;                 /**< 0, or 1: the input is applied one sample after it is
                                    computed ([inner] computation_delay). */
    int nq;                    /**< Youla filter states, 0..::FLEXBEAM_MAX_YOULA_STATES (0 with
                                    QD NULL: no filter). */
    const flexbeam_real *QA;          /**< Youla filter: state matrix, nq x nq, */
    const flexbeam_real *QB;          /**< input matrix on (nu, u_r), nq x 3, */
    const flexbeam_real *QC;          /**< output row, nq values, */
    const flexbeam_real *QD;          /**< direct gains on (nu, u_r), 3 (NULL: none). */
    int nq_blocks;             /**< Diagonal blocks of QA: 0 (QA read as dense) or 1..nq, */
    const int *QA_blocks;      /**< their bounds, nq_blocks + 1 offsets rising from 0 to nq:
                                    QA is exactly zero outside the square blocks
                                    QA_blocks[b] .. QA_blocks[b + 1] - 1 on its diagonal
                                    (::flexbeam_youla_blocks_check), so the step skips those
                                    products (the same sums, see ::flexbeam_estimated_inner_step);
                                    NULL with 0. */
    const flexbeam_real *QA_bands;    /**< NULL, or (every block of 1 or 2 states) 6 rows of
                                    nq values: QA's sub-diagonal QA[i][i-1], diagonal
                                    QA[i][i] and super-diagonal QA[i][i+1], each 0 outside
                                    the row's block, then QB's three columns. The step then
                                    runs on these contiguous rows (the same sums, see
                                    ::flexbeam_estimated_inner_step), and
                                    ::flexbeam_youla_blocks_check checks them against QA, QB. */
} flexbeam_estimator_params;

/** Mutable state of the estimator: the prediction xh_k|k-1. */
typedef struct {
    flexbeam_real x[FLEXBEAM_MAX_STATES];       /**< Predicted estimator state (first n used). */
    flexbeam_real u_held;      /**< delay = 1: S(u) computed at the last sample, applied over
                                    this one (0 at start). */
    flexbeam_real xq[FLEXBEAM_MAX_YOULA_STATES]; /**< Youla filter state (first nq used; 0 at
                                                     start). */
} flexbeam_estimator_state;

/**
 * @brief One sample of the inner law (16)-(18), (24) on the estimated state.
 *
 * The estimator corrects its prediction with y, the law of ::flexbeam_inner_step is applied to
 * z = xh[ref_index] - x_r with Delta_hat = clip(xh[disturbance_index], -dbar, dbar) (dbar =
 * ip->integrator_bound; ip->integrator is not used), and the estimator predicts the next
 * sample with S(u). s->delta_hat receives the Delta_hat used.
 *
 * Non-finite y, x_r or u_r: out->u = 0, the estimator state unchanged, status
 * ::FLEXBEAM_NONFINITE_INPUT.
 * With ep->nq_blocks > 0 the Youla filter's state step xq+ = QA xq sums, in each row, only
 * the columns of the row's diagonal block, in the same order: the products it skips are
 * exact zeros (QA's zeros times a finite xq), which leave every sum unchanged (a sum that
 * starts at +0.0 is never -0.0 in round-to-nearest, and x + (+-0) = x for x != 0 and
 * +0 + (+-0) = +0), so xq+ and u are the same bits as the dense product's. With
 * ep->QA_bands as well, row i sums ((+0.0 + QA[i][i-1] xq[i-1]) + QA[i][i] xq[i]) +
 * QA[i][i+1] xq[i+1] with the entries outside its block as zeros (the same argument: a zero
 * product leaves the sum's bits), a plain loop over contiguous rows. When r = QC xq +
 * QD iota is not finite (some xq or innovation is not), the dense product is used, so that
 * NaN spreads as before. In every case r's QC xq is summed in eight lanes: lane l sums
 * QC[i] xq[i] for i = l, l + 8, l + 16, ... rising from +0.0, and
 * QC xq = ((s0 + s4) + (s1 + s5)) + ((s2 + s6) + (s3 + s7)), then r = QC xq + ((QD[0] nu_0
 * + QD[1] nu_1) + QD[2] u_r). (Earlier versions summed it with i rising: a chain of nq additions,
 * the step's one serial part; the lanes give other last bits.)
 *
 * @return As ::flexbeam_inner_step; ::FLEXBEAM_BAD_SIZE if ep->n_ref != ip->n or a size, an
 *         index or a block bound is out of range.
 */
int flexbeam_estimated_inner_step(const flexbeam_inner_params *ip,
                                  const flexbeam_estimator_params *ep,
                                  flexbeam_estimator_state *es, flexbeam_inner_state *s,
                                  const flexbeam_real *y, const flexbeam_real *x_r, flexbeam_real u_r,
                                  flexbeam_inner_output *out);

/**
 * @brief Check the Youla filter's block bounds against QA once (the step checks only that
 *        the bounds are in range): 0 <= nq_blocks <= nq, QA_blocks rising from 0 to nq, and
 *        every entry of QA outside the diagonal blocks exactly zero; with QA_bands, that
 *        every block has 1 or 2 states and the bands hold QA's and QB's entries (zeros of
 *        either sign where QA has a zero or the entry is outside the block).
 * @return ::FLEXBEAM_OK; ::FLEXBEAM_BAD_SIZE for bounds out of range or order, or bands
 *         with a block of more than 2 states; ::FLEXBEAM_BAD_PARAMS for a nonzero entry of
 *         QA outside the blocks or a band entry that differs from QA's or QB's.
 */
int flexbeam_youla_blocks_check(const flexbeam_estimator_params *ep);

/**
 * @brief A piecewise-affine explicit law u = f_i' theta + g_i on polytopes {A_i theta <= b_i}.
 *
 * All arrays are caller-owned and read-only; their lengths are n_regions + 1 (row_start),
 * n_rows * n_params (A_rows), n_rows (b), n_regions * n_params (gain), n_regions (offset,
 * horizon, base_lo, base_hi, travel_lo, travel_hi), n_params (lower, upper), n_nodes (node_dim,
 * node_split, node_left, node_right), n_nodes * n_params (node_normal) and n_leaf_items
 * (leaf_items). ::flexbeam_pwa_check verifies a law once; the evaluation checks every index it
 * follows as well, so no data make it loop or read out of bounds.
 *
 * Region i owns the rows row_start[i] to row_start[i+1]-1 of A_rows (n_params doubles each) and
 * b. The search tree: node k is a leaf when node_dim[k] < 0, and then
 * leaf_items[node_left[k] .. node_right[k]-1] are the regions that meet its cell, sorted by
 * horizon; otherwise a point with node_normal_k' theta <= node_split[k] goes to node_left[k],
 * else to node_right[k]. Node 0 is the root; children come after their parent.
 *
 * The base-position limits of a located region are checked exactly when the region has base
 * rows: base_start[i] .. base_start[i+1]-1 index the rows of base_rows (n_params + 1 doubles
 * each, [c0, c']) with p_b(t_j) - p_ed = c0 + c' theta along the region's plan; every
 * p_ed + c0 + c' theta must lie in [base_lower, base_upper]. A region without base rows (or a
 * law with base_start NULL) is checked with its region-wide ranges base_lo .. travel_hi.
 */
typedef struct {
    int n_params;              /**< Parameter dimension p. */
    int n_regions;             /**< Number of regions. */
    const int *row_start;      /**< n_regions + 1 row offsets. */
    const flexbeam_real *A_rows;      /**< Half-space normals, row-major, p per row. */
    const flexbeam_real *b;           /**< Half-space offsets. */
    const flexbeam_real *gain;        /**< f_i, p per region. */
    const flexbeam_real *offset;      /**< g_i. */
    const int *horizon;        /**< Plan length N of each region (informational). */
    const flexbeam_real *lower;       /**< Parameter box, p values. */
    const flexbeam_real *upper;       /**< Parameter box, p values. */
    const int *node_dim;       /**< -1 for a leaf, 0 for a node with a hyperplane. */
    const flexbeam_real *node_split;  /**< Offset of the node's hyperplane. */
    const int *node_left;      /**< Left child, or first leaf item. */
    const int *node_right;     /**< Right child, or end of leaf items. */
    const int *leaf_items;     /**< Region indices of the leaves. */
    const flexbeam_real *base_lo;     /**< Per region: lowest p_b - p_ed along its plans. */
    const flexbeam_real *base_hi;     /**< Per region: highest p_b - p_ed along its plans. */
    const flexbeam_real *travel_lo;   /**< Per region: lowest p_b(t) - p_b(0) along its plans. */
    const flexbeam_real *travel_hi;   /**< Per region: highest p_b(t) - p_b(0) along its plans. */
    flexbeam_real base_lower;         /**< Base-position limits of X' for the target check. */
    flexbeam_real base_upper;
    int base_index;            /**< Index of p_b in the state (the translated coordinate). */
    flexbeam_real tolerance;          /**< Containment tolerance on A theta <= b (rows have unit norm). */
    int n_rows;                /**< Rows of A_rows and b. */
    int n_nodes;               /**< Entries of the node_* arrays (>= 1). */
    int n_leaf_items;          /**< Entries of leaf_items. */
    flexbeam_real input_bound;        /**< The |u_r| budget the law was built with; a larger value is
                                    refused (::FLEXBEAM_BAD_LAW). */
    const flexbeam_real *node_normal; /**< Normal of each node's hyperplane, n_params per node. */
    const int *base_start;     /**< n_regions + 1 offsets into base_rows, or NULL (no base rows). */
    const flexbeam_real *base_rows;   /**< Exact base rows [c0, c'], n_params + 1 per row. */
    int n_base_rows;           /**< Rows of base_rows. */
} flexbeam_pwa;

/**
 * @brief Check an explicit law once, before it is used: sizes, finite values, row offsets,
 *        the tree (every child index larger than its parent's, so the walk ends within
 *        n_nodes steps; finite hyperplanes), the leaf ranges and region indices.
 * @return ::FLEXBEAM_OK, or ::FLEXBEAM_BAD_LAW (::FLEXBEAM_BAD_SIZE for sizes out of range).
 */
int flexbeam_pwa_check(const flexbeam_pwa *law);

/**
 * @brief Evaluate an explicit law: locate theta and apply the region's affine gain.
 * @param law     The law.
 * @param theta   Parameter (reference state and target), n_params values.
 * @param u       Output: u_r (V); 0 outside the partition.
 * @param region  Output: region index, or -1 outside the partition.
 * @return ::FLEXBEAM_OK, ::FLEXBEAM_OUTSIDE_PARTITION (no region contains theta, or theta is
 *         outside the box), ::FLEXBEAM_NONFINITE_INPUT, or ::FLEXBEAM_BAD_LAW (an index out
 *         of range, a walk longer than n_nodes, or |u| above input_bound: u = 0, region -1).
 */
int flexbeam_pwa_evaluate(const flexbeam_pwa *law, const flexbeam_real *theta, flexbeam_real *u, int *region);

/**
 * @brief The explicit law (31) for a reference state and a target: u_r = f(x_r, p_ed).
 *
 * Forms theta = x_r - p_ed e_{base_index}, locates it, and accepts the region only if its plans
 * keep the base inside [base_lower, base_upper]: the highest base position is bounded by both
 * p_ed + base_hi and p_b + travel_hi (the lowest likewise).
 * @return As ::flexbeam_pwa_evaluate.
 */
int flexbeam_pwa_reference_input(const flexbeam_pwa *law, const flexbeam_real *x_r, flexbeam_real target,
                                 flexbeam_real *u, int *region);

/**
 * @brief The whole controller: the inner law (on the estimated state when `estimator` is
 *        given), the reference model at both rates, and the explicit law of the outer loop.
 *
 * Two rates: the inner step runs every dt = inner->dt, the outer step every
 * T = steps_per_period dt, on the explicit law's grid (T_s = T). All arrays are caller-owned
 * and read-only; ::flexbeam_controller_check verifies them once.
 */
typedef struct {
    const flexbeam_inner_params *inner;          /**< The inner law (n = n_ref). */
    const flexbeam_estimator_params *estimator;  /**< NULL: the inner law reads the measured
                                                      controller state (n_ref values). */
    const flexbeam_pwa *law;                     /**< NULL: no explicit law; the caller sets
                                                      each period with ::flexbeam_controller_hold. */
    int n_ref;                 /**< Reference/controller states 2l+2. */
    const flexbeam_real *Ad_ref;      /**< Reference ZOH matrix at dt, n_ref x n_ref. */
    const flexbeam_real *Bd_ref;      /**< Reference ZOH input at dt, n_ref values. */
    const flexbeam_real *Ad_period;   /**< Reference ZOH matrix at T, n_ref x n_ref (30). */
    const flexbeam_real *Bd_period;   /**< Reference ZOH input at T, n_ref values. */
    int steps_per_period;      /**< T / dt >= 1. */
    int base_index;            /**< Index of p_b in the reference state (the rest state is
                                    p_ed at this index, 0 elsewhere). */
    int velocity_index;        /**< Index of the base velocity p_b' (the brake fallback). */
    int n_constraints;         /**< Rows of H: the constrained outputs of X', 1..max. */
    const flexbeam_real *H;           /**< Constrained outputs y = H x_r, n_constraints x n_ref. */
    const flexbeam_real *ref_lower;   /**< X' tightened by the inter-sample margin: lower bounds. */
    const flexbeam_real *ref_upper;   /**< Upper bounds. */
    flexbeam_real budget;             /**< |u_r| limit of the outer loop (V). */
    const int *tail_start;     /**< NULL: no plan tails. Else law->n_regions + 1 offsets: the
                                    rows tail_start[i] .. tail_start[i+1]-1 are the inputs
                                    u_1, u_2, ... of region i's plan (at most ::FLEXBEAM_MAX_PLAN). */
    const flexbeam_real *tail_gain;   /**< Row j: u_j = tail_gain_j' theta + tail_offset_j, n_ref values. */
    const flexbeam_real *tail_offset; /**< One per row. */
} flexbeam_controller;

/** Mutable state of the controller (caller-owned; ::flexbeam_controller_init fills it). */
typedef struct {
    flexbeam_inner_state inner;          /**< Delta_hat. */
    flexbeam_estimator_state estimator;  /**< The estimator's prediction (with an estimator). */
    flexbeam_real x_ref[FLEXBEAM_MAX_STATES];   /**< x_r at the current inner sample. */
    flexbeam_real x_period[FLEXBEAM_MAX_STATES];/**< x_r(kT) at the start of the current period. */
    flexbeam_real u_r;                          /**< u_r held over the current period (V). */
    flexbeam_real target;                       /**< p_ed of the current period (m). */
    int sample;                          /**< Inner samples done in the current period. */
    int region;                          /**< Region that gave u_r, or -1. */
    flexbeam_real plan[FLEXBEAM_MAX_PLAN];      /**< The rest of the last plan from the law. */
    int plan_length;                     /**< Its inputs, */
    int plan_next;                       /**< the next one to use, */
    flexbeam_real plan_target;                  /**< and its target. */
} flexbeam_controller_state;

/** What the outer step did (::flexbeam_outer_output). */
typedef enum {
    FLEXBEAM_OUTER_LAW = 0,     /**< u_r from the explicit law's region. */
    FLEXBEAM_OUTER_AT_REST = 1, /**< x_r is at the rest state of the target: u_r = 0. */
    FLEXBEAM_OUTER_BRAKE = 2,   /**< Fallback: brake the reference stage (see the step). */
    FLEXBEAM_OUTER_HOLD = 3,    /**< Fallback: u_r = 0. */
    FLEXBEAM_OUTER_TAIL = 4     /**< Fallback: the next input of the last plan. */
} flexbeam_outer_action;

/** Diagnostics of one outer step. */
typedef struct {
    flexbeam_real u_r;                /**< u_r of the new period (V). */
    int region;                /**< Region of the law, or -1. */
    int action;                /**< A ::flexbeam_outer_action. */
    int law_status;            /**< Status of ::flexbeam_pwa_reference_input (0 at rest). */
} flexbeam_outer_output;

/**
 * @brief Check a controller once, before it runs: every pointer it will follow, the sizes
 *        (n_ref = inner->n = estimator->n_ref = law->n_params, steps_per_period >= 1, indices
 *        in range), finite parameters (c1 < c2, dt > 0, bounds >= 0, budget > 0, X' bounds
 *        ordered, law->input_bound <= budget) and the explicit law (::flexbeam_pwa_check).
 * @return ::FLEXBEAM_OK; ::FLEXBEAM_BAD_SIZE, ::FLEXBEAM_BAD_PARAMS or ::FLEXBEAM_BAD_LAW.
 */
int flexbeam_controller_check(const flexbeam_controller *c);

/**
 * @brief Start: x_r(0) = x_ref0, u_r = 0 over the first period (the outer loop's
 *        initialisation), Delta_hat = 0, the estimator's prediction x_ref0 at its
 *        controller-state indices and 0 elsewhere.
 * @return ::FLEXBEAM_OK, ::FLEXBEAM_NONFINITE_INPUT (state untouched) or the check's status.
 */
int flexbeam_controller_init(const flexbeam_controller *c, flexbeam_controller_state *s,
                             const flexbeam_real *x_ref0, flexbeam_real target);

/**
 * @brief One inner sample: the inner law on the measurement against x_r, then x_r advances
 *        one exact ZOH step at dt with the period's u_r.
 * @param measurement With an estimator: y = (w, p_b) (::FLEXBEAM_ESTIMATOR_OUTPUTS values);
 *        without: the measured controller state (n_ref values).
 * @param out The command u (apply S(u)) and the law's diagnostics.
 * @return As ::flexbeam_inner_step / ::flexbeam_estimated_inner_step; ::FLEXBEAM_BAD_SIZE
 *         (and u = 0) if called more than steps_per_period times in a period.
 */
int flexbeam_controller_inner_step(const flexbeam_controller *c, flexbeam_controller_state *s,
                                   const flexbeam_real *measurement, flexbeam_inner_output *out);

/**
 * @brief The outer step at the end of a period (30)-(31): x_r((k+1)T) = Ad_period x_r(kT) +
 *        Bd_period u_r, then u_r of the next period for the target p_ed.
 *
 * In order: the explicit law's u_r when its region serves (::FLEXBEAM_OUTER_LAW, status OK;
 * with tails, the rest of the region's plan at this theta is stored in the state);
 * u_r = 0 when x_r is at the target's rest state within ::FLEXBEAM_REST_TOLERANCE
 * (::FLEXBEAM_OUTER_AT_REST, OK). Otherwise (outside the partition, a target the law refuses,
 * a non-finite target) a fallback, flagged in the status with the law's reason:
 * - the next input of the stored plan, if one is left, the target is the plan's and the input
 *   is within the budget (::FLEXBEAM_FALLBACK_TAIL): x_r propagates exactly along the plan, so
 *   its tail is the least-effort minimum-time plan from here (the principle of optimality) and
 *   keeps X' as the law's plans do;
 * - else the brake u_r = clip(-(Ad_period x_r)_v / (Bd_period)_v, +-budget), which brings the
 *   reference base velocity toward 0 in one period, when the next grid state H x stays inside
 *   [ref_lower, ref_upper] (::FLEXBEAM_FALLBACK_BRAKE);
 * - else u_r = 0 (::FLEXBEAM_FALLBACK_HOLD).
 * The brake checks X' at the next grid point only, not between grid points: unlike the law's
 * plans, it is not certified (docs/paper-notes.md).
 * x_r(kT) and the inner sampling restart with the new period.
 * @param out May be NULL.
 * @return ::FLEXBEAM_OK, or the fallback flag OR the law's status; ::FLEXBEAM_BAD_PARAMS
 *         without a law.
 */
int flexbeam_controller_outer_step(const flexbeam_controller *c, flexbeam_controller_state *s,
                                   flexbeam_real target, flexbeam_outer_output *out);

/**
 * @brief Start a period with a reference chosen by the caller (an online planner, a test):
 *        x_r(kT) = x_period, u_r held over the period.
 * @return ::FLEXBEAM_OK, or ::FLEXBEAM_NONFINITE_INPUT (state untouched).
 */
int flexbeam_controller_hold(const flexbeam_controller *c, flexbeam_controller_state *s,
                             const flexbeam_real *x_period, flexbeam_real u_r);

#ifdef __cplusplus
}
#endif
#endif /* FLEXBEAM_H */
