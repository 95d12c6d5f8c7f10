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
#define FLEXBEAM_LAYOUT_VERSION 5
/**@}*/

/** Status codes returned by runtime functions (bit flags may be combined). */
typedef enum {
    FLEXBEAM_OK = 0,                /**< Normal operation. */
    FLEXBEAM_BAD_SIZE = 1,          /**< A size argument is out of range; outputs untouched. */
    FLEXBEAM_NONFINITE_INPUT = 2,   /**< A non-finite input was replaced by the safe output. */
    FLEXBEAM_OUTSIDE_OMEGA = 4,     /**< The tracking error left Omega (V > c2). */
    FLEXBEAM_OUTSIDE_PARTITION = 8, /**< A point lies outside the explicit law's partition. */
    FLEXBEAM_SATURATED = 16,        /**< The command exceeds u_M; the actuator applies S(u). */
    FLEXBEAM_BAD_LAW = 32           /**< The explicit law's data are inconsistent; u = 0. */
} flexbeam_status;

/**
 * @brief A message for a status: for a combination of flags, the message of the most severe
 *        (BAD_SIZE, BAD_LAW, NONFINITE_INPUT, OUTSIDE_PARTITION, OUTSIDE_OMEGA, SATURATED).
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
 * @brief Parameters of the inner-loop law (16)-(18), (24)-(26); filled once, read-only after.
 *
 * The matrices use the leading n x n block of the fixed-size arrays, row-major with stride n.
 */
typedef struct {
    int n;                     /**< State dimension 2l+2, 1..::FLEXBEAM_MAX_STATES. */
    int integrator;            /**< 1: use (24)-(26); 0: the law (16) alone. */
    double K[FLEXBEAM_MAX_STATES];                       /**< Feedback gain K. */
    double P[FLEXBEAM_MAX_STATES * FLEXBEAM_MAX_STATES]; /**< Lyapunov solution P. */
    double Q[FLEXBEAM_MAX_STATES * FLEXBEAM_MAX_STATES]; /**< Lyapunov weight Q. */
    double PB[FLEXBEAM_MAX_STATES];                      /**< P B. */
    double c1;                 /**< Inner level c1 of (17). */
    double c2;                 /**< Invariant level c2 of (17), Omega = {V <= c2}. */
    double c_relax;            /**< Beyond Omega, sigma returns from sigma_1 (V = c2) to Kz
                                    (V >= c_relax); c_relax <= c2: sigma_1 everywhere outside. */
    double epsilon;            /**< epsilon of (18). */
    double sigma_disturbance;  /**< D of (18): d, or d + dbar with the integrator. */
    double integrator_bound;   /**< Projection bound dbar of (26), |Delta_hat| <= dbar. */
    double integrator_gain;    /**< gamma of (25). */
    double dt;                 /**< Inner-loop sample period (s). */
    double input_limit;        /**< u_M (V), used only to flag ::FLEXBEAM_SATURATED. */
    double step_row[FLEXBEAM_MAX_STATES]; /**< One-step switching: B_d'P A_d / (B_d'P B_d). */
    int switching;             /**< ::FLEXBEAM_SWITCHING_PAPER or ::FLEXBEAM_SWITCHING_ONE_STEP. */
} flexbeam_inner_params;

/** The switching term that (17) uses beyond c1. */
typedef enum {
    FLEXBEAM_SWITCHING_PAPER = 0,   /**< sigma_1 of (18), a relay of amplitude D'. */
    FLEXBEAM_SWITCHING_ONE_STEP = 1 /**< clip(step_row z, -D', D'): the input that minimises V
                                         one sample ahead on the sampled model, so the relay
                                         cannot overshoot z'PB = 0 within a sample. */
} flexbeam_switching;

/** Mutable state of the inner loop: the disturbance estimate of (25). */
typedef struct {
    double delta_hat;          /**< Delta_hat (V). */
} flexbeam_inner_state;

/** Diagnostics of one inner step. */
typedef struct {
    double u;                  /**< Command u of (24) (V), before the actuator's S(u). */
    double V;                  /**< V = z^T P z. */
    double sigma;              /**< sigma(Kz) of (17). */
    double zPB;                /**< z^T P B. */
    double Kz;                 /**< K z. */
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
                        const double *x, const double *x_r, double u_r,
                        flexbeam_inner_output *out);

/** Number of measured signals of the modal state estimator: tip deflection w(L), base p_b. */
#define FLEXBEAM_ESTIMATOR_OUTPUTS 2

/**
 * @brief A discrete-time modal state estimator (steady-state Kalman filter, current form) for
 *        the inner law: the controller's state and the matched disturbance estimated from the
 *        measured tip deflection and base position, with the beam's higher modes in its model.
 *
 * Estimator state xh (n values): the estimator model's modal and stage states and, at
 * disturbance_index, the matched disturbance Delta' (V). One sample, with y = (w, p_b):
 *   xh_k|k   = xh_k|k-1 + L (y - C xh_k|k-1)
 *   xh_k+1|k = A xh_k|k + B S(u_k)
 * The inner law uses z_i = xh_k|k[ref_index[i]] - x_r[i] and Delta_hat =
 * clip(xh_k|k[disturbance_index], -dbar, dbar) in place of the projection integrator, and
 * adds the active damping -clip(K_modes xh_k|k, +-modes_limit) of the modes that the
 * controller model leaves out.
 */
typedef struct {
    int n;                     /**< Estimator states (modal, stage and disturbance), <= max. */
    int n_ref;                 /**< Controller states, equal to the inner law's n. */
    int ref_index[FLEXBEAM_MAX_STATES];  /**< Estimator index of each controller state. */
    int disturbance_index;     /**< Estimator index of the disturbance state. */
    double A[FLEXBEAM_MAX_STATES * FLEXBEAM_MAX_STATES]; /**< ZOH matrix, row-major n x n. */
    double B[FLEXBEAM_MAX_STATES];                       /**< ZOH input column. */
    double C[FLEXBEAM_ESTIMATOR_OUTPUTS * FLEXBEAM_MAX_STATES]; /**< Rows of w and p_b (stride n). */
    double L[FLEXBEAM_MAX_STATES * FLEXBEAM_ESTIMATOR_OUTPUTS]; /**< Gain, n x 2 row-major. */
    double K_modes[FLEXBEAM_MAX_STATES]; /**< Damping of the higher modes: u -= K_modes xh, */
    double modes_limit;        /**< clipped to +-modes_limit (V), which the budget reserves. */
    double input_limit;        /**< u_M: the prediction uses the applied S(u). */
} flexbeam_estimator_params;

/** Mutable state of the estimator: the prediction xh_k|k-1. */
typedef struct {
    double x[FLEXBEAM_MAX_STATES];       /**< Predicted estimator state. */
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
 * @return As ::flexbeam_inner_step; ::FLEXBEAM_BAD_SIZE if ep->n_ref != ip->n or a size or an
 *         index is out of range.
 */
int flexbeam_estimated_inner_step(const flexbeam_inner_params *ip,
                                  const flexbeam_estimator_params *ep,
                                  flexbeam_estimator_state *es, flexbeam_inner_state *s,
                                  const double *y, const double *x_r, double u_r,
                                  flexbeam_inner_output *out);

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
 */
typedef struct {
    int n_params;              /**< Parameter dimension p. */
    int n_regions;             /**< Number of regions. */
    const int *row_start;      /**< n_regions + 1 row offsets. */
    const double *A_rows;      /**< Half-space normals, row-major, p per row. */
    const double *b;           /**< Half-space offsets. */
    const double *gain;        /**< f_i, p per region. */
    const double *offset;      /**< g_i. */
    const int *horizon;        /**< Plan length N of each region (informational). */
    const double *lower;       /**< Parameter box, p values. */
    const double *upper;       /**< Parameter box, p values. */
    const int *node_dim;       /**< -1 for a leaf, 0 for a node with a hyperplane. */
    const double *node_split;  /**< Offset of the node's hyperplane. */
    const int *node_left;      /**< Left child, or first leaf item. */
    const int *node_right;     /**< Right child, or end of leaf items. */
    const int *leaf_items;     /**< Region indices of the leaves. */
    const double *base_lo;     /**< Per region: lowest p_b - p_ed along its plans. */
    const double *base_hi;     /**< Per region: highest p_b - p_ed along its plans. */
    const double *travel_lo;   /**< Per region: lowest p_b(t) - p_b(0) along its plans. */
    const double *travel_hi;   /**< Per region: highest p_b(t) - p_b(0) along its plans. */
    double base_lower;         /**< Base-position limits of X' for the target check. */
    double base_upper;
    int base_index;            /**< Index of p_b in the state (the translated coordinate). */
    double tolerance;          /**< Containment tolerance on A theta <= b (rows have unit norm). */
    int n_rows;                /**< Rows of A_rows and b. */
    int n_nodes;               /**< Entries of the node_* arrays (>= 1). */
    int n_leaf_items;          /**< Entries of leaf_items. */
    double input_bound;        /**< The |u_r| budget the law was built with; a larger value is
                                    refused (::FLEXBEAM_BAD_LAW). */
    const double *node_normal; /**< Normal of each node's hyperplane, n_params per node. */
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
int flexbeam_pwa_evaluate(const flexbeam_pwa *law, const double *theta, double *u, int *region);

/**
 * @brief The explicit law (31) for a reference state and a target: u_r = f(x_r, p_ed).
 *
 * Forms theta = x_r - p_ed e_{base_index}, locates it, and accepts the region only if its plans
 * keep the base inside [base_lower, base_upper]: the highest base position is bounded by both
 * p_ed + base_hi and p_b + travel_hi (the lowest likewise).
 * @return As ::flexbeam_pwa_evaluate.
 */
int flexbeam_pwa_reference_input(const flexbeam_pwa *law, const double *x_r, double target,
                                 double *u, int *region);

/**
 * @brief The simulator's fast loop: truth plant, sensors and reference at the inner rate.
 *
 * Matrices are row-major in fixed-size arrays (leading block used). One step: sensors
 * (quantised tip and base positions, velocities by backward differences), the inner law,
 * saturation S(u), Coulomb friction, the exact ZOH step of the truth plant with
 * S(u) + Delta' + friction held over the step, and the exact ZOH step of the reference model.
 */
typedef struct {
    int n_truth;               /**< States of the truth plant (2L+2). */
    int n_ref;                 /**< States of the reference/controller model (2l+2 = 4). */
    double Ad[FLEXBEAM_MAX_STATES * FLEXBEAM_MAX_STATES];     /**< Truth ZOH matrix. */
    double Bd[FLEXBEAM_MAX_STATES];                           /**< Truth ZOH input column. */
    double tip_row[FLEXBEAM_MAX_STATES];                      /**< p_e = tip_row x. */
    double Ad_ref[FLEXBEAM_MAX_STATES * FLEXBEAM_MAX_STATES]; /**< Reference ZOH matrix. */
    double Bd_ref[FLEXBEAM_MAX_STATES];                       /**< Reference ZOH input. */
    double phi1_tip;           /**< phi_1(L): q1 is measured as w / phi_1(L). */
    double quantum;            /**< Position sensor resolution (m); 0: exact. */
    double coulomb;            /**< Coulomb friction (V equivalent: F_c / k); 0: none. */
    double stick_velocity;     /**< |p_b'| below which a stage with too little drive sticks. */
    double input_limit;        /**< u_M of (2). */
    double dt;                 /**< Inner sample period (s). */
    double adversarial;        /**< > 0: add Delta' = adversarial sign(z'PB) (pushes V up). */
    int exact_velocity;        /**< 1: velocities from the true state, not by differencing. */
} flexbeam_sim_params;

/** Mutable state of the fast loop. */
typedef struct {
    double x[FLEXBEAM_MAX_STATES];      /**< Truth plant state. */
    double x_ref[FLEXBEAM_MAX_STATES];  /**< Reference state x_r. */
    double last_tip;                    /**< Last measured tip position (m). */
    double last_base;                   /**< Last measured base position (m). */
    int primed;                         /**< 0 until the first measurement (zero velocities). */
    int stuck;                          /**< 1 while static friction holds the stage. */
} flexbeam_sim_state;

/** Number of values logged per fast-loop step by ::flexbeam_sim_run. */
#define FLEXBEAM_SIM_LOG 9

/**
 * @brief Run `steps` inner samples of the closed loop (one outer period, typically).
 * @param sp       Plant, sensors and reference model.
 * @param ip       Inner-law parameters.
 * @param is       Inner-law state (Delta_hat).
 * @param st       Fast-loop state, updated.
 * @param steps    Number of inner samples.
 * @param u_r      Reference input for each sample (V).
 * @param delta    Disturbance Delta' for each sample (V).
 * @param noise    Sensor noise added to the tip and base positions before quantisation,
 *                 steps x 2 values (m); NULL for none.
 * @param log      steps x ::FLEXBEAM_SIM_LOG values at the start of each sample: u (command),
 *                 S(u), true tip position, tip deflection, tip deflection rate, base position,
 *                 base velocity, V = z'Pz, inner status. May be NULL.
 * @return The OR of the inner statuses of all samples; ::FLEXBEAM_BAD_SIZE on bad sizes.
 */
int flexbeam_sim_run(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                     flexbeam_inner_state *is, flexbeam_sim_state *st, int steps,
                     const double *u_r, const double *delta, const double *noise,
                     double *log);

/**
 * @brief ::flexbeam_sim_run with the inner law on the estimated state
 *        (::flexbeam_estimated_inner_step): the estimator reads the quantised tip deflection
 *        and base position; no differencing. Same log, same plant, sensors and friction.
 */
int flexbeam_sim_run_estimated(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                               const flexbeam_estimator_params *ep,
                               flexbeam_estimator_state *es, flexbeam_inner_state *is,
                               flexbeam_sim_state *st, int steps, const double *u_r,
                               const double *delta, const double *noise, double *log);

/** Index into the gains of ::flexbeam_pid_run. */
typedef enum {
    FLEXBEAM_PID_KP = 0,            /**< k_p (V/m). */
    FLEXBEAM_PID_KI = 1,            /**< k_i (V/(m s)). */
    FLEXBEAM_PID_KD = 2,            /**< k_d (V s/m). */
    FLEXBEAM_PID_FEEDFORWARD = 3,   /**< M/k (V s^2/m), times the reference acceleration. */
    FLEXBEAM_PID_GAINS = 4          /**< Number of gains. */
} flexbeam_pid_gain;

/**
 * @brief Run `steps` samples of a baseline: the motor PID of C3, ZV, ZVD and the jerk-limited
 *        move, tracking a base reference, on the same plant and sensors as ::flexbeam_sim_run.
 *
 * u = ff a_r - k_p e - k_i I - k_d (p_b' - v_r), e = p_b - p_r, I += e dt, all measured.
 * @param sp        Plant and sensors (the reference model is not used).
 * @param gains     ::FLEXBEAM_PID_GAINS values, indexed by ::flexbeam_pid_gain.
 * @param integral  I, updated.
 * @param st        Fast-loop state, updated (x_ref is not used).
 * @param steps     Number of inner samples.
 * @param reference steps x 3 values: p_r, v_r, a_r of each sample.
 * @param delta     Disturbance Delta' for each sample (V).
 * @param noise     steps x 2 position noise values (m), or NULL.
 * @param log       steps x ::FLEXBEAM_SIM_LOG values as ::flexbeam_sim_run writes (V is 0,
 *                  the status ::FLEXBEAM_SATURATED or 0). May be NULL.
 * @return The OR of the statuses; ::FLEXBEAM_BAD_SIZE on bad sizes;
 *         ::FLEXBEAM_NONFINITE_INPUT (and stop) if a command is not finite.
 */
int flexbeam_pid_run(const flexbeam_sim_params *sp, const double *gains, double *integral,
                     flexbeam_sim_state *st, int steps, const double *reference,
                     const double *delta, const double *noise, double *log);

/** Index of a layout fact for ::flexbeam_layout_info. */
typedef enum {
    FLEXBEAM_LAYOUT_VERSION_INFO = 0,   /**< ::FLEXBEAM_LAYOUT_VERSION */
    FLEXBEAM_LAYOUT_MAX_STATES = 1,     /**< ::FLEXBEAM_MAX_STATES */
    FLEXBEAM_LAYOUT_INNER_PARAMS_SIZE = 2,
    FLEXBEAM_LAYOUT_INNER_PARAMS_C1 = 3,        /**< offsetof(flexbeam_inner_params, c1) */
    FLEXBEAM_LAYOUT_INNER_PARAMS_LIMIT = 4,     /**< offsetof(..., input_limit) */
    FLEXBEAM_LAYOUT_INNER_STATE_SIZE = 5,
    FLEXBEAM_LAYOUT_INNER_OUTPUT_SIZE = 6,
    FLEXBEAM_LAYOUT_PWA_SIZE = 7,
    FLEXBEAM_LAYOUT_PWA_TOLERANCE = 8,  /**< offsetof(flexbeam_pwa, tolerance) */
    FLEXBEAM_LAYOUT_SIM_PARAMS_SIZE = 9,
    FLEXBEAM_LAYOUT_SIM_STATE_SIZE = 10,
    FLEXBEAM_LAYOUT_ESTIMATOR_PARAMS_SIZE = 11,
    FLEXBEAM_LAYOUT_ESTIMATOR_PARAMS_LIMIT = 12, /**< offsetof(flexbeam_estimator_params, input_limit) */
    FLEXBEAM_LAYOUT_ESTIMATOR_STATE_SIZE = 13,
    FLEXBEAM_LAYOUT_PWA_INPUT_BOUND = 14,  /**< offsetof(flexbeam_pwa, input_bound) */
    FLEXBEAM_LAYOUT_PWA_NODE_NORMAL = 15   /**< offsetof(flexbeam_pwa, node_normal) */
} flexbeam_layout_item;

/**
 * @brief Sizes and offsets of the shared structs, for the layout check of the Python binding.
 * @param which A ::flexbeam_layout_item.
 * @return The fact, or -1 for an unknown index.
 */
long flexbeam_layout_info(int which);

#ifdef __cplusplus
}
#endif
#endif /* FLEXBEAM_H */
