/* flexbeam_sim.h - the simulator of the C99 runtime: truth plant, sensors, friction, the fast loop. */
#ifndef FLEXBEAM_SIM_H
#define FLEXBEAM_SIM_H

#include "flexbeam.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @file flexbeam_sim.h
 * @brief The simulator's part of the runtime (not needed on a target): the truth plant with
 *        Coulomb friction, the quantised sensors, the fast loops of C1 and of the baselines'
 *        motor PID, and the layout facts that the Python binding checks. It uses the
 *        controller of flexbeam.h; the controller never uses it. Same rules: caller-owned
 *        memory, no allocation, no I/O, no global state.
 */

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
    int delay;                 /**< C1: 0, or 1 when the input reaches the plant one sample
                                    after it is computed ([inner] computation_delay). */
    double strain_row[FLEXBEAM_MAX_STATES];  /**< Bending strain at the base of the beam,
                                    eps = strain_row x = (t/2) w''(0) (exact, for C4). */
} flexbeam_sim_params;

/** Mutable state of the fast loop. */
typedef struct {
    double x[FLEXBEAM_MAX_STATES];      /**< Truth plant state. */
    double x_ref[FLEXBEAM_MAX_STATES];  /**< Reference state x_r. */
    double last_tip;                    /**< Last measured tip position (m). */
    double last_base;                   /**< Last measured base position (m). */
    int primed;                         /**< 0 until the first measurement (zero velocities). */
    int stuck;                          /**< 1 while static friction holds the stage. */
    double u_held;                      /**< delay = 1: S(u) of the last sample (0 at start). */
} flexbeam_sim_state;

/** Number of values logged per fast-loop step by ::flexbeam_sim_run. */
#define FLEXBEAM_SIM_LOG 9

/**
 * @brief The sensors at the start of a sample: the tip and base positions (plus noise_k[0],
 *        noise_k[1] when noise_k is not NULL) quantised to sp->quantum, the velocities by
 *        backward differences (or exact with sp->exact_velocity).
 * @param meas Output: the one-mode controller state q1 = w / phi1(L), q1', p_b, p_b'
 *             (sp->n_ref values) for the inner law on the measured state.
 * @param y    Output: (w, p_b) for the estimator (::FLEXBEAM_ESTIMATOR_OUTPUTS values).
 */
void flexbeam_plant_measure(const flexbeam_sim_params *sp, flexbeam_sim_state *st,
                            const double *noise_k, double *meas, double *y);

/**
 * @brief The truth plant over one sample with drive = S(u) + Delta' (V) held, plus Coulomb
 *        friction (exact ZOH step; a reversal within the step is redone with the mean force).
 */
void flexbeam_plant_advance(const flexbeam_sim_params *sp, flexbeam_sim_state *st, double drive);

/**
 * @brief The bending strain at the base of the beam now, sp->strain_row x (exact: the strain
 *        gauge of C4 is not quantised).
 */
double flexbeam_plant_strain(const flexbeam_sim_params *sp, const flexbeam_sim_state *st);

/**
 * @brief One log row of ::FLEXBEAM_SIM_LOG values (see ::flexbeam_sim_run) at the start of a
 *        sample: u, S(u), the true outputs, V and the status.
 */
void flexbeam_plant_log_row(const flexbeam_sim_params *sp, const flexbeam_sim_state *st, double u,
                            double s_u, double V, int status, double *row);

#ifndef FLEXBEAM_FLOAT   /* the fast loops: with the double controller only */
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

/**
 * @brief A whole run of C1 in one call: `periods` outer periods of `period_steps` samples,
 *        the reference state set to x_ref_start[p] at the start of period p (the outer
 *        loop's exact propagation is the authority each period), then ::flexbeam_sim_run
 *        (ep == NULL) or ::flexbeam_sim_run_estimated (ep, es) over the period. The same
 *        arithmetic as one call per period.
 * @param x_ref_start periods x sp->n_ref values.
 * @param u_r, delta  periods * period_steps values; noise 2 per sample or NULL; log
 *                    ::FLEXBEAM_SIM_LOG per sample or NULL.
 * @return The OR of the inner statuses; ::FLEXBEAM_BAD_SIZE on bad sizes.
 */
int flexbeam_sim_run_periods(const flexbeam_sim_params *sp, const flexbeam_inner_params *ip,
                             const flexbeam_estimator_params *ep, flexbeam_estimator_state *es,
                             flexbeam_inner_state *is, flexbeam_sim_state *st, int periods,
                             int period_steps, const double *x_ref_start, const double *u_r,
                             const double *delta, const double *noise, double *log);

/** Index into the gains of ::flexbeam_pid_run. */
typedef enum {
    FLEXBEAM_PID_KP = 0,            /**< k_p (V/m). */
    FLEXBEAM_PID_KI = 1,            /**< k_i (V/(m s)). */
    FLEXBEAM_PID_KD = 2,            /**< k_d (V s/m). */
    FLEXBEAM_PID_FEEDFORWARD = 3,   /**< M/k (V s^2/m), times the reference acceleration. */
    FLEXBEAM_PID_STRAIN_GAIN = 4,   /**< k_g of C4's strain term (0: none). */
    FLEXBEAM_PID_STRAIN_UNIT = 5,   /**< g = eps / unit (C4: 1e-3, g in mm/m). */
    FLEXBEAM_PID_GAINS = 6          /**< Number of gains. */
} flexbeam_pid_gain;

/**
 * @brief Run `steps` samples of a baseline: the motor PID of C3, ZV, ZVD and the jerk-limited
 *        move, tracking a base reference, on the same plant and sensors as ::flexbeam_sim_run.
 *
 * u = ff a_r - k_p e - k_i I - k_d (p_b' - v_r), e = p_b - p_r, I += e dt, all measured;
 * with k_g != 0 also C4's strain term: u -= k_g g sgn(p_b') S, S += |p_b'| g dt, with
 * g = ::flexbeam_plant_strain / unit (the strain at the start of the sample).
 * @param sp        Plant and sensors (the reference model is not used).
 * @param gains     ::FLEXBEAM_PID_GAINS values, indexed by ::flexbeam_pid_gain.
 * @param integral  I, updated; with k_g != 0, 2 values: I and S.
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

/**
 * @brief Run `steps` samples of a linear state feedback with an integrator (C2) on the
 *        measured one-mode state m (::flexbeam_plant_measure) and a reference r:
 *
 * e = m - r_k, I += e dt, u = -K e - gamma PB I, on the same plant and sensors as
 * ::flexbeam_sim_run (sp->n_ref values in K, PB, I and each reference row).
 * @param reference steps x sp->n_ref values.
 * @param log       As ::flexbeam_pid_run (V is 0, the status ::FLEXBEAM_SATURATED or 0).
 * @return The OR of the statuses; ::FLEXBEAM_BAD_SIZE on bad sizes;
 *         ::FLEXBEAM_NONFINITE_INPUT (and stop) if a command is not finite.
 */
int flexbeam_linear_run(const flexbeam_sim_params *sp, const double *K, const double *PB,
                        double gamma, double *integral, flexbeam_sim_state *st, int steps,
                        const double *reference, const double *delta, const double *noise,
                        double *log);
#endif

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

/**
 * @brief Field ``index`` of the structs that the Python binding mirrors: its name as
 *        ``"struct.field"`` and, in *offset (if not NULL), its offsetof.
 * @return The name, or NULL past the last field (the binding checks each by name).
 */
const char *flexbeam_layout_field(int index, long *offset);

#ifdef __cplusplus
}
#endif
#endif /* FLEXBEAM_SIM_H */
