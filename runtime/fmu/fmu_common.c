/* fmu_common.c - the model-independent FMI 2.0 functions of the two wrappers: life cycle, logging, step checks, the unsupported calls. */
#include <math.h>
#include <string.h>

#include "fmu_common.h"

void *flexbeam_fmu_new(size_t size, double dt, fmi2String name, fmi2Type type, fmi2String guid,
                       const char *expected_guid, const fmi2CallbackFunctions *functions,
                       fmi2Boolean logging)
{
    flexbeam_fmu_base *b;
    const char *instance = name ? name : "";
    if (!functions || !functions->allocateMemory || !functions->freeMemory) {
        if (functions && functions->logger) {
            functions->logger(functions->componentEnvironment, instance, fmi2Error,
                              "logStatusError", "fmi2Instantiate: the callbacks "
                              "allocateMemory and freeMemory are required");
        }
        return NULL;
    }
    if (!functions->logger) {
        return NULL;     /* FMI 2.0: the logger is required; without it nothing can be said */
    }
    if (type != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, instance, fmi2Error, "logStatusError",
                          "fmi2Instantiate: fmuType = %d: this FMU is for co-simulation only "
                          "(fmi2CoSimulation = %d)", (int)type, (int)fmi2CoSimulation);
        return NULL;
    }
    if (!guid || strcmp(guid, expected_guid) != 0) {
        functions->logger(functions->componentEnvironment, instance, fmi2Error, "logStatusError",
                          "fmi2Instantiate: fmuGUID = %s: must be %s (the modelDescription.xml "
                          "of this binary)", guid ? guid : "(null)", expected_guid);
        return NULL;
    }
    b = (flexbeam_fmu_base *)functions->allocateMemory(1, size);
    if (!b) {
        functions->logger(functions->componentEnvironment, instance, fmi2Error, "logStatusError",
                          "fmi2Instantiate: allocateMemory(%lu) failed", (unsigned long)size);
        return NULL;
    }
    memset(b, 0, size);
    b->cb = *functions;
    strncpy(b->name, instance, sizeof b->name - 1);
    b->logging = logging;
    b->phase = FLEXBEAM_FMU_INSTANTIATED;
    b->dt = dt;
    return b;
}

void flexbeam_fmu_delete(fmi2Component c)
{
    flexbeam_fmu_base *b = (flexbeam_fmu_base *)c;
    if (b) {
        fmi2CallbackFreeMemory release = b->cb.freeMemory;
        release(b);
    }
}

fmi2Status flexbeam_fmu_phase_ok(flexbeam_fmu_base *b, int allowed, const char *function)
{
    static const char *const names[] = {"instantiated", "initialization mode", "step mode",
                                        "terminated", "error"};
    if (!b) {
        return fmi2Error;
    }
    if (allowed & FLEXBEAM_FMU_IN(b->phase)) {
        return fmi2OK;
    }
    FLEXBEAM_FMU_LOG(b, fmi2Error, "%s: not allowed in %s", function,
                     b->phase >= 0 && b->phase <= 4 ? names[b->phase] : "an unknown phase");
    return fmi2Error;
}

fmi2Status flexbeam_fmu_check_step(flexbeam_fmu_base *b, fmi2Real t, fmi2Real h, int multiples,
                                   long *substeps)
{
    const double now = b->start_time + (double)b->samples * b->dt;
    double m;
    if (!(fabs(t - now) <= 1e-9 * b->dt + 1e-12 * fabs(now))) {
        FLEXBEAM_FMU_LOG(b, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %.17g s: must "
                         "be the instance's time %.17g s (no rollback, no gaps)", t, now);
        return fmi2Error;
    }
    m = floor(h / b->dt + 0.5);
    if (!(m >= 1.0 && fabs(h - m * b->dt) <= 1e-9 * b->dt) || (!multiples && m != 1.0)
        || m > 1e9) {
        if (multiples) {
            FLEXBEAM_FMU_LOG(b, fmi2Error, "fmi2DoStep: communicationStepSize = %.17g s: must be "
                             "a whole multiple of the sample period %.17g s", h, b->dt);
        } else {
            FLEXBEAM_FMU_LOG(b, fmi2Error, "fmi2DoStep: communicationStepSize = %.17g s: must "
                             "equal the inner sample period %.17g s (the controller runs at its "
                             "designed rate; it does not sub-step)", h, b->dt);
        }
        return fmi2Error;
    }
    *substeps = (long)m;
    return fmi2OK;
}

void flexbeam_fmu_restart(flexbeam_fmu_base *b)
{
    b->samples = 0;
    b->start_time = 0.0;
    b->phase = FLEXBEAM_FMU_INSTANTIATED;
}

fmi2Status flexbeam_fmu_step_ok(flexbeam_fmu_base *b, fmi2Real t, fmi2Real h, int multiples,
                                long *substeps)
{
    if (flexbeam_fmu_phase_ok(b, FLEXBEAM_FMU_IN(FLEXBEAM_FMU_STEPPING), "fmi2DoStep") != fmi2OK) {
        return fmi2Error;
    }
    return flexbeam_fmu_check_step(b, t, h, multiples, substeps);
}

fmi2Status flexbeam_fmu_get_ok(flexbeam_fmu_base *b, const char *function, const char *kind,
                               const fmi2ValueReference vr[], size_t nvr, int count)
{
    size_t i;
    if (flexbeam_fmu_phase_ok(b, FLEXBEAM_FMU_READABLE, function) != fmi2OK) {
        return fmi2Error;
    }
    for (i = 0; i < nvr; ++i) {
        if (vr[i] >= (fmi2ValueReference)count) {
            FLEXBEAM_FMU_LOG(b, fmi2Error, "%s: value reference %u: no such %s variable (0..%d)",
                             function, (unsigned)vr[i], kind, count - 1);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status flexbeam_fmu_refuse_set(fmi2Component c, size_t nvr, const char *message)
{
    flexbeam_fmu_base *b = (flexbeam_fmu_base *)c;
    if (nvr == 0) {
        return fmi2OK;
    }
    if (b) {
        FLEXBEAM_FMU_LOG(b, fmi2Error, "%s", message);
    }
    return fmi2Error;
}

/* ------------------------------------------------------------ functions of both wrappers */
const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    flexbeam_fmu_base *b = (flexbeam_fmu_base *)c;
    (void)nCategories;
    (void)categories;
    if (!b) {
        return fmi2Error;
    }
    b->logging = loggingOn;
    return fmi2OK;
}

static fmi2Status unsupported(fmi2Component c, const char *function)
{
    flexbeam_fmu_base *b = (flexbeam_fmu_base *)c;
    if (b) {
        FLEXBEAM_FMU_LOG(b, fmi2Error, "%s: not supported by this FMU (see its "
                         "modelDescription.xml capabilities)", function);
    }
    return fmi2Error;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : unsupported(c, "fmi2GetBoolean (the FMU has no Boolean variables)");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : unsupported(c, "fmi2SetBoolean (the FMU has no Boolean variables)");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : unsupported(c, "fmi2GetString (the FMU has no String variables)");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : unsupported(c, "fmi2SetString (the FMU has no String variables)");
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    return unsupported(c, "fmi2GetFMUstate");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    (void)FMUstate;
    return unsupported(c, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)FMUstate;
    return unsupported(c, "fmi2FreeFMUstate");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    return unsupported(c, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    (void)serializedState;
    (void)size;
    (void)FMUstate;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep (fmi2DoStep never returns fmi2Pending)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    flexbeam_fmu_base *b = (flexbeam_fmu_base *)c;
    if (b && s == fmi2LastSuccessfulTime && value) {
        *value = b->start_time + (double)b->samples * b->dt;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetRealStatus (only fmi2LastSuccessfulTime)");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}

void fmi2FreeInstance(fmi2Component c)
{
    flexbeam_fmu_delete(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    flexbeam_fmu_base *b = (flexbeam_fmu_base *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (flexbeam_fmu_phase_ok(b, FLEXBEAM_FMU_IN(FLEXBEAM_FMU_INSTANTIATED),
                              "fmi2SetupExperiment") != fmi2OK) {
        return fmi2Error;
    }
    if (!isfinite(startTime)) {
        FLEXBEAM_FMU_LOG(b, fmi2Error, "fmi2SetupExperiment: startTime is not finite");
        return fmi2Error;
    }
    b->start_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    flexbeam_fmu_base *b = (flexbeam_fmu_base *)c;
    if (flexbeam_fmu_phase_ok(b, FLEXBEAM_FMU_IN(FLEXBEAM_FMU_INSTANTIATED),
                              "fmi2EnterInitializationMode") != fmi2OK) {
        return fmi2Error;
    }
    b->phase = FLEXBEAM_FMU_INITIALIZING;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    flexbeam_fmu_base *b = (flexbeam_fmu_base *)c;
    if (flexbeam_fmu_phase_ok(b, FLEXBEAM_FMU_IN(FLEXBEAM_FMU_STEPPING), "fmi2Terminate")
        != fmi2OK) {
        return fmi2Error;
    }
    b->phase = FLEXBEAM_FMU_TERMINATED;
    return fmi2OK;
}
