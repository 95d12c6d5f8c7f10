/* layout.c - sizes of the shared structs, read by the Python binding at load time. */
#include "flexbeam.h"

long flexbeam_layout_info(int which)
{
    switch (which) {
    case 0:
        return FLEXBEAM_LAYOUT_VERSION;
    case 1:
        return FLEXBEAM_MAX_STATES;
    default:
        return -1;
    }
}
