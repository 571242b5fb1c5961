/* The FMI 3.0 model exchange layer of a standalone mwip-fmi FMU: the co-simulation layer fmi3.c
 * (instances, values, FMU states; its doStep refuses a model exchange instance) and the model
 * exchange functions over the model file's mw_me.h.  Compiled in place of fmi3.c. */
#define MW_ME 1
#include "fmi3.c"
#include "mw_me_instance.h"

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
                                          fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback log) {
    (void)resources, (void)visible;
    return mw_instantiate3(name, token, logging, env, log, 1);
}

fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    return (fmi3Status)mw_me_mode(IN, MW_CT_MODE, MW_EVENT_MODE, "fmi3EnterEventMode");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *needed, fmi3Boolean *terminate,
                                    fmi3Boolean *nominals_changed, fmi3Boolean *values_changed,
                                    fmi3Boolean *next_defined, fmi3Float64 *next) {
    mw_event e;
    if (!needed || !terminate || !nominals_changed || !values_changed || !next_defined || !next)
        return mw_live(c) ? (fmi3Status)mw_say(IN, MW_ERROR, "fmi3UpdateDiscreteStates: NULL output argument")
                          : fmi3Error;
    int st = mw_me_event(IN, &e, "fmi3UpdateDiscreteStates");
    if (st != MW_OK) return (fmi3Status)st;
    *needed = fmi3False;
    *terminate = e.terminate ? fmi3True : fmi3False;
    *nominals_changed = fmi3False;
    *values_changed = e.states_changed ? fmi3True : fmi3False;
    *next_defined = e.next_defined ? fmi3True : fmi3False;
    *next = e.next;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    return (fmi3Status)mw_me_mode(IN, MW_EVENT_MODE, MW_CT_MODE, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean no_set_prior, fmi3Boolean *enter_event,
                                       fmi3Boolean *terminate) {
    (void)no_set_prior;
    if (mw_me_args(IN, MW_PH(MW_CT_MODE), enter_event, 1, 1, "fmi3CompletedIntegratorStep") != MW_OK) return fmi3Error;
    if (!terminate) return (fmi3Status)mw_say(IN, MW_ERROR, "fmi3CompletedIntegratorStep: NULL terminateSimulation");
    *enter_event = fmi3False; /* no step events: the fall is a state event, the samples time events */
    *terminate = mw_finished(&IN->s) ? fmi3True : fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) { return (fmi3Status)mw_me_time(IN, t, "fmi3SetTime"); }

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) {
    return (fmi3Status)mw_me_states_in(IN, x, nx, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx) {
    return (fmi3Status)mw_me_read(IN, dx, nx, 2, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t nz) {
    return (fmi3Status)mw_me_read(IN, z, nz, 3, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    return (fmi3Status)mw_me_read(IN, x, nx, 0, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    return (fmi3Status)mw_me_read(IN, x, nx, 1, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    if (mw_me_args(IN, ~0u, n, 1, 1, "fmi3GetNumberOfEventIndicators") != MW_OK) return fmi3Error;
    *n = (size_t)MW_NZ;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    if (mw_me_args(IN, ~0u, n, 1, 1, "fmi3GetNumberOfContinuousStates") != MW_OK) return fmi3Error;
    *n = (size_t)MW_NX;
    return fmi3OK;
}
