/* fmu_plant.c - the simulator's truth plant (flexbeam_sim.h: modes, friction, sensors) as an FMI 2.0 co-simulation slave. */
/*
 * The plant is the one every C1 and baseline simulation runs: flexbeam_plant_data.c (the
 * generated truth model, sensors and Coulomb friction of the config) stepped by sim.c's
 * flexbeam_plant_advance and measured by flexbeam_plant_measure; this file only maps FMI
 * calls onto them. Value references and the GUID come from flexbeam_fmu_model.h.
 *
 * Timing: the outputs at a communication point t are the sensors' readings at t and the true
 * state at t (no direct feedthrough). fmi2DoStep(t, m dt) holds S(u) + disturbance over the
 * m samples of the truth's exact ZOH step (m >= 1 whole; another step size is refused).
 */
#include <math.h>
#include <string.h>

#include "flexbeam_fmu_model.h"
#include "flexbeam_plant_data.h"
#include "flexbeam_sim.h"
#include "fmu_common.h"

typedef struct {
    flexbeam_fmu_base base;               /* first: fmu_common.c works on it */
    const flexbeam_sim_params *p;
    flexbeam_sim_state st;
    double real[FLEXBEAM_FMU_REALS];      /* every Real variable, by value reference */
} plant_fmu;

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    plant_fmu *m;
    (void)fmuResourceLocation;
    (void)visible;
    m = (plant_fmu *)flexbeam_fmu_new(sizeof *m, flexbeam_data_plant.dt, instanceName, fmuType,
                                      fmuGUID, FLEXBEAM_FMU_GUID, functions, loggingOn);
    if (!m) {
        return NULL;
    }
    m->p = &flexbeam_data_plant;
    m->real[FLEXBEAM_FMU_VR_START_POSITION] = FLEXBEAM_FMU_START_POSITION_DEFAULT;
    return m;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    plant_fmu *m = (plant_fmu *)c;
    if (!m) {
        return fmi2Error;
    }
    memset(&m->st, 0, sizeof m->st);
    memset(m->real, 0, sizeof m->real);
    m->real[FLEXBEAM_FMU_VR_START_POSITION] = FLEXBEAM_FMU_START_POSITION_DEFAULT;
    flexbeam_fmu_restart(&m->base);
    return fmi2OK;
}

/* The outputs at the current time: the sensors (which also keep their last reading) and the
 * true state (the simulator's log row). */
static void measure(plant_fmu *m)
{
    double meas[FLEXBEAM_MAX_STATES], y[FLEXBEAM_ESTIMATOR_OUTPUTS], row[FLEXBEAM_SIM_LOG];
    flexbeam_plant_measure(m->p, &m->st, NULL, meas, y);
    flexbeam_plant_log_row(m->p, &m->st, 0.0, 0.0, 0.0, 0, row);
    m->real[FLEXBEAM_FMU_VR_TIP_DEFLECTION] = y[0];
    m->real[FLEXBEAM_FMU_VR_BASE_POSITION] = y[1];
    m->real[FLEXBEAM_FMU_VR_TRUE_TIP_POSITION] = row[2];
    m->real[FLEXBEAM_FMU_VR_TRUE_TIP_DEFLECTION] = row[3];
    m->real[FLEXBEAM_FMU_VR_TRUE_TIP_DEFLECTION_RATE] = row[4];
    m->real[FLEXBEAM_FMU_VR_TRUE_BASE_POSITION] = row[5];
    m->real[FLEXBEAM_FMU_VR_TRUE_BASE_VELOCITY] = row[6];
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    plant_fmu *m = (plant_fmu *)c;
    double p0;
    if (flexbeam_fmu_phase_ok(&m->base, FLEXBEAM_FMU_IN(FLEXBEAM_FMU_INITIALIZING),
                              "fmi2ExitInitializationMode") != fmi2OK) {
        return fmi2Error;
    }
    p0 = m->real[FLEXBEAM_FMU_VR_START_POSITION];
    if (!isfinite(p0)) {
        return FLEXBEAM_FMU_FAIL(&m->base, "fmi2ExitInitializationMode: start_position is not "
                                 "finite");
    }
    memset(&m->st, 0, sizeof m->st);
    m->st.x[m->p->n_truth - 2] = p0;      /* at rest at p0, the beam undeflected */
    measure(m);
    m->base.phase = FLEXBEAM_FMU_STEPPING;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    plant_fmu *m = (plant_fmu *)c;
    long k, substeps;
    double drive;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (flexbeam_fmu_step_ok(&m->base, currentCommunicationPoint, communicationStepSize, 1,
                             &substeps) != fmi2OK) {
        return fmi2Error;
    }
    drive = flexbeam_saturate(m->real[FLEXBEAM_FMU_VR_U], m->p->input_limit)
            + m->real[FLEXBEAM_FMU_VR_DISTURBANCE];
    if (!isfinite(drive)) {
        FLEXBEAM_FMU_LOG(&m->base, fmi2Error, "fmi2DoStep at t = %.17g s: the disturbance "
                         "input is not finite", currentCommunicationPoint);
        return fmi2Error;
    }
    for (k = 0; k < substeps; ++k) {
        flexbeam_plant_advance(m->p, &m->st, drive);
        measure(m);         /* every sample: the sensors' last reading stays per sample */
    }
    m->base.samples += substeps;
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    plant_fmu *m = (plant_fmu *)c;
    size_t i;
    if (flexbeam_fmu_phase_ok(&m->base, FLEXBEAM_FMU_SETTABLE, "fmi2SetReal") != fmi2OK) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) {
        const int input = vr[i] == FLEXBEAM_FMU_VR_U || vr[i] == FLEXBEAM_FMU_VR_DISTURBANCE;
        const int parameter = vr[i] == FLEXBEAM_FMU_VR_START_POSITION;
        if (!input && !(parameter && m->base.phase != FLEXBEAM_FMU_STEPPING)) {
            FLEXBEAM_FMU_LOG(&m->base, fmi2Error, "fmi2SetReal: value reference %u: %s",
                             (unsigned)vr[i], parameter ? "start_position is fixed after "
                             "initialization" : "not an input or a parameter");
            return fmi2Error;
        }
    }
    for (i = 0; i < nvr; ++i) {
        m->real[vr[i]] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    plant_fmu *m = (plant_fmu *)c;
    size_t i;
    if (flexbeam_fmu_get_ok(&m->base, "fmi2GetReal", "Real", vr, nvr, FLEXBEAM_FMU_REALS)
        != fmi2OK) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) {
        value[i] = m->real[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)vr;
    (void)value;
    return flexbeam_fmu_refuse_set(c, nvr, "fmi2SetInteger: the FMU has no Integer variables");
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    return fmi2SetInteger(c, vr, nvr, (const fmi2Integer *)value);
}
