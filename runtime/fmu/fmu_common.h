/* fmu_common.h - what the two FMI 2.0 co-simulation wrappers share: the instance's header, its life cycle, logging, the step check. */
#ifndef FLEXBEAM_FMU_COMMON_H
#define FLEXBEAM_FMU_COMMON_H

#include <stddef.h>

#include "fmi2Functions.h"

/**
 * @file fmu_common.h
 * @brief The FMI 2.0 co-simulation wrappers of `flexbeam fmu controller` and `flexbeam fmu
 *        plant` (fmu_controller.c, fmu_plant.c). C99, no global or static mutable state:
 *        each instance is one struct allocated through the master's
 *        fmi2CallbackFunctions.allocateMemory (the FMI way) and freed through its freeMemory.
 *        Each instance struct begins with ::flexbeam_fmu_base, so that the functions that
 *        do not depend on the model (fmu_common.c) work on any instance.
 */

/** Phases of an instance (the FMI 2.0 co-simulation state machine). */
typedef enum {
    FLEXBEAM_FMU_INSTANTIATED = 0,   /**< After fmi2Instantiate (and fmi2Reset). */
    FLEXBEAM_FMU_INITIALIZING = 1,   /**< Between fmi2EnterInitializationMode and Exit. */
    FLEXBEAM_FMU_STEPPING = 2,       /**< After fmi2ExitInitializationMode. */
    FLEXBEAM_FMU_TERMINATED = 3,     /**< After fmi2Terminate. */
    FLEXBEAM_FMU_FAILED = 4          /**< After an fmi2Error: only fmi2FreeInstance helps. */
} flexbeam_fmu_phase;

/** The model-independent head of an instance. */
typedef struct {
    fmi2CallbackFunctions cb;        /**< The master's callbacks (copied). */
    char name[128];                  /**< The instance name (truncated copy). */
    fmi2Boolean logging;             /**< fmi2SetDebugLogging / the loggingOn argument. */
    int phase;                       /**< A ::flexbeam_fmu_phase. */
    double start_time;               /**< fmi2SetupExperiment's startTime (s). */
    long samples;                    /**< Samples done since the start: t = start_time +
                                          samples dt. */
    double dt;                       /**< The model's sample period (s). */
} flexbeam_fmu_base;

/** Log through the master's logger (a printf-like callback: the wrapper does no I/O). */
#define FLEXBEAM_FMU_LOG(b, status, ...) \
    ((b)->cb.logger((b)->cb.componentEnvironment, (b)->name, (status), \
                    (status) == fmi2OK ? "logAll" : ((status) == fmi2Warning ? \
                    "logStatusWarning" : "logStatusError"), __VA_ARGS__))

/**
 * @brief Allocate and zero an instance of `size` bytes (>= sizeof(flexbeam_fmu_base))
 *        through functions->allocateMemory, after checking the arguments of fmi2Instantiate:
 *        a co-simulation instance, the FMU's GUID, the callbacks the wrapper needs.
 * @return The instance, or NULL (the reason logged when a logger is given).
 */
void *flexbeam_fmu_new(size_t size, double dt, fmi2String name, fmi2Type type, fmi2String guid,
                       const char *expected_guid, const fmi2CallbackFunctions *functions,
                       fmi2Boolean logging);

/** @brief Free an instance through the master's freeMemory (NULL is ignored). */
void flexbeam_fmu_delete(fmi2Component c);

/**
 * @brief Check a call is allowed in the instance's phase (`allowed`: a bit mask of
 *        1 << ::flexbeam_fmu_phase); logs and returns fmi2Error otherwise.
 */
fmi2Status flexbeam_fmu_phase_ok(flexbeam_fmu_base *b, int allowed, const char *function);

/**
 * @brief Check fmi2DoStep's arguments against the instance's sample period: the step starts at
 *        the instance's time, and lasts a whole number m >= 1 of samples (m = 1 only, when
 *        `multiples` is 0), each within 1e-9 dt.
 * @param substeps Output: m.
 * @return fmi2OK, or fmi2Error (logged, the instance left as it was).
 */
fmi2Status flexbeam_fmu_check_step(flexbeam_fmu_base *b, fmi2Real t, fmi2Real h, int multiples,
                                   long *substeps);

/** @brief Bit mask of phases for ::flexbeam_fmu_phase_ok. */
#define FLEXBEAM_FMU_IN(p) (1 << (p))
/** The phases in which inputs (and parameters) may be set. */
#define FLEXBEAM_FMU_SETTABLE (FLEXBEAM_FMU_IN(FLEXBEAM_FMU_INSTANTIATED) \
                               | FLEXBEAM_FMU_IN(FLEXBEAM_FMU_INITIALIZING) \
                               | FLEXBEAM_FMU_IN(FLEXBEAM_FMU_STEPPING))
/** The phases in which variables may be read. */
#define FLEXBEAM_FMU_READABLE (FLEXBEAM_FMU_IN(FLEXBEAM_FMU_INITIALIZING) \
                               | FLEXBEAM_FMU_IN(FLEXBEAM_FMU_STEPPING) \
                               | FLEXBEAM_FMU_IN(FLEXBEAM_FMU_TERMINATED))

/** Log an error and put the instance in the failed phase; the expression is fmi2Error. */
#define FLEXBEAM_FMU_FAIL(b, ...) \
    (FLEXBEAM_FMU_LOG(b, fmi2Error, __VA_ARGS__), (b)->phase = FLEXBEAM_FMU_FAILED, fmi2Error)

/** @brief fmi2Reset's common part: time 0, no samples, the instantiated phase. */
void flexbeam_fmu_restart(flexbeam_fmu_base *b);

/**
 * @brief fmi2DoStep's checks: the step mode (::flexbeam_fmu_phase_ok), then
 *        ::flexbeam_fmu_check_step.
 */
fmi2Status flexbeam_fmu_step_ok(flexbeam_fmu_base *b, fmi2Real t, fmi2Real h, int multiples,
                                long *substeps);

/**
 * @brief A getter's checks: a readable phase, and every value reference below `count` (the
 *        variables of type `kind`, "Real" or "Integer"); logs and returns fmi2Error otherwise.
 */
fmi2Status flexbeam_fmu_get_ok(flexbeam_fmu_base *b, const char *function, const char *kind,
                               const fmi2ValueReference vr[], size_t nvr, int count);

/**
 * @brief A setter that has nothing to set: fmi2OK for nvr = 0, else fmi2Error with `message`
 *        logged (c may be NULL).
 */
fmi2Status flexbeam_fmu_refuse_set(fmi2Component c, size_t nvr, const char *message);

#endif /* FLEXBEAM_FMU_COMMON_H */
