/* status.c - the status-to-message table of the runtime. */
#include <stddef.h>

#include "flexbeam.h"

const char *flexbeam_status_message(int status)
{
    static const struct {
        int flag;
        const char *text;
    } table[] = {
        {FLEXBEAM_BAD_SIZE, "a size argument is out of range; outputs untouched"},
        {FLEXBEAM_BAD_PARAMS, "a controller parameter is missing, non-finite or out of range"},
        {FLEXBEAM_BAD_LAW, "the explicit law's data are inconsistent (index, size or value); u = 0"},
        {FLEXBEAM_NONFINITE_INPUT, "a non-finite input was replaced by the safe output"},
        {FLEXBEAM_FALLBACK_HOLD, "the explicit law did not serve; u_r = 0 (braking would leave X')"},
        {FLEXBEAM_FALLBACK_BRAKE, "the explicit law did not serve; u_r brakes the reference stage"},
        {FLEXBEAM_FALLBACK_TAIL, "the explicit law did not serve; u_r continues its last plan"},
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
