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
