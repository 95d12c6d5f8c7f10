/* fmu_master.c - a minimal FMI 2.0 master for tests/test_fmu.py: drives one FMU's sources
 * (compiled in, under -fsanitize=address,undefined) through its life cycle and its refusals.
 * Exit 0 when every call returned what the FMI standard and the wrapper's documentation say. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"
#include "flexbeam_fmu_model.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    (void)env;
    va_start(args, message);
    printf("[%s %d %s] ", name, (int)status, category);
    vprintf(message, args);
    printf("\n");
    va_end(args);
}

#define EXPECT(cond) do { if (!(cond)) { printf("FAILED: %s (line %d)\n", #cond, __LINE__); \
                                         return 1; } } while (0)

int main(void)
{
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2CallbackFunctions no_memory = {logger, NULL, free, NULL, NULL};
    const double dt = 2e-4;
    fmi2ValueReference all[FLEXBEAM_FMU_REALS], bad = FLEXBEAM_FMU_REALS + 7;
    fmi2Real values[FLEXBEAM_FMU_REALS];
    fmi2Component c;
    int i, k;
    for (i = 0; i < FLEXBEAM_FMU_REALS; ++i) {
        all[i] = (fmi2ValueReference)i;
    }
    EXPECT(fmi2Instantiate("g", fmi2CoSimulation, "{not-the-guid}", "", &cb, 0, 0) == NULL);
    EXPECT(fmi2Instantiate("t", fmi2ModelExchange, FLEXBEAM_FMU_GUID, "", &cb, 0, 0) == NULL);
    EXPECT(fmi2Instantiate("m", fmi2CoSimulation, FLEXBEAM_FMU_GUID, "", &no_memory, 0, 0)
           == NULL);
    c = fmi2Instantiate("fmu", fmi2CoSimulation, FLEXBEAM_FMU_GUID, "", &cb, 0, 1);
    EXPECT(c != NULL);
    EXPECT(fmi2DoStep(c, 0.0, dt, fmi2True) == fmi2Error);         /* before initialization */
    EXPECT(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK);
    EXPECT(fmi2EnterInitializationMode(c) == fmi2OK);
#ifdef FLEXBEAM_FMU_VR_TARGET                                        /* the controller */
    values[0] = 0.4;
    all[0] = FLEXBEAM_FMU_VR_TARGET;
    EXPECT(fmi2SetReal(c, all, 1, values) == fmi2OK);
    all[0] = 0;
    values[0] = 1.0;
    EXPECT(fmi2SetReal(c, &all[FLEXBEAM_FMU_VR_U], 1, values) == fmi2Error);  /* an output */
#else                                                                /* the plant */
    values[0] = 0.1;
    all[0] = FLEXBEAM_FMU_VR_START_POSITION;
    EXPECT(fmi2SetReal(c, all, 1, values) == fmi2OK);
    all[0] = 0;
#endif
    EXPECT(fmi2ExitInitializationMode(c) == fmi2OK);
    EXPECT(fmi2GetReal(c, &bad, 1, values) == fmi2Error);
    for (k = 0; k < 3000; ++k) {
#ifdef FLEXBEAM_FMU_VR_TARGET
        fmi2ValueReference in[2] = {FLEXBEAM_FMU_VR_BASE_POSITION, FLEXBEAM_FMU_VR_TIP_DEFLECTION};
        fmi2Real y[2];
        y[0] = 1e-6 * k;
        y[1] = 0.0;
        EXPECT(fmi2SetReal(c, in, 2, y) == fmi2OK);
#else
        fmi2ValueReference in = FLEXBEAM_FMU_VR_U;
        fmi2Real u = k < 1500 ? 2.0 : -20.0;                         /* saturates */
        EXPECT(fmi2SetReal(c, &in, 1, &u) == fmi2OK);
#endif
        EXPECT(fmi2GetReal(c, all, FLEXBEAM_FMU_REALS, values) == fmi2OK);
        EXPECT(fmi2DoStep(c, k * dt, dt, fmi2True) == fmi2OK);
    }
    EXPECT(fmi2DoStep(c, 2999 * dt, dt, fmi2True) == fmi2Error);    /* not the current time */
#ifdef FLEXBEAM_FMU_VR_TARGET
    EXPECT(fmi2DoStep(c, 3000 * dt, 2 * dt, fmi2True) == fmi2Error); /* the inner rate only */
#else
    EXPECT(fmi2DoStep(c, 3000 * dt, 2 * dt, fmi2True) == fmi2OK);    /* whole multiples */
    EXPECT(fmi2DoStep(c, 3002 * dt, 1.5 * dt, fmi2True) == fmi2Error);
#endif
    EXPECT(fmi2GetFMUstate(c, NULL) == fmi2Error);
    EXPECT(fmi2Terminate(c) == fmi2OK);
    EXPECT(fmi2Reset(c) == fmi2OK);
    EXPECT(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) == fmi2OK);
    fmi2FreeInstance(c);
    printf("OK\n");
    return 0;
}
