/* fmi2GetDirectionalDerivative and fmi3GetDirectionalDerivative, shared by the FMI layers: every
 * count, pointer, value reference and seed checked (an Error that names it, never a read out of
 * bounds), then the model's mw_directional (mw_plant.h: the forward mode generated from the
 * trace).  Bounded work: at most MW_MAX_COUNT unknowns and knowns per call. */
#ifndef MW_DIRECTIONAL_H
#define MW_DIRECTIONAL_H

#include <math.h>
#include "mw_instance.h"

/* MW_OK if every reference of refs[n] is a Real variable of this FMU */
static int mw_real_refs(mw_instance *in, const unsigned *refs, size_t n, const char *what, const char *fn) {
    for (size_t i = 0; i < n; i++) {
        if (refs[i] >= (unsigned)MW_NVARS)
            return mw_say(in, MW_ERROR, "%s: %s %zu: unknown value reference %u (this FMU has 0 .. %d)", fn, what, i,
                          refs[i], MW_NVARS - 1);
        if (MW_VARS[refs[i]].type != MW_REAL)
            return mw_say(in, MW_ERROR, "%s: %s %zu: value reference %u (%s) is not a Real/Float64 variable", fn, what,
                          i, refs[i], MW_VARS[refs[i]].name);
    }
    return MW_OK;
}

static int mw_get_directional(mw_instance *in, const unsigned *unknown, size_t nu, const unsigned *known, size_t nk,
                              const double *seed, double *out, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (nu > MW_MAX_COUNT || nk > MW_MAX_COUNT)
        return mw_say(in, MW_ERROR, "%s: %zu unknowns and %zu knowns: more than this FMU has (%d variables; at most %d "
                      "per call)", fn, nu, nk, MW_NVARS, MW_MAX_COUNT);
    if ((nu > 0 && (!unknown || !out)) || (nk > 0 && (!known || !seed)))
        return mw_say(in, MW_ERROR, "%s: NULL %s array", fn,
                      nu > 0 && !unknown ? "unknowns" : nu > 0 && !out ? "result" : nk > 0 && !known ? "knowns" : "seed");
    if (mw_real_refs(in, unknown, nu, "unknown", fn) != MW_OK || mw_real_refs(in, known, nk, "known", fn) != MW_OK)
        return MW_ERROR;
    for (size_t j = 0; j < nk; j++)
        if (!isfinite(seed[j]))
            return mw_say(in, MW_ERROR, "%s: seed %zu (of %s) = %g is not finite", fn, j, MW_VARS[known[j]].name,
                          seed[j]);
    int init = in->s.phase == MW_INIT_MODE;
    if (!init && (!MW_RUNNING(in->s.phase) || !in->s.valid)) /* Step Mode; ME: Event and Continuous-Time Mode */
        return mw_say(in, MW_ERROR, "%s: only in Initialization Mode and until termination (%s)", fn,
                      MW_RUNNING(in->s.phase) || in->s.phase == MW_TERMINATED ? in->s.invalid
                      : "not in Initialization Mode yet");
    const mw_state *s = &in->s;
    mw_state trial; /* Initialization Mode: the state as fmiXExitInitializationMode will make it (mw_preview) */
    if (init) {
        memcpy(&trial, &in->s, sizeof trial);
        if (mw_initialize(&trial, in->msg) != MW_OK)
            return mw_say(in, MW_ERROR, "%s: the values set so far do not initialize (%s)", fn, in->msg);
        s = &trial;
    }
    if (mw_directional(s, init, unknown, nu, known, nk, seed, out, in->msg) != MW_OK)
        return mw_say(in, MW_ERROR, "%s: %s", fn, in->msg);
    for (size_t i = 0; i < nu; i++)
        if (!isfinite(out[i]))
            return mw_say(in, MW_ERROR, "%s: the derivative of %s is not finite at this point (%g)", fn,
                          MW_VARS[unknown[i]].name, out[i]);
    return MW_OK;
}

#endif
