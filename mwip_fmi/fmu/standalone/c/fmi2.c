/* The FMI 2.0 co-simulation layer of every standalone mwip-fmi FMU (one per FMI version, shared
 * by every model; the model is the generated model file linked beside it). */
#include <math.h>
#include "fmi2Functions.h"
#include "mw_instance.h"
#include "mw_directional.h"

#ifndef MW_ME /* fmi2me.c (the Model Exchange layer) includes this file with MW_ME 1 */
#define MW_ME 0
#endif

#define IN ((mw_instance *)c)

static void mw_log2(void *env, const char *instance, int status, const char *category, const char *message);

typedef struct {
    mw_instance base; /* first: the instance is an mw_instance */
    fmi2CallbackFunctions cb;
} fmi2_instance;

/* The message is the format, with every '%' doubled: a printf-style host prints it as is, and a
 * host that cannot take C varargs (fmpy, any ctypes or cffi logger) gets the whole message
 * instead of "%s". */
static void mw_log2(void *env, const char *instance, int status, const char *category, const char *message) {
    fmi2_instance *in = (fmi2_instance *)env;
    char esc[2 * MW_MSG + 1];
    size_t j = 0;
    if (!in || !in->cb.logger) return;
    for (size_t i = 0; message[i] && j + 2 < sizeof esc; i++) {
        esc[j++] = message[i];
        if (message[i] == '%') esc[j++] = '%';
    }
    esc[j] = 0;
    in->cb.logger(in->cb.componentEnvironment, instance, (fmi2Status)status, category, esc);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)resources;
    (void)visible;
    if (!functions || !functions->logger) return NULL; /* FMI 2.0: the logger is mandatory */
    if (type != (MW_ME ? fmi2ModelExchange : fmi2CoSimulation)) {
        functions->logger(functions->componentEnvironment, name ? name : "?", fmi2Error, "logStatusError",
                          MW_ME ? "this FMU supports model exchange only (its co-simulation twin has the same "
                                  "variables)" : "this FMU supports co-simulation only");
        return NULL;
    }
    fmi2_instance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.cb = *functions;
    mw_instance *base = mw_new(name, guid, &tmp, mw_log2, loggingOn);
    if (!base) return NULL;
    fmi2_instance *in = (fmi2_instance *)realloc(base, sizeof *in);
    if (!in) {
        free(base);
        return NULL;
    }
    in->cb = *functions;
    in->base.env = in;
    in->base.me = MW_ME;
    if (!mw_live_add(in)) {
        free(in);
        return NULL;
    }
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    if (mw_live_remove(c)) free(c); /* a handle that is not live (freed already, foreign) is ignored */
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    if (!mw_live(c)) return fmi2Error;
    return (fmi2Status)mw_set_logging(IN, on, n, categories, "fmi2SetDebugLogging");
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)tolerance_defined, (void)tolerance, (void)stop_defined, (void)stop;
    if (!mw_live(c)) return fmi2Error;
    if (IN->s.phase != MW_INSTANTIATED)
        return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2SetupExperiment: only before fmi2EnterInitializationMode");
    if (!isfinite(start)) return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2SetupExperiment: start time %g is not finite",
                                                    start);
    IN->s.start_time = start;
    IN->s.stale = 1; /* the Initialization Mode outputs follow the start time */
    IN->s.time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    if (!mw_live(c)) return fmi2Error;
    if (IN->s.phase != MW_INSTANTIATED)
        return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2EnterInitializationMode: only once, after fmi2Instantiate");
    IN->s.phase = MW_INIT_MODE;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    if (!mw_live(c)) return fmi2Error;
    if (IN->s.phase != MW_INIT_MODE)
        return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2ExitInitializationMode: not in initialization mode");
    return (fmi2Status)mw_exit_init(IN);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    if (!mw_live(c)) return fmi2Error;
    if (!MW_RUNNING(IN->s.phase)) return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2Terminate: not initialized");
    IN->s.phase = MW_TERMINATED;
    IN->s.valid = 0;
    snprintf(IN->s.invalid, MW_MSG, "the instance was terminated (fmi2Terminate)");
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    if (!mw_live(c)) return fmi2Error;
    IN->s.start_time = 0.0;
    mw_reset(&IN->s);
    IN->s.phase = MW_INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    return (fmi2Status)mw_get(IN, vr, n, value, MW_REAL, "fmi2GetReal");
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    return (fmi2Status)mw_get_ints(IN, vr, n, value, MW_INTEGER, "fmi2GetInteger");
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    return (fmi2Status)mw_get_ints(IN, vr, n, value, MW_BOOLEAN, "fmi2GetBoolean");
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    (void)vr, (void)value;
    if (!mw_live(c)) return fmi2Error;
    return n == 0 ? fmi2OK : (fmi2Status)mw_say(IN, MW_ERROR, "fmi2GetString: this FMU has no String variables");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    return (fmi2Status)mw_set(IN, vr, n, value, MW_REAL, "fmi2SetReal");
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    return (fmi2Status)mw_set_ints(IN, vr, n, value, MW_INTEGER, "fmi2SetInteger");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    return (fmi2Status)mw_set_ints(IN, vr, n, value, MW_BOOLEAN, "fmi2SetBoolean");
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    (void)vr, (void)value;
    if (!mw_live(c)) return fmi2Error;
    return n == 0 ? fmi2OK : (fmi2Status)mw_say(IN, MW_ERROR, "fmi2SetString: this FMU has no String variables");
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    return (fmi2Status)mw_get_state(IN, state, "fmi2GetFMUstate");
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    return (fmi2Status)mw_set_state(IN, state, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    if (!mw_live(c)) return fmi2Error;
    if (!state) return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2FreeFMUstate: NULL state pointer");
    free(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    if (!mw_live(c)) return fmi2Error;
    if (!state || !size) return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2SerializedFMUstateSize: NULL argument");
    *size = MW_SERIAL_SIZE;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte data[], size_t size) {
    return (fmi2Status)mw_serialize(IN, state, (unsigned char *)data, size, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size, fmi2FMUstate *state) {
    return (fmi2Status)mw_deserialize(IN, (const unsigned char *)data, size, state, "fmi2DeSerializeFMUstate");
}

/* dz = d unknowns / d knowns * dv (mw_directional.h checks every reference and size) */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference unknown[], size_t nu,
                                        const fmi2ValueReference known[], size_t nk, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    return (fmi2Status)mw_get_directional(IN, unknown, nu, known, nk, dv, dz, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    if (!mw_live(c)) return fmi2Error;
    return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2SetRealInputDerivatives: canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    if (!mw_live(c)) return fmi2Error;
    return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    (void)no_prior;
    if (!mw_live(c)) return fmi2Error;
    return (fmi2Status)mw_do_step(IN, t, h, "fmi2DoStep", MW_DISCARD);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    if (!mw_live(c)) return fmi2Error;
    return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2CancelStep: steps are never asynchronous here");
}

static fmi2Status no_status(fmi2Component c, const char *fn) {
    if (!mw_live(c)) return fmi2Error;
    return (fmi2Status)mw_say(IN, MW_ERROR, "%s: no asynchronous step status (fmi2DoStep returns at once)", fn);
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)k, (void)v;
    return no_status(c, "fmi2GetStatus");
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    (void)k;
    if (mw_live(c) && k == fmi2LastSuccessfulTime && v) {
        *v = IN->s.time;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)k, (void)v;
    return no_status(c, "fmi2GetIntegerStatus");
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    if (mw_live(c) && k == fmi2Terminated && v) { /* after a fall: the plant can take no further step */
        *v = mw_finished(&IN->s) ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetBooleanStatus");
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)k, (void)v;
    return no_status(c, "fmi2GetStringStatus");
}
