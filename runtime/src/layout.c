/* layout.c - sizes and offsets of the shared structs, read by the Python binding at load. */
#include <stddef.h>

#include "flexbeam_sim.h"

long flexbeam_layout_info(int which)
{
    switch (which) {
    case FLEXBEAM_LAYOUT_VERSION_INFO:
        return FLEXBEAM_LAYOUT_VERSION;
    case FLEXBEAM_LAYOUT_MAX_STATES:
        return FLEXBEAM_MAX_STATES;
    case FLEXBEAM_LAYOUT_INNER_PARAMS_SIZE:
        return (long)sizeof(flexbeam_inner_params);
    case FLEXBEAM_LAYOUT_INNER_PARAMS_C1:
        return (long)offsetof(flexbeam_inner_params, c1);
    case FLEXBEAM_LAYOUT_INNER_PARAMS_LIMIT:
        return (long)offsetof(flexbeam_inner_params, input_limit);
    case FLEXBEAM_LAYOUT_INNER_STATE_SIZE:
        return (long)sizeof(flexbeam_inner_state);
    case FLEXBEAM_LAYOUT_INNER_OUTPUT_SIZE:
        return (long)sizeof(flexbeam_inner_output);
    case FLEXBEAM_LAYOUT_PWA_SIZE:
        return (long)sizeof(flexbeam_pwa);
    case FLEXBEAM_LAYOUT_PWA_TOLERANCE:
        return (long)offsetof(flexbeam_pwa, tolerance);
    case FLEXBEAM_LAYOUT_SIM_PARAMS_SIZE:
        return (long)sizeof(flexbeam_sim_params);
    case FLEXBEAM_LAYOUT_SIM_STATE_SIZE:
        return (long)sizeof(flexbeam_sim_state);
    case FLEXBEAM_LAYOUT_ESTIMATOR_PARAMS_SIZE:
        return (long)sizeof(flexbeam_estimator_params);
    case FLEXBEAM_LAYOUT_ESTIMATOR_PARAMS_LIMIT:
        return (long)offsetof(flexbeam_estimator_params, input_limit);
    case FLEXBEAM_LAYOUT_ESTIMATOR_STATE_SIZE:
        return (long)sizeof(flexbeam_estimator_state);
    case FLEXBEAM_LAYOUT_PWA_INPUT_BOUND:
        return (long)offsetof(flexbeam_pwa, input_bound);
    case FLEXBEAM_LAYOUT_PWA_NODE_NORMAL:
        return (long)offsetof(flexbeam_pwa, node_normal);
    default:
        return -1;
    }
}

/* Every field of every struct that the Python binding mirrors, by name: a binding that
 * swaps two fields of the same type (same sizes) is caught here, where sizes cannot. */
#define FIELD(type, member) { #type "." #member, (long)offsetof(type, member) }

const char *flexbeam_layout_field(int index, long *offset)
{
    static const struct {
        const char *name;
        long offset;
    } table[] = {
        FIELD(flexbeam_inner_params, n),
        FIELD(flexbeam_inner_params, integrator),
        FIELD(flexbeam_inner_params, K),
        FIELD(flexbeam_inner_params, P),
        FIELD(flexbeam_inner_params, Q),
        FIELD(flexbeam_inner_params, PB),
        FIELD(flexbeam_inner_params, c1),
        FIELD(flexbeam_inner_params, c2),
        FIELD(flexbeam_inner_params, c_relax),
        FIELD(flexbeam_inner_params, epsilon),
        FIELD(flexbeam_inner_params, sigma_disturbance),
        FIELD(flexbeam_inner_params, integrator_bound),
        FIELD(flexbeam_inner_params, integrator_gain),
        FIELD(flexbeam_inner_params, dt),
        FIELD(flexbeam_inner_params, input_limit),
        FIELD(flexbeam_inner_params, step_row),
        FIELD(flexbeam_inner_params, switching),
        FIELD(flexbeam_inner_state, delta_hat),
        FIELD(flexbeam_inner_output, u),
        FIELD(flexbeam_inner_output, V),
        FIELD(flexbeam_inner_output, sigma),
        FIELD(flexbeam_inner_output, zPB),
        FIELD(flexbeam_inner_output, Kz),
        FIELD(flexbeam_estimator_params, n),
        FIELD(flexbeam_estimator_params, n_ref),
        FIELD(flexbeam_estimator_params, ref_index),
        FIELD(flexbeam_estimator_params, disturbance_index),
        FIELD(flexbeam_estimator_params, A),
        FIELD(flexbeam_estimator_params, B),
        FIELD(flexbeam_estimator_params, C),
        FIELD(flexbeam_estimator_params, L),
        FIELD(flexbeam_estimator_params, K_modes),
        FIELD(flexbeam_estimator_params, modes_limit),
        FIELD(flexbeam_estimator_params, input_limit),
        FIELD(flexbeam_estimator_params, delay),
        FIELD(flexbeam_estimator_params, nq),
        FIELD(flexbeam_estimator_params, QA),
        FIELD(flexbeam_estimator_params, QB),
        FIELD(flexbeam_estimator_params, QC),
        FIELD(flexbeam_estimator_params, QD),
        FIELD(flexbeam_estimator_params, nq_blocks),
        FIELD(flexbeam_estimator_params, QA_blocks),
        FIELD(flexbeam_estimator_params, QA_bands),
        FIELD(flexbeam_estimator_state, x),
        FIELD(flexbeam_estimator_state, u_held),
        FIELD(flexbeam_estimator_state, xq),
        FIELD(flexbeam_sim_params, n_truth),
        FIELD(flexbeam_sim_params, n_ref),
        FIELD(flexbeam_sim_params, Ad),
        FIELD(flexbeam_sim_params, Bd),
        FIELD(flexbeam_sim_params, tip_row),
        FIELD(flexbeam_sim_params, Ad_ref),
        FIELD(flexbeam_sim_params, Bd_ref),
        FIELD(flexbeam_sim_params, phi1_tip),
        FIELD(flexbeam_sim_params, quantum),
        FIELD(flexbeam_sim_params, coulomb),
        FIELD(flexbeam_sim_params, stick_velocity),
        FIELD(flexbeam_sim_params, input_limit),
        FIELD(flexbeam_sim_params, dt),
        FIELD(flexbeam_sim_params, adversarial),
        FIELD(flexbeam_sim_params, exact_velocity),
        FIELD(flexbeam_sim_params, delay),
        FIELD(flexbeam_sim_params, strain_row),
        FIELD(flexbeam_sim_state, x),
        FIELD(flexbeam_sim_state, x_ref),
        FIELD(flexbeam_sim_state, last_tip),
        FIELD(flexbeam_sim_state, last_base),
        FIELD(flexbeam_sim_state, primed),
        FIELD(flexbeam_sim_state, stuck),
        FIELD(flexbeam_sim_state, u_held),
        FIELD(flexbeam_pwa, n_params),
        FIELD(flexbeam_pwa, n_regions),
        FIELD(flexbeam_pwa, row_start),
        FIELD(flexbeam_pwa, A_rows),
        FIELD(flexbeam_pwa, b),
        FIELD(flexbeam_pwa, gain),
        FIELD(flexbeam_pwa, offset),
        FIELD(flexbeam_pwa, horizon),
        FIELD(flexbeam_pwa, lower),
        FIELD(flexbeam_pwa, upper),
        FIELD(flexbeam_pwa, node_dim),
        FIELD(flexbeam_pwa, node_split),
        FIELD(flexbeam_pwa, node_left),
        FIELD(flexbeam_pwa, node_right),
        FIELD(flexbeam_pwa, leaf_items),
        FIELD(flexbeam_pwa, base_lo),
        FIELD(flexbeam_pwa, base_hi),
        FIELD(flexbeam_pwa, travel_lo),
        FIELD(flexbeam_pwa, travel_hi),
        FIELD(flexbeam_pwa, base_lower),
        FIELD(flexbeam_pwa, base_upper),
        FIELD(flexbeam_pwa, base_start),
        FIELD(flexbeam_pwa, base_rows),
        FIELD(flexbeam_pwa, n_base_rows),
        FIELD(flexbeam_pwa, base_index),
        FIELD(flexbeam_pwa, tolerance),
        FIELD(flexbeam_pwa, n_rows),
        FIELD(flexbeam_pwa, n_nodes),
        FIELD(flexbeam_pwa, n_leaf_items),
        FIELD(flexbeam_pwa, input_bound),
        FIELD(flexbeam_pwa, node_normal),
        FIELD(flexbeam_controller, inner),
        FIELD(flexbeam_controller, estimator),
        FIELD(flexbeam_controller, law),
        FIELD(flexbeam_controller, n_ref),
        FIELD(flexbeam_controller, Ad_ref),
        FIELD(flexbeam_controller, Bd_ref),
        FIELD(flexbeam_controller, Ad_period),
        FIELD(flexbeam_controller, Bd_period),
        FIELD(flexbeam_controller, steps_per_period),
        FIELD(flexbeam_controller, base_index),
        FIELD(flexbeam_controller, velocity_index),
        FIELD(flexbeam_controller, n_constraints),
        FIELD(flexbeam_controller, H),
        FIELD(flexbeam_controller, ref_lower),
        FIELD(flexbeam_controller, ref_upper),
        FIELD(flexbeam_controller, budget),
        FIELD(flexbeam_controller, tail_start),
        FIELD(flexbeam_controller, tail_gain),
        FIELD(flexbeam_controller, tail_offset),
        FIELD(flexbeam_controller_state, inner),
        FIELD(flexbeam_controller_state, estimator),
        FIELD(flexbeam_controller_state, x_ref),
        FIELD(flexbeam_controller_state, x_period),
        FIELD(flexbeam_controller_state, u_r),
        FIELD(flexbeam_controller_state, target),
        FIELD(flexbeam_controller_state, sample),
        FIELD(flexbeam_controller_state, region),
        FIELD(flexbeam_controller_state, plan),
        FIELD(flexbeam_controller_state, plan_length),
        FIELD(flexbeam_controller_state, plan_next),
        FIELD(flexbeam_controller_state, plan_target),
        FIELD(flexbeam_outer_output, u_r),
        FIELD(flexbeam_outer_output, region),
        FIELD(flexbeam_outer_output, action),
        FIELD(flexbeam_outer_output, law_status),
    };
    if (index < 0 || index >= (int)(sizeof table / sizeof table[0])) {
        return 0;
    }
    if (offset) {
        *offset = table[index].offset;
    }
    return table[index].name;
}
