/* What the FMI 2.0 and 3.0 Model Exchange layers share (included by fmi2me.c and fmi3me.c after
 * the co-simulation layer they extend, so that the live instances are the same). */
#ifndef MW_ME_INSTANCE_H
#define MW_ME_INSTANCE_H

#include <math.h>
#include "mw_instance.h"
#include "mw_me.h"

/* MW_OK if the instance is live, a model exchange one, initialized and in one of ``phases``
 * (a bit per phase), and ``n`` values (of ``want``) go through a non-NULL ``p`` */
static int mw_me_args(mw_instance *in, unsigned phases, const void *p, size_t n, size_t want, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (!in->me) return mw_say(in, MW_ERROR, "%s: not a model exchange instance", fn);
    if (!(phases & (1u << in->s.phase)))
        return mw_say(in, MW_ERROR, "%s: not allowed %s", fn,
                      in->s.phase == MW_TERMINATED ? "after the instance was terminated"
                      : in->s.phase == MW_EVENT_MODE ? "in Event Mode"
                      : in->s.phase == MW_CT_MODE ? "in Continuous-Time Mode" : "before initialization");
    if (MW_RUNNING(in->s.phase) && !in->s.valid) return mw_say(in, MW_ERROR, "%s: %s", fn, in->s.invalid);
    if (n != want) return mw_say(in, MW_ERROR, "%s: %zu values, this FMU has %zu", fn, n, want);
    if (want > 0 && !p) return mw_say(in, MW_ERROR, "%s: NULL array", fn);
    return MW_OK;
}

#define MW_PH(p) (1u << (p))
#define MW_ME_RUN (MW_PH(MW_EVENT_MODE) | MW_PH(MW_CT_MODE))

static int mw_me_time(mw_instance *in, double t, const char *fn) {
    if (mw_me_args(in, MW_ME_RUN, &t, 1, 1, fn) != MW_OK) return MW_ERROR;
    if (mw_me_set_time(&in->s, t, in->msg) != MW_OK) return mw_say(in, MW_DISCARD, "%s: %s", in->name, in->msg);
    return MW_OK;
}

static int mw_me_states_in(mw_instance *in, const double *x, size_t n, const char *fn) {
    if (mw_me_args(in, MW_ME_RUN, x, n, (size_t)MW_NX, fn) != MW_OK) return MW_ERROR;
    if (mw_me_set_states(&in->s, x, in->msg) != MW_OK)
        return mw_say(in, MW_DISCARD, "%s: %s: %s; the states are kept", in->name, fn, in->msg);
    return MW_OK;
}

/* what = 0: the states, 1: their nominals (in any phase), 2: the derivatives, 3: the event indicators */
static int mw_me_read(mw_instance *in, double *x, size_t n, int what, const char *fn) {
    size_t want = what == 3 ? (size_t)MW_NZ : (size_t)MW_NX;
    unsigned phases = what == 1 ? ~0u : MW_ME_RUN | MW_PH(MW_INIT_MODE);
    if (mw_me_args(in, phases, x, n, want, fn) != MW_OK) return MW_ERROR;
    if (what == 1) {
        mw_me_nominals(x);
        return MW_OK;
    }
    if (in->s.phase == MW_INIT_MODE) { /* the values initialization will give (as mw_preview) */
        mw_state trial;
        char msg[MW_MSG];
        memcpy(&trial, &in->s, sizeof trial);
        if (mw_initialize(&trial, msg) != MW_OK)
            return mw_say(in, MW_ERROR, "%s: %s: not computable in Initialization Mode (%s)", in->name, fn, msg);
        trial.valid = 1, trial.phase = MW_EVENT_MODE;
        if (what == 0) mw_me_get_states(&trial, x);
        else if (what == 3) mw_me_indicators(&trial, x);
        else if (mw_me_derivatives(&trial, x, msg) != MW_OK)
            return mw_say(in, MW_ERROR, "%s: %s: not computable in Initialization Mode (%s)", in->name, fn, msg);
        return MW_OK;
    }
    if (what == 0) mw_me_get_states(&in->s, x);
    else if (what == 3) mw_me_indicators(&in->s, x);
    else if (mw_me_derivatives(&in->s, x, in->msg) != MW_OK)
        return mw_say(in, MW_DISCARD, "%s: %s at t = %.9g s: %s", in->name, fn, in->s.time, in->msg);
    return MW_OK;
}

/* the event at the instance's time (Event Mode) */
static int mw_me_event(mw_instance *in, mw_event *e, const char *fn) {
    if (mw_me_args(in, MW_PH(MW_EVENT_MODE), e, 1, 1, fn) != MW_OK) return MW_ERROR;
    int st = mw_me_update(&in->s, e, in->msg);
    if (st == MW_WARNING) mw_say(in, MW_WARNING, "%s at t = %.9g s: %s", in->name, in->s.time, in->msg);
    if (st == MW_ERROR) {
        in->s.valid = 0;
        snprintf(in->s.invalid, MW_MSG, "the event at t = %.9g s failed: %s", in->s.time, in->msg);
        return mw_say(in, MW_ERROR, "%s: %s", in->name, in->s.invalid);
    }
    return MW_OK;
}

static int mw_me_mode(mw_instance *in, int from, int to, const char *fn) {
    if (mw_me_args(in, MW_PH(from) | MW_PH(to), fn, 0, 0, fn) != MW_OK) return MW_ERROR;
    in->s.phase = to;
    return MW_OK;
}

#endif
