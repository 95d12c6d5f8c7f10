/* layout.c - sizes and offsets of the shared structs, read by the Python binding at load. */
#include <stddef.h>

#include "flexbeam.h"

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

const char *flexbeam_status_message(int status)
{
    static const struct {
        int flag;
        const char *text;
    } table[] = {
        {FLEXBEAM_BAD_SIZE, "a size argument is out of range; outputs untouched"},
        {FLEXBEAM_BAD_LAW, "the explicit law's data are inconsistent (index, size or value); u = 0"},
        {FLEXBEAM_NONFINITE_INPUT, "a non-finite input was replaced by the safe output"},
        {FLEXBEAM_OUTSIDE_PARTITION, "the point lies outside the explicit law's partition"},
        {FLEXBEAM_OUTSIDE_OMEGA, "the tracking error left Omega (V > c2)"},
        {FLEXBEAM_SATURATED, "the command exceeds u_M; the actuator applies S(u)"},
    };
    size_t i;
    if (status == FLEXBEAM_OK) {
        return "ok";
    }
    for (i = 0; i < sizeof(table) / sizeof(table[0]); ++i) {
        if (status & table[i].flag) {
            return table[i].text;
        }
    }
    return "unknown status";
}
