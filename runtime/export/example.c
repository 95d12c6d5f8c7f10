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
    /* what the controller reads, in its real type (float with FLEXBEAM_FLOAT) */
    flexbeam_real meas_c[FLEXBEAM_MAX_STATES], x_ref0[FLEXBEAM_MAX_STATES];
    flexbeam_real rest[FLEXBEAM_MAX_STATES];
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
    x_ref0[c->base_index] = (flexbeam_real)start;
    rest[c->base_index] = (flexbeam_real)target;
    status = flexbeam_controller_init(c, &cs, x_ref0, (flexbeam_real)target);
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
    periods = (long)(duration / (flexbeam_data_plant.dt * c->steps_per_period) + 1.0 - 1e-9);
    for (k = 0; k < periods; ++k) {
        for (j = 0; j < c->steps_per_period; ++j) {
            double u_r = (double)cs.u_r, u, s_u;
            flexbeam_plant_measure(&flexbeam_data_plant, &plant, NULL, meas, y);
            if (c->estimator) {
                meas_c[0] = (flexbeam_real)y[0];
                meas_c[1] = (flexbeam_real)y[1];
            } else {
                for (i = 0; i < c->n_ref; ++i) {
                    meas_c[i] = (flexbeam_real)meas[i];
                }
            }
            status = flexbeam_controller_inner_step(c, &cs, meas_c, &io);
            /* the actuator's S(u), in double: the plant's */
            u = (double)io.u;
            s_u = u != u ? 0.0 : u > flexbeam_data_plant.input_limit ? flexbeam_data_plant.input_limit
                  : (u < -flexbeam_data_plant.input_limit ? -flexbeam_data_plant.input_limit : u);
            flexbeam_plant_log_row(&flexbeam_data_plant, &plant, u, s_u, (double)io.V, status, row);
            fprintf(out, "%.17g", (double)steps * flexbeam_data_plant.dt);
            for (i = 0; i < FLEXBEAM_SIM_LOG; ++i) {
                fprintf(out, ",%.17g", row[i]);
            }
            fprintf(out, ",%.17g,%.17g,%d\n", u_r, (double)cs.target, outer_status);
            flexbeam_plant_advance(&flexbeam_data_plant, &plant, s_u + disturbance);
            ++steps;
        }
        if (c->law) {
            outer_status = flexbeam_controller_outer_step(c, &cs, (flexbeam_real)target, &oo);
            ++outer_calls;
            ++actions[oo.action];
        } else {
            cs.target = (flexbeam_real)target;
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
