/* The FMI 3.0 co-simulation layer of every standalone mwip-fmi FMU (one per FMI version, shared
 * by every model; the model is the generated model file linked beside it).  The functions these
 * FMUs do not provide are in fmi3_stubs.c, generated from the standard's header at build time. */
#include <math.h>
#include "fmi3Functions.h"
#include "mw_instance.h"
#include "mw_directional.h"

#define IN ((mw_instance *)c)

typedef struct {
    mw_instance base; /* first: the instance is an mw_instance */
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
} fmi3_instance;

static void mw_log3(void *env, const char *instance, int status, const char *category, const char *message) {
    fmi3_instance *in = (fmi3_instance *)env;
    char text[MW_MSG + 400];
    (void)instance;
    snprintf(text, sizeof text, "%s", message);
    if (in && in->log) in->log(in->env, (fmi3Status)status, category, text);
}

fmi3Status mw_fmi3_unsupported(fmi3Instance c, const char *what) {
    if (!mw_live(c)) return fmi3Error;
    return (fmi3Status)mw_say(IN, MW_ERROR, "%s is not supported by this FMU", what);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

/* a new instance (the model exchange one: ``me``) */
static fmi3Instance mw_instantiate3(fmi3String name, fmi3String token, fmi3Boolean logging, fmi3InstanceEnvironment env,
                                    fmi3LogMessageCallback log, int me) {
    fmi3_instance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.log = log;
    tmp.env = env;
    mw_instance *base = mw_new(name, token, &tmp, mw_log3, logging);
    if (!base) return NULL;
    fmi3_instance *in = (fmi3_instance *)realloc(base, sizeof *in);
    if (!in) {
        free(base);
        return NULL;
    }
    in->log = log;
    in->env = env;
    in->base.env = in;
    in->base.me = me;
    if (!mw_live_add(in)) {
        free(in);
        return NULL;
    }
    return in;
}

#ifndef MW_ME /* fmi3me.c (the Model Exchange layer) includes this file with MW_ME and defines it */
fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
                                          fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback log) {
    (void)name, (void)token, (void)resources, (void)visible, (void)logging;
    if (log) log(env, fmi3Error, "logStatusError", "this FMU supports co-simulation only");
    return NULL;
}
#endif

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean event_mode, fmi3Boolean early_return,
                                         const fmi3ValueReference required[], size_t n_required,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback update) {
    (void)resources, (void)visible, (void)event_mode, (void)early_return, (void)required, (void)n_required,
        (void)update;
#ifdef MW_ME
    (void)name, (void)token, (void)logging;
    if (log) log(env, fmi3Error, "logStatusError", "this FMU supports model exchange only (its co-simulation twin "
                 "has the same variables)");
    return NULL;
#else
    return mw_instantiate3(name, token, logging, env, log, 0);
#endif
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                               fmi3Boolean visible, fmi3Boolean logging, fmi3InstanceEnvironment env,
                                               fmi3LogMessageCallback log, fmi3ClockUpdateCallback clock,
                                               fmi3LockPreemptionCallback lock, fmi3UnlockPreemptionCallback unlock) {
    (void)name, (void)token, (void)resources, (void)visible, (void)logging, (void)clock, (void)lock, (void)unlock;
#ifdef MW_ME
    if (log) log(env, fmi3Error, "logStatusError", "this FMU supports model exchange only");
#else
    if (log) log(env, fmi3Error, "logStatusError", "this FMU supports co-simulation only");
#endif
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) {
    if (mw_live_remove(c)) free(c); /* a handle that is not live (freed already, foreign) is ignored */
}

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String categories[]) {
    if (!mw_live(c)) return fmi3Error;
    return (fmi3Status)mw_set_logging(IN, on, n, categories, "fmi3SetDebugLogging");
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolerance_defined, fmi3Float64 tolerance,
                                       fmi3Float64 start, fmi3Boolean stop_defined, fmi3Float64 stop) {
    (void)tolerance_defined, (void)tolerance, (void)stop_defined, (void)stop;
    if (!mw_live(c)) return fmi3Error;
    if (IN->s.phase != MW_INSTANTIATED)
        return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3EnterInitializationMode: only once, after instantiation");
    if (!isfinite(start))
        return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3EnterInitializationMode: start time %g is not finite", start);
    IN->s.start_time = start;
    IN->s.stale = 1; /* the Initialization Mode outputs follow the start time */
    IN->s.time = start;
    IN->s.phase = MW_INIT_MODE;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    if (!mw_live(c)) return fmi3Error;
    if (IN->s.phase != MW_INIT_MODE)
        return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3ExitInitializationMode: not in initialization mode");
    return (fmi3Status)mw_exit_init(IN);
}

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    if (!mw_live(c)) return fmi3Error;
    return IN->s.phase == MW_STEP_MODE ? fmi3OK
                                       : (fmi3Status)mw_say(IN, MW_ERROR, "fmi3EnterStepMode: not initialized");
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    if (!mw_live(c)) return fmi3Error;
    if (!MW_RUNNING(IN->s.phase)) return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3Terminate: not initialized");
    IN->s.phase = MW_TERMINATED;
    IN->s.valid = 0;
    snprintf(IN->s.invalid, MW_MSG, "the instance was terminated (fmi3Terminate)");
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance c) {
    if (!mw_live(c)) return fmi3Error;
    IN->s.start_time = 0.0;
    mw_reset(&IN->s);
    IN->s.phase = MW_INSTANTIATED;
    return fmi3OK;
}

static int n_values(fmi3Instance c, size_t nvr, size_t nv, const char *fn) {
    if (nvr != nv) return mw_say(IN, MW_ERROR, "%s: %zu value references but %zu values (scalars only)", fn, nvr, nv);
    return MW_OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 v[], size_t nv) {
    if (!mw_live(c)) return fmi3Error;
    if (n_values(c, nvr, nv, "fmi3GetFloat64") != MW_OK) return fmi3Error;
    return (fmi3Status)mw_get(IN, vr, nvr, v, MW_REAL, "fmi3GetFloat64");
}

fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 v[], size_t nv) {
    if (!mw_live(c) || n_values(c, nvr, nv, "fmi3GetInt32") != MW_OK) return fmi3Error;
    return (fmi3Status)mw_get_ints(IN, vr, nvr, v, MW_INTEGER, "fmi3GetInt32");
}

fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean v[], size_t nv) {
    if (!mw_live(c)) return fmi3Error;
    if (n_values(c, nvr, nv, "fmi3GetBoolean") != MW_OK) return fmi3Error;
    if (nvr > 0 && (!vr || !v)) return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3GetBoolean: NULL array");
    for (size_t i = 0; i < nvr; i++) {
        double x;
        int st = mw_get(IN, &vr[i], 1, &x, MW_BOOLEAN, "fmi3GetBoolean");
        if (st != MW_OK) return (fmi3Status)st;
        v[i] = x != 0.0;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 v[],
                          size_t nv) {
    if (!mw_live(c)) return fmi3Error;
    if (n_values(c, nvr, nv, "fmi3SetFloat64") != MW_OK) return fmi3Error;
    return (fmi3Status)mw_set(IN, vr, nvr, v, MW_REAL, "fmi3SetFloat64");
}

fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 v[], size_t nv) {
    if (!mw_live(c) || n_values(c, nvr, nv, "fmi3SetInt32") != MW_OK) return fmi3Error;
    return (fmi3Status)mw_set_ints(IN, vr, nvr, v, MW_INTEGER, "fmi3SetInt32");
}

fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Boolean v[],
                          size_t nv) {
    if (!mw_live(c)) return fmi3Error;
    if (n_values(c, nvr, nv, "fmi3SetBoolean") != MW_OK) return fmi3Error;
    if (nvr > 0 && (!vr || !v)) return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3SetBoolean: NULL array");
    int worst = MW_OK;
    for (size_t i = 0; i < nvr; i++) {
        int st = mw_set1(IN, vr[i], v[i] ? 1.0 : 0.0, MW_BOOLEAN, "fmi3SetBoolean");
        if (st == MW_ERROR) return fmi3Error;
        if (st > worst) worst = st;
    }
    return (fmi3Status)worst;
}

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    return (fmi3Status)mw_get_state(IN, state, "fmi3GetFMUState");
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
    return (fmi3Status)mw_set_state(IN, state, "fmi3SetFMUState");
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    if (!mw_live(c)) return fmi3Error;
    if (!state) return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3FreeFMUState: NULL state pointer");
    free(*state);
    *state = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t *size) {
    if (!mw_live(c)) return fmi3Error;
    if (!state || !size) return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3SerializedFMUStateSize: NULL argument");
    *size = MW_SERIAL_SIZE;
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte data[], size_t size) {
    return (fmi3Status)mw_serialize(IN, state, (unsigned char *)data, size, "fmi3SerializeFMUState");
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte data[], size_t size, fmi3FMUState *state) {
    return (fmi3Status)mw_deserialize(IN, (const unsigned char *)data, size, state, "fmi3DeserializeFMUState");
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_prior, fmi3Boolean *event_needed,
                      fmi3Boolean *terminate, fmi3Boolean *early_return, fmi3Float64 *last_time) {
    (void)no_prior;
    if (!mw_live(c)) return fmi3Error;
    if (!event_needed || !terminate || !early_return || !last_time)
        return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3DoStep: NULL output argument");
    int finished = mw_finished(&IN->s);
    int st = mw_do_step(IN, t, h, "fmi3DoStep", MW_WARNING);
    *event_needed = fmi3False;
    *early_return = fmi3False;
    *terminate = mw_finished(&IN->s) ? fmi3True : fmi3False; /* after a fall: no further step */
    *last_time = IN->s.time;
    /* the step in which the body fell was taken and ends the run: fmi3OK with terminateSimulation
     * (FMI 3.0 section 4.2.1), its outputs those of lastSuccessfulTime, as the pythonfmu FMUs;
     * a step after the fall stays fmi3Discard */
    if (st == MW_DISCARD && !finished && *terminate) st = MW_OK;
    return (fmi3Status)st;
}

/* sensitivity = d unknowns / d knowns * seed, scalars only (mw_directional.h checks every
 * reference and size) */
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nu,
                                        const fmi3ValueReference knowns[], size_t nk, const fmi3Float64 seed[],
                                        size_t n_seed, fmi3Float64 sensitivity[], size_t n_sensitivity) {
    if (!mw_live(c)) return fmi3Error;
    if (n_seed != nk || n_sensitivity != nu)
        return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3GetDirectionalDerivative: %zu knowns but %zu seeds, %zu unknowns "
                                  "but %zu sensitivities (scalars only: one each)", nk, n_seed, nu, n_sensitivity);
    return (fmi3Status)mw_get_directional(IN, unknowns, nu, knowns, nk, seed, sensitivity,
                                          "fmi3GetDirectionalDerivative");
}
