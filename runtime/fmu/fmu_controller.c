/* fmu_controller.c - the exported controller (flexbeam.h, its generated data) as an FMI 2.0 co-simulation slave at the inner rate. */
/*
 * The controller is the one of `flexbeam export`: flexbeam_controller_data.c (the design,
 * static const) run by the runtime's flexbeam_controller_* functions; this file only maps
 * FMI calls onto them. Value references and the GUID come from flexbeam_fmu_model.h,
 * generated with modelDescription.xml (src/flexbeam/fmu/controller.py).
 *
 * Timing (one communication step = one inner sample dt, any other step size is refused):
 * at the communication point t_k the master sets the measurements y_k = (w, p_b) and the
 * target; the outputs at t_k (u_k, u_r, V/c2, the statuses) are the inner step on y_k, a
 * direct feedthrough: fmi2GetReal computes them on a copy of the state, and fmi2DoStep
 * commits that copy and moves to t_{k+1}. At a period boundary kT the outer step (the explicit
 * law, its fallbacks) runs first, with the target given at kT. The master applies S(u_k)
 * over [t_k, t_{k+1}). In initialization mode the outputs read 0: the controller's state
 * starts at fmi2ExitInitializationMode (from the base position and target given by then).
 */
#include <string.h>

#include "flexbeam.h"
#include "flexbeam_controller_data.h"
#include "flexbeam_fmu_model.h"
#include "fmu_common.h"

#if !FLEXBEAM_DATA_ESTIMATED || !FLEXBEAM_DATA_HAS_LAW
#error "fmu_controller: needs a design on the Kalman filter's estimate and an explicit law"
#endif

typedef struct {
    flexbeam_fmu_base base;               /* first: fmu_common.c works on it */
    const flexbeam_controller *c;
    flexbeam_controller_state state;      /* at the instance's time t_k, before its sample */
    flexbeam_controller_state trial;      /* after the sample on the current inputs */
    int trial_valid;
    double in[FLEXBEAM_FMU_REAL_INPUTS];  /* base_position, tip_deflection, target */
    double out[FLEXBEAM_FMU_REALS];       /* indexed by value reference */
    int iout[FLEXBEAM_FMU_INTEGERS];
    int outer_status, outer_action;       /* of the last outer step (0, -1 before one) */
} controller_fmu;

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    controller_fmu *m;
    int status;
    (void)fmuResourceLocation;
    (void)visible;
    m = (controller_fmu *)flexbeam_fmu_new(sizeof *m, FLEXBEAM_DATA_DT, instanceName, fmuType,
                                           fmuGUID, FLEXBEAM_FMU_GUID, functions, loggingOn);
    if (!m) {
        return NULL;
    }
    m->c = &flexbeam_data_controller;
    status = flexbeam_controller_check(m->c);
    if (status != FLEXBEAM_OK) {
        FLEXBEAM_FMU_LOG(&m->base, fmi2Error, "fmi2Instantiate: the controller data are "
                         "refused: %s", flexbeam_status_message(status));
        flexbeam_fmu_delete(m);
        return NULL;
    }
    m->outer_action = -1;
    return m;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    controller_fmu *m = (controller_fmu *)c;
    if (!m) {
        return fmi2Error;
    }
    memset(m->in, 0, sizeof m->in);
    memset(m->out, 0, sizeof m->out);
    memset(m->iout, 0, sizeof m->iout);
    m->trial_valid = 0;
    m->outer_status = 0;
    m->outer_action = -1;
    flexbeam_fmu_restart(&m->base);
    return fmi2OK;
}

/* The sample at t_k on the current inputs, on a copy of the state: the outputs. */
static int compute(controller_fmu *m)
{
    flexbeam_inner_output io;
    flexbeam_outer_output oo;
    flexbeam_real y[FLEXBEAM_ESTIMATOR_OUTPUTS];
    int status, outer_status = m->outer_status, outer_action = m->outer_action;
    if (m->trial_valid) {
        return m->iout[FLEXBEAM_FMU_VR_STATUS];
    }
    m->trial = m->state;
    if (m->trial.sample == m->c->steps_per_period) {         /* the period kT begins */
        outer_status = flexbeam_controller_outer_step(m->c, &m->trial,
                                                      m->in[FLEXBEAM_FMU_VR_TARGET], &oo);
        outer_action = oo.action;
    }
    y[0] = m->in[FLEXBEAM_FMU_VR_TIP_DEFLECTION];
    y[1] = m->in[FLEXBEAM_FMU_VR_BASE_POSITION];
    status = flexbeam_controller_inner_step(m->c, &m->trial, y, &io);
    m->out[FLEXBEAM_FMU_VR_U] = io.u;
    m->out[FLEXBEAM_FMU_VR_U_R] = m->trial.u_r;
    m->out[FLEXBEAM_FMU_VR_V_OVER_C2] = io.V / m->c->inner->c2;
    m->out[FLEXBEAM_FMU_VR_REFERENCE_BASE_POSITION] = m->state.sample == m->c->steps_per_period
        ? m->trial.x_period[m->c->base_index] : m->state.x_ref[m->c->base_index];
    m->iout[FLEXBEAM_FMU_VR_STATUS] = status;
    m->iout[FLEXBEAM_FMU_VR_OUTER_STATUS] = outer_status;
    m->iout[FLEXBEAM_FMU_VR_OUTER_ACTION] = outer_action;
    m->trial_valid = 1;
    return status;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    controller_fmu *m = (controller_fmu *)c;
    flexbeam_real x_ref0[FLEXBEAM_MAX_STATES];
    const flexbeam_real p0 = m ? m->in[FLEXBEAM_FMU_VR_BASE_POSITION] : 0.0;
    int i, status;
    if (flexbeam_fmu_phase_ok(&m->base, FLEXBEAM_FMU_IN(FLEXBEAM_FMU_INITIALIZING),
                              "fmi2ExitInitializationMode") != fmi2OK) {
        return fmi2Error;
    }
    if (!(p0 >= m->c->law->base_lower && p0 <= m->c->law->base_upper)) {
        return FLEXBEAM_FMU_FAIL(&m->base, "fmi2ExitInitializationMode: base_position = %g m: "
                                 "must be inside the reference constraints [%g, %g] m of X' "
                                 "(the reference starts at rest at the measured base "
                                 "position)", p0, m->c->law->base_lower, m->c->law->base_upper);
    }
    for (i = 0; i < m->c->n_ref; ++i) {
        x_ref0[i] = 0.0;
    }
    x_ref0[m->c->base_index] = p0;
    status = flexbeam_controller_init(m->c, &m->state, x_ref0, m->in[FLEXBEAM_FMU_VR_TARGET]);
    if (status != FLEXBEAM_OK) {
        return FLEXBEAM_FMU_FAIL(&m->base, "fmi2ExitInitializationMode: %s",
                                 flexbeam_status_message(status));
    }
    m->trial_valid = 0;
    m->base.phase = FLEXBEAM_FMU_STEPPING;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    controller_fmu *m = (controller_fmu *)c;
    long substeps;
    int status;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (flexbeam_fmu_step_ok(&m->base, currentCommunicationPoint, communicationStepSize, 0,
                             &substeps) != fmi2OK) {
        return fmi2Error;
    }
    status = compute(m);
    if (status & (FLEXBEAM_BAD_SIZE | FLEXBEAM_BAD_PARAMS | FLEXBEAM_BAD_LAW)) {
        return FLEXBEAM_FMU_FAIL(&m->base, "fmi2DoStep: %s", flexbeam_status_message(status));
    }
    m->state = m->trial;
    m->outer_status = m->iout[FLEXBEAM_FMU_VR_OUTER_STATUS];
    m->outer_action = m->iout[FLEXBEAM_FMU_VR_OUTER_ACTION];
    m->trial_valid = 0;
    m->base.samples += 1;
    if (status & FLEXBEAM_NONFINITE_INPUT) {
        FLEXBEAM_FMU_LOG(&m->base, fmi2Warning, "fmi2DoStep at t = %.17g s: %s",
                         currentCommunicationPoint, flexbeam_status_message(status));
        return fmi2Warning;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    controller_fmu *m = (controller_fmu *)c;
    size_t i;
    if (flexbeam_fmu_phase_ok(&m->base, FLEXBEAM_FMU_SETTABLE, "fmi2SetReal") != fmi2OK) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) {
        if (vr[i] >= FLEXBEAM_FMU_REAL_INPUTS) {
            FLEXBEAM_FMU_LOG(&m->base, fmi2Error, "fmi2SetReal: value reference %u is not an "
                             "input (inputs: 0..%d)", (unsigned)vr[i],
                             FLEXBEAM_FMU_REAL_INPUTS - 1);
            return fmi2Error;
        }
    }
    for (i = 0; i < nvr; ++i) {
        m->in[vr[i]] = value[i];
    }
    m->trial_valid = 0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    controller_fmu *m = (controller_fmu *)c;
    size_t i;
    if (flexbeam_fmu_get_ok(&m->base, "fmi2GetReal", "Real", vr, nvr, FLEXBEAM_FMU_REALS)
        != fmi2OK) {
        return fmi2Error;
    }
    if (m->base.phase != FLEXBEAM_FMU_INITIALIZING) {
        compute(m);
    }
    for (i = 0; i < nvr; ++i) {
        value[i] = vr[i] < FLEXBEAM_FMU_REAL_INPUTS ? m->in[vr[i]] : m->out[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)vr;
    (void)value;
    return flexbeam_fmu_refuse_set(c, nvr, "fmi2SetInteger: the Integer variables are outputs");
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    controller_fmu *m = (controller_fmu *)c;
    size_t i;
    if (flexbeam_fmu_get_ok(&m->base, "fmi2GetInteger", "Integer", vr, nvr,
                            FLEXBEAM_FMU_INTEGERS) != fmi2OK) {
        return fmi2Error;
    }
    if (m->base.phase != FLEXBEAM_FMU_INITIALIZING) {
        compute(m);
    }
    for (i = 0; i < nvr; ++i) {
        value[i] = m->iout[vr[i]];
    }
    return fmi2OK;
}
