/* fmu3_master.c - a minimal FMI 3.0 master for tests/test_fmu.py: drives one FMU's sources
 * (compiled in, under -fsanitize=address,undefined) through the FMI 3.0 adapter's life cycle
 * and refusals. Exit 0 when every call returned what the standard and the adapter say. */
#include <stdio.h>

#include "fmi3Functions.h"
#include "flexbeam_fmu_model.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    (void)env;
    printf("[%d %s] %s\n", (int)status, category, message);
}

#define EXPECT(cond) do { if (!(cond)) { printf("FAILED: %s (line %d)\n", #cond, __LINE__); \
                                         return 1; } } while (0)
#define NEW(token, events) fmi3InstantiateCoSimulation("fmu", token, "", fmi3False, fmi3True, \
                                                       events, fmi3False, NULL, 0, NULL, \
                                                       logger, NULL)

int main(void)
{
    const double dt = 2e-4;
    const fmi3ValueReference time_vr = FLEXBEAM_FMU_REALS + FLEXBEAM_FMU_INTEGERS;
    const fmi3ValueReference bad = time_vr + 1;
    fmi3ValueReference all[FLEXBEAM_FMU_REALS + 1];
    fmi3Float64 values[FLEXBEAM_FMU_REALS + 1], t_last = -1.0;
    fmi3Boolean event = fmi3True, stop = fmi3True, early = fmi3True;
    fmi3Instance c;
    int i, k;
    for (i = 0; i < FLEXBEAM_FMU_REALS; ++i) {
        all[i] = (fmi3ValueReference)i;
    }
    all[FLEXBEAM_FMU_REALS] = time_vr;
    EXPECT(fmi3InstantiateModelExchange("m", FLEXBEAM_FMU_GUID, "", fmi3False, fmi3False, NULL,
                                        logger) == NULL);
    EXPECT(NEW("{not-the-token}", fmi3False) == NULL);
    EXPECT(NEW(FLEXBEAM_FMU_GUID, fmi3True) == NULL);                 /* no event mode */
    c = NEW(FLEXBEAM_FMU_GUID, fmi3False);
    EXPECT(c != NULL);
    EXPECT(fmi3DoStep(c, 0.0, dt, fmi3True, &event, &stop, &early, &t_last) == fmi3Error);
    EXPECT(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3OK);
#ifdef FLEXBEAM_FMU_VR_TARGET                                        /* the controller */
    values[0] = 0.4;
    all[0] = FLEXBEAM_FMU_VR_TARGET;
    EXPECT(fmi3SetFloat64(c, all, 1, values, 1) == fmi3OK);
    all[0] = 0;
    EXPECT(fmi3SetFloat64(c, &all[FLEXBEAM_FMU_VR_U], 1, values, 1) == fmi3Error);
#else                                                                /* the plant */
    values[0] = 0.1;
    all[0] = FLEXBEAM_FMU_VR_START_POSITION;
    EXPECT(fmi3SetFloat64(c, all, 1, values, 1) == fmi3OK);
    all[0] = 0;
#endif
    EXPECT(fmi3ExitInitializationMode(c) == fmi3OK);
    EXPECT(fmi3GetFloat64(c, &bad, 1, values, 1) == fmi3Error);
    EXPECT(fmi3GetFloat64(c, all, 2, values, 1) == fmi3Error);       /* nValues */
    EXPECT(fmi3SetInt32(c, all, 1, NULL, 1) == fmi3Error);
    EXPECT(fmi3GetBoolean(c, all, 1, NULL, 1) == fmi3Error);
    EXPECT(fmi3GetBoolean(c, all, 0, NULL, 0) == fmi3OK);
    EXPECT(fmi3EnterEventMode(c) == fmi3Error);
    for (k = 0; k < 3000; ++k) {
#ifdef FLEXBEAM_FMU_VR_TARGET
        fmi3ValueReference in[2] = {FLEXBEAM_FMU_VR_BASE_POSITION, FLEXBEAM_FMU_VR_TIP_DEFLECTION};
        fmi3ValueReference ints[FLEXBEAM_FMU_INTEGERS];
        fmi3Int32 iv[FLEXBEAM_FMU_INTEGERS];
        fmi3Float64 y[2];
        for (i = 0; i < FLEXBEAM_FMU_INTEGERS; ++i) {
            ints[i] = (fmi3ValueReference)(FLEXBEAM_FMU_REALS + i);
        }
        y[0] = 1e-6 * k;
        y[1] = 0.0;
        EXPECT(fmi3SetFloat64(c, in, 2, y, 2) == fmi3OK);
        EXPECT(fmi3GetInt32(c, ints, FLEXBEAM_FMU_INTEGERS, iv, FLEXBEAM_FMU_INTEGERS) == fmi3OK);
        EXPECT(fmi3GetInt32(c, all, 1, iv, 1) == fmi3Error);          /* a Float64 */
#else
        fmi3ValueReference in = FLEXBEAM_FMU_VR_U;
        fmi3Float64 u = k < 1500 ? 2.0 : -20.0;                       /* saturates */
        EXPECT(fmi3SetFloat64(c, &in, 1, &u, 1) == fmi3OK);
#endif
        EXPECT(fmi3GetFloat64(c, all, FLEXBEAM_FMU_REALS + 1, values, FLEXBEAM_FMU_REALS + 1)
               == fmi3OK);
        EXPECT(values[FLEXBEAM_FMU_REALS] == k * dt || k == 0);      /* time */
        EXPECT(fmi3DoStep(c, k * dt, dt, fmi3True, &event, &stop, &early, &t_last) == fmi3OK);
        EXPECT(!event && !stop && !early && t_last > k * dt);
    }
    EXPECT(fmi3DoStep(c, 2999 * dt, dt, fmi3True, &event, &stop, &early, &t_last)
           == fmi3Error);                                            /* not the current time */
#ifdef FLEXBEAM_FMU_VR_TARGET
    EXPECT(fmi3DoStep(c, 3000 * dt, 2 * dt, fmi3True, &event, &stop, &early, &t_last)
           == fmi3Error);                                            /* the inner rate only */
#else
    EXPECT(fmi3DoStep(c, 3000 * dt, 2 * dt, fmi3True, &event, &stop, &early, &t_last)
           == fmi3OK);                                               /* whole multiples */
#endif
    EXPECT(fmi3GetFMUState(c, NULL) == fmi3Error);
    EXPECT(fmi3Terminate(c) == fmi3OK);
    EXPECT(fmi3Reset(c) == fmi3OK);
    EXPECT(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) == fmi3OK);
    fmi3FreeInstance(c);
    printf("OK\n");
    return 0;
}
