/* The FMI 2.0 model exchange layer of a standalone mwip-fmi FMU: the co-simulation layer fmi2.c
 * (instances, values, FMU states; its doStep refuses a model exchange instance) and the model
 * exchange functions over the model file's mw_me.h.  Compiled in place of fmi2.c. */
#define MW_ME 1
#include "fmi2.c"
#include "mw_me_instance.h"

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return (fmi2Status)mw_me_mode(IN, MW_CT_MODE, MW_EVENT_MODE, "fmi2EnterEventMode");
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    mw_event e;
    if (!info) return mw_live(c) ? (fmi2Status)mw_say(IN, MW_ERROR, "fmi2NewDiscreteStates: NULL eventInfo")
                                 : fmi2Error;
    int st = mw_me_event(IN, &e, "fmi2NewDiscreteStates");
    if (st != MW_OK) return (fmi2Status)st;
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = e.terminate ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = e.states_changed ? fmi2True : fmi2False;
    info->nextEventTimeDefined = e.next_defined ? fmi2True : fmi2False;
    info->nextEventTime = e.next;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return (fmi2Status)mw_me_mode(IN, MW_EVENT_MODE, MW_CT_MODE, "fmi2EnterContinuousTimeMode");
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_set_prior, fmi2Boolean *enter_event,
                                       fmi2Boolean *terminate) {
    (void)no_set_prior;
    if (mw_me_args(IN, MW_PH(MW_CT_MODE), enter_event, 1, 1, "fmi2CompletedIntegratorStep") != MW_OK) return fmi2Error;
    if (!terminate) return (fmi2Status)mw_say(IN, MW_ERROR, "fmi2CompletedIntegratorStep: NULL terminateSimulation");
    *enter_event = fmi2False; /* no step events: the fall is a state event, the samples time events */
    *terminate = mw_finished(&IN->s) ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { return (fmi2Status)mw_me_time(IN, t, "fmi2SetTime"); }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    return (fmi2Status)mw_me_states_in(IN, x, nx, "fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    return (fmi2Status)mw_me_read(IN, dx, nx, 2, "fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    return (fmi2Status)mw_me_read(IN, z, nz, 3, "fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return (fmi2Status)mw_me_read(IN, x, nx, 0, "fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return (fmi2Status)mw_me_read(IN, x, nx, 1, "fmi2GetNominalsOfContinuousStates");
}
