/* example.c - the exported controller's two-rate loop against the C plant (software in the loop), a CSV log. */
/*
 * Usage: example [--duration S] [--target P] [--start P] [--disturbance V] [--out FILE]
 *
 * The plant (flexbeam_sim.h) is the simulator's truth model with the design's sensors and
 * friction, from flexbeam_plant_data.c; the controller (flexbeam.h) is the design of
 * flexbeam_controller_data.c. Every inner sample: measure, inner step, S(u), plant step.
 * Every period T: the outer step (the explicit law, its fallback), or, without a law, the
 * reference held at rest at the target. One CSV row per inner sample (stdout by default).
 * Only this program uses stdio; the controller sources do not.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "flexbeam.h"
#include "flexbeam_controller_data.h"
#include "flexbeam_plant_data.h"
#include "flexbeam_sim.h"

static int number(const char *text, double *value)
{
    char *end;
    *value = strtod(text, &end);
    return end != text && *end == '\0';
}

int main(int argc, char **argv)
{
    const flexbeam_controller *c = &flexbeam_data_controller;
    static flexbeam_sim_state plant;
    static flexbeam_controller_state cs;
    double duration = 1.0, target = 0.4, start = 0.0, disturbance = 0.0;
    double meas[FLEXBEAM_MAX_STATES], y[FLEXBEAM_ESTIMATOR_OUTPUTS], row[FLEXBEAM_SIM_LOG];
    double x_ref0[FLEXBEAM_MAX_STATES], rest[FLEXBEAM_MAX_STATES];
    const char *path = NULL;
    FILE *out = stdout;
    long k, periods, steps = 0, outer_calls = 0, actions[5] = {0, 0, 0, 0, 0};
    int i, j, status, outer_status = 0, n = flexbeam_data_plant.n_truth;
    flexbeam_inner_output io;
    flexbeam_outer_output oo;

    for (i = 1; i < argc; i += 2) {
        double *dst = NULL;
        if (i + 1 >= argc) {
            fprintf(stderr, "example: %s needs a value\n", argv[i]);
            return 2;
        }
        if (strcmp(argv[i], "--duration") == 0) dst = &duration;
        else if (strcmp(argv[i], "--target") == 0) dst = &target;
        else if (strcmp(argv[i], "--start") == 0) dst = &start;
        else if (strcmp(argv[i], "--disturbance") == 0) dst = &disturbance;
        else if (strcmp(argv[i], "--out") == 0) path = argv[i + 1];
        else {
            fprintf(stderr, "example: unknown option %s\n", argv[i]);
            return 2;
        }
        if (dst && !number(argv[i + 1], dst)) {
            fprintf(stderr, "example: %s = %s: not a number\n", argv[i], argv[i + 1]);
            return 2;
        }
    }
    if (!(duration > 0.0 && duration <= 3600.0)) {
        fprintf(stderr, "example: --duration = %g: must be in (0, 3600] s\n", duration);
        return 2;
    }
    status = flexbeam_controller_check(c);
    if (status) {
        fprintf(stderr, "example: the controller data are refused: %s\n",
                flexbeam_status_message(status));
        return 1;
    }
    /* the plant at rest at `start`; the reference starts at the plant's base state */
    memset(&plant, 0, sizeof plant);
    plant.x[n - 2] = start;
    for (i = 0; i < c->n_ref; ++i) {
        x_ref0[i] = 0.0;
        rest[i] = 0.0;
    }
    x_ref0[c->base_index] = start;
    rest[c->base_index] = target;
    status = flexbeam_controller_init(c, &cs, x_ref0, target);
    if (status) {
        fprintf(stderr, "example: init: %s\n", flexbeam_status_message(status));
        return 1;
    }
    if (path) {
        out = fopen(path, "w");
        if (!out) {
            fprintf(stderr, "example: --out = %s: cannot be written\n", path);
            return 2;
        }
    }
    fprintf(out, "t,u,u_applied,tip_position,tip_deflection,tip_deflection_rate,base_position,"
                 "base_velocity,V,status,u_r,target,outer_status\n");
    periods = (long)(duration / (c->inner->dt * c->steps_per_period) + 1.0 - 1e-9);
    for (k = 0; k < periods; ++k) {
        for (j = 0; j < c->steps_per_period; ++j) {
            double u_r = cs.u_r, s_u;
            flexbeam_plant_measure(&flexbeam_data_plant, &plant, NULL, meas, y);
            status = flexbeam_controller_inner_step(c, &cs, c->estimator ? y : meas, &io);
            s_u = flexbeam_saturate(io.u, flexbeam_data_plant.input_limit);
            flexbeam_plant_log_row(&flexbeam_data_plant, &plant, io.u, s_u, io.V, status, row);
            fprintf(out, "%.17g", (double)steps * c->inner->dt);
            for (i = 0; i < FLEXBEAM_SIM_LOG; ++i) {
                fprintf(out, ",%.17g", row[i]);
            }
            fprintf(out, ",%.17g,%.17g,%d\n", u_r, cs.target, outer_status);
            flexbeam_plant_advance(&flexbeam_data_plant, &plant, s_u + disturbance);
            ++steps;
        }
        if (c->law) {
            outer_status = flexbeam_controller_outer_step(c, &cs, target, &oo);
            ++outer_calls;
            ++actions[oo.action];
        } else {
            cs.target = target;
            flexbeam_controller_hold(c, &cs, rest, 0.0);
        }
    }
    if (out != stdout) {
        fclose(out);
    }
    fprintf(stderr, "example: %ld samples, %ld outer steps: law %ld, at rest %ld, "
                    "fallbacks: tail %ld, brake %ld, hold %ld\n", steps, outer_calls,
            actions[FLEXBEAM_OUTER_LAW], actions[FLEXBEAM_OUTER_AT_REST],
            actions[FLEXBEAM_OUTER_TAIL], actions[FLEXBEAM_OUTER_BRAKE],
            actions[FLEXBEAM_OUTER_HOLD]);
    return 0;
}
