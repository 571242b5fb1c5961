/* What the FMI 2.0 and 3.0 layers share: the instance, value access by reference, FMU states
 * (copies of mw_state; serialized with a header and a checksum). */
#ifndef MW_INSTANCE_H
#define MW_INSTANCE_H

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "mw_model.h"

typedef void (*mw_log_fn)(void *env, const char *instance, int status, const char *category, const char *message);

typedef struct {
    mw_state s;
    char name[128];
    void *env;
    mw_log_fn log;
    int logging;
    int me; /* a Model Exchange instance: Event Mode after initialization, no doStep */
    char msg[MW_MSG];
} mw_instance;

/* what mwip_fmi.cosim.binaries.binary_kind reads in the library (kept by "used") */
#ifdef _WIN32
__attribute__((used)) static const char MW_MARKER[] = "mwip-fmi standalone C (needs KERNEL32 and msvcrt only)";
#elif defined(__APPLE__)
__attribute__((used)) static const char MW_MARKER[] = "mwip-fmi standalone C (needs libSystem only)";
#else
__attribute__((used)) static const char MW_MARKER[] = "mwip-fmi standalone C (needs libc and libm only)";
#endif

#define MW_SERIAL_MAGIC "MWIPSTAT"
#define MW_SERIAL_SIZE (8 + 4 + 4 + 8 + sizeof(mw_state) + 8)
#define MW_MAX_COUNT 65536 /* value references or categories of one call (as the native runtime) */

uint64_t mw_hash(const void *data, size_t n, uint64_t h) {
    const unsigned char *p = (const unsigned char *)data;
    if (!h) h = 1469598103934665603ull;
    for (size_t i = 0; i < n; i++) h = (h ^ p[i]) * 1099511628211ull;
    return h;
}

static uint64_t mw_token_hash(void) { return mw_hash(MW_TOKEN, strlen(MW_TOKEN), 0); }

/* The serialized state's checksum is keyed with the FMU's token: a blob whose plain FNV-1a was
 * recomputed after an edit does not pass (the content checks of mw_state_reachable catch the
 * rest: the key is in the FMU, so it guards against accidents, not against its holder). */
static uint64_t mw_keyed_sum(const unsigned char *data, size_t n) {
    static const char salt[] = "mwip-fmi standalone state";
    return mw_hash(data, n, mw_hash(salt, sizeof salt, mw_token_hash()) | 1u);
}

/* The live instances: every FMI function looks its handle up here before it reads through it,
 * so a freed, doubly freed or foreign handle answers Error (or is ignored by FreeInstance)
 * without touching the memory it points to.  A spin lock (GCC builtins, no threads library):
 * hosts create and free instances from several threads. */
static void **mw_live_tab;
static size_t mw_live_n, mw_live_cap;
static char mw_live_busy;

static void mw_live_lock(void) {
    while (__atomic_test_and_set(&mw_live_busy, __ATOMIC_ACQUIRE)) {
    }
}
static void mw_live_unlock(void) { __atomic_clear(&mw_live_busy, __ATOMIC_RELEASE); }

static int mw_live_add(void *c) {
    int ok = 1;
    mw_live_lock();
    if (mw_live_n == mw_live_cap) {
        size_t cap = mw_live_cap ? 2 * mw_live_cap : 16;
        void **tab = (void **)realloc(mw_live_tab, cap * sizeof *tab);
        if (tab) mw_live_tab = tab, mw_live_cap = cap;
        else ok = 0;
    }
    if (ok) mw_live_tab[mw_live_n++] = c;
    mw_live_unlock();
    return ok;
}

/* 1 if c was live (it is not any more) */
static int mw_live_remove(const void *c) {
    int found = 0;
    mw_live_lock();
    for (size_t i = 0; i < mw_live_n; i++)
        if (mw_live_tab[i] == c) {
            mw_live_tab[i] = mw_live_tab[--mw_live_n];
            found = 1;
            break;
        }
    if (mw_live_n == 0) { /* nothing left for valgrind to call a leak after the last instance */
        free(mw_live_tab);
        mw_live_tab = NULL, mw_live_cap = 0;
    }
    mw_live_unlock();
    return found;
}

/* c as an instance if it is a live one, else NULL */
static mw_instance *mw_live(const void *c) {
    void *found = NULL;
    if (!c) return NULL;
    mw_live_lock();
    for (size_t i = 0; i < mw_live_n; i++)
        if (mw_live_tab[i] == c) {
            found = mw_live_tab[i];
            break;
        }
    mw_live_unlock();
    return (mw_instance *)found;
}

static const char *const MW_CATEGORY[] = {"logStatusOK", "logStatusWarning", "logStatusDiscard", "logStatusError",
                                          "logStatusFatal"};

/* fmiXSetDebugLogging: the categories must be this FMU's (modelDescription.xml's LogCategories) */
static int mw_say(mw_instance *in, int status, const char *fmt, ...);
static int mw_set_logging(mw_instance *in, int on, size_t n, const char *const categories[], const char *fn) {
    if (n > MW_MAX_COUNT) return mw_say(in, MW_ERROR, "%s: %zu logging categories is more than this FMU has", fn, n);
    if (n > 0 && !categories) return mw_say(in, MW_ERROR, "%s: NULL categories", fn);
    for (size_t i = 0; i < n; i++) {
        int known = 0;
        for (size_t j = 0; categories[i] && j < sizeof MW_CATEGORY / sizeof MW_CATEGORY[0]; j++)
            known |= strcmp(categories[i], MW_CATEGORY[j]) == 0;
        if (!known)
            return mw_say(in, MW_ERROR, "%s: unknown logging category %s%.200s%s (this FMU has logStatusOK, "
                          "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal)", fn,
                          categories[i] ? "'" : "", categories[i] ? categories[i] : "NULL", categories[i] ? "'" : "");
    }
    in->logging = on;
    return MW_OK;
}

/* Log a message (every warning, discard and error; other messages when logging is on). */
static int mw_say(mw_instance *in, int status, const char *fmt, ...) {
    if (!in || !in->log || (status == MW_OK && !in->logging)) return status;
    char text[MW_MSG + 256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    in->log(in->env, in->name, status, MW_CATEGORY[status], text);
    return status;
}

static mw_instance *mw_new(const char *name, const char *token, void *env, mw_log_fn log, int logging) {
    if (!name || !name[0] || !token || strcmp(token, MW_TOKEN) != 0) {
        if (log) log(env, name ? name : "?", MW_ERROR, "logStatusError",
                     !name ? "no instance name given (instanceName is NULL)"
                     : !name[0] ? "no instance name given (instanceName is empty)"
                     : token ? "the instantiation token (guid) does not match this FMU's modelDescription.xml"
                             : "no instantiation token (guid) given");
        return NULL;
    }
    mw_instance *in = (mw_instance *)calloc(1, sizeof *in);
    if (!in) return NULL;
    snprintf(in->name, sizeof in->name, "%s", name);
    in->env = env;
    in->log = log;
    in->logging = logging;
    in->s.magic = MW_STATE_MAGIC;
    in->s.version = MW_STATE_VERSION;
    in->s.token = mw_token_hash();
    in->s.start_time = 0.0;
    mw_reset(&in->s);
    in->s.phase = MW_INSTANTIATED;
    return in;
}

/* the variable of ``vr`` if it has ``type``, else NULL after logging why */
static const mw_var *mw_lookup(mw_instance *in, unsigned vr, int type, const char *fn) {
    static const char *const names[] = {"Real/Float64", "Integer/Int32", "Boolean"};
    if (vr >= (unsigned)MW_NVARS) {
        mw_say(in, MW_ERROR, "%s: unknown value reference %u (this FMU has 0 .. %d)", fn, vr, MW_NVARS - 1);
        return NULL;
    }
    if (MW_VARS[vr].type != type) {
        mw_say(in, MW_ERROR, "%s: value reference %u (%s) is not of type %s", fn, vr, MW_VARS[vr].name, names[type]);
        return NULL;
    }
    return &MW_VARS[vr];
}

/* Before exitInitializationMode: the outputs from the values set so far (FMI 2.0 section
 * 3.2.3, as the Python FMUs' Model.preview), by initializing a copy of the state as
 * exitInitializationMode will; again only after a value changed (`stale`).  When the
 * parameters do not allow it, a warning says why and the outputs keep their start values. */
static void mw_preview(mw_instance *in) {
    if ((in->s.phase != MW_INSTANTIATED && in->s.phase != MW_INIT_MODE) || !in->s.stale) return;
    in->s.stale = 0; /* said once per change of the values */
    mw_state trial; /* a few kB; per call, as hosts run instances in threads */
    char msg[MW_MSG];
    memcpy(&trial, &in->s, sizeof trial);
    if (mw_initialize(&trial, msg) != MW_OK) {
        mw_say(in, MW_WARNING, "%s: the outputs cannot be computed in Initialization Mode (%s); they keep their "
               "start values", in->name, msg);
        return;
    }
    for (int i = 0; i < MW_NVARS; i++)
        if (MW_VARS[i].causality == MW_OUTPUT || MW_VARS[i].causality == MW_LOCAL) in->s.v[i] = trial.v[i];
}

/* MW_OK if a call may read n values through vr and values (live instance, sane count) */
static int mw_args(mw_instance *in, const unsigned *vr, size_t n, const void *values, const char *fn) {
    if (n > MW_MAX_COUNT)
        return mw_say(in, MW_ERROR, "%s: %zu value references is more than this FMU has (%d; at most %d per call)",
                      fn, n, MW_NVARS, MW_MAX_COUNT);
    if (n > 0 && (!vr || !values)) return mw_say(in, MW_ERROR, "%s: NULL value reference or value array", fn);
    return MW_OK;
}

static int mw_get(mw_instance *in, const unsigned *vr, size_t n, double *out, int type, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (mw_args(in, vr, n, out, fn) != MW_OK) return MW_ERROR;
    mw_preview(in);
    mw_refresh(&in->s);
    for (size_t i = 0; i < n; i++) {
        if (!mw_lookup(in, vr[i], type, fn)) return MW_ERROR;
        out[i] = MW_VARS[vr[i]].causality == MW_INDEPENDENT ? in->s.time : in->s.v[vr[i]];
    }
    return MW_OK;
}

/* a set of one value (already converted to double) */
static int mw_set1(mw_instance *in, unsigned vr, double x, int type, const char *fn) {
    const mw_var *var = mw_lookup(in, vr, type, fn);
    if (!var) return MW_ERROR;
    if (var->causality == MW_CONSTANT && x == in->s.v[vr])
        return MW_OK; /* a parameter set (an SSP's .ssv) may bind a constant to its own value */
    if (var->causality == MW_CONSTANT)
        return mw_say(in, MW_ERROR, "%s: %s is a constant of this standalone FMU (%.17g, designed at build time); "
                      "%.17g refused: use the Python FMU to change it", fn, var->name, in->s.v[vr], x);
    if (var->causality == MW_OUTPUT || var->causality == MW_CONSTANT || var->causality == MW_INDEPENDENT ||
        var->causality == MW_LOCAL)
        return mw_say(in, MW_ERROR, "%s: %s is %s and cannot be set", fn, var->name,
                      var->causality == MW_OUTPUT ? "an output"
                      : var->causality == MW_CONSTANT ? "a constant"
                      : var->causality == MW_LOCAL ? "computed by the model" : "the independent variable");
    if (var->causality == MW_PARAMETER && in->s.valid && var->tunable) {
        /* as the Python FMUs (ControllerModel.tune): checked, then used from the next step on */
        double old = in->s.v[vr];
        if (mw_tune(&in->s, (int)vr, x, in->msg) != MW_OK)
            return mw_say(in, MW_ERROR, "%s: parameter %s = %.17g refused (%s); it stays %.17g", in->name, var->name,
                          x, in->msg, old);
        return MW_OK;
    }
    if (var->causality == MW_PARAMETER && in->s.valid) {
        /* as the Python FMUs: a fixed parameter set after initialization is refused and logged */
        mw_say(in, MW_ERROR, "%s: parameter %s is fixed after initialization; %.17g ignored (it stays %.17g)",
               in->name, var->name, x, in->s.v[vr]);
        return MW_WARNING;
    }
    in->s.v[vr] = x;
    in->s.stale = 1;
    return MW_OK;
}

static int mw_set(mw_instance *in, const unsigned *vr, size_t n, const double *x, int type, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (mw_args(in, vr, n, x, fn) != MW_OK) return MW_ERROR;
    int worst = MW_OK;
    for (size_t i = 0; i < n; i++) {
        int st = mw_set1(in, vr[i], x[i], type, fn);
        if (st == MW_ERROR) return st;
        if (st > worst) worst = st;
    }
    return worst;
}

/* fmi2GetInteger / fmi2GetBoolean / fmi3GetInt32: the values as ints (booleans as 0 / 1) */
static int mw_get_ints(mw_instance *in, const unsigned *vr, size_t n, int *out, int type, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (mw_args(in, vr, n, out, fn) != MW_OK) return MW_ERROR;
    for (size_t i = 0; i < n; i++) {
        double x;
        int st = mw_get(in, &vr[i], 1, &x, type, fn);
        if (st != MW_OK) return st;
        /* an Integer holds an int (its setter's, or a state's that was checked) */
        out[i] = type == MW_BOOLEAN ? x != 0.0 : x >= -2147483648.0 && x <= 2147483647.0 ? (int)x : 0;
    }
    return MW_OK;
}

/* fmi2SetInteger / fmi2SetBoolean / fmi3SetInt32 (a boolean: any non-zero int is true) */
static int mw_set_ints(mw_instance *in, const unsigned *vr, size_t n, const int *x, int type, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (mw_args(in, vr, n, x, fn) != MW_OK) return MW_ERROR;
    int worst = MW_OK;
    for (size_t i = 0; i < n; i++) {
        int st = mw_set1(in, vr[i], type == MW_BOOLEAN ? (x[i] ? 1.0 : 0.0) : (double)x[i], type, fn);
        if (st == MW_ERROR) return st;
        if (st > worst) worst = st;
    }
    return worst;
}

static int mw_exit_init(mw_instance *in) {
    int st = mw_initialize(&in->s, in->msg);
    in->s.phase = in->me ? MW_EVENT_MODE : MW_STEP_MODE; /* Model Exchange: Event Mode (FMI 2.0 3.2.2) */
    if (st != MW_OK) {
        in->s.valid = 0;
        snprintf(in->s.invalid, MW_MSG, "initialization failed: %s", in->msg);
        return mw_say(in, MW_ERROR, "%s: %s", in->name, in->s.invalid);
    }
    in->s.valid = 1;
    in->s.invalid[0] = 0;
    return MW_OK;
}

/* A step: MW_OK, MW_DISCARD (refused, or the body fell in it) or MW_ERROR.  The message of the
 * step in which the body fell is logged with status ``fall_status`` (FMI 2.0: the step's Discard;
 * FMI 3.0: a Warning, the step being fmi3OK with terminateSimulation, as the pythonfmu FMUs). */
static int mw_do_step(mw_instance *in, double t, double h, const char *fn, int fall_status) {
    if (in->me) return mw_say(in, MW_ERROR, "%s: %s: a Model Exchange instance takes no steps", in->name, fn);
    if (in->s.phase != MW_STEP_MODE)
        return mw_say(in, MW_ERROR, "%s: %s called %s", in->name, fn,
                      in->s.phase == MW_TERMINATED ? "after the instance was terminated" : "before initialization");
    if (!in->s.valid) return mw_say(in, MW_DISCARD, "%s: step refused, %s", in->name, in->s.invalid);
    int finished = mw_finished(&in->s);
    int st = mw_step(&in->s, t, h, in->msg);
    if (st == MW_OK) return MW_OK;
    if (st == MW_WARNING) { /* taken; the model has something to say (a fall with fall_action = hold) */
        mw_say(in, MW_WARNING, "%s at t = %.9g s: %s", in->name, t, in->msg);
        return MW_OK;
    }
    int fell = !finished && mw_finished(&in->s);
    mw_say(in, fell ? fall_status : MW_DISCARD, "%s at t = %.9g s: %s", in->name, t, in->msg);
    return MW_DISCARD;
}

/* FMU states */
static int mw_state_fits(mw_instance *in, const mw_state *st, const char *fn) {
    char why[MW_MSG];
    if (st->magic != MW_STATE_MAGIC || st->version != MW_STATE_VERSION)
        return mw_say(in, MW_ERROR, "%s: not a state of an mwip-fmi standalone FMU of this version (%u); the "
                      "instance keeps its current state", fn, (unsigned)MW_STATE_VERSION);
    if (st->token != mw_token_hash())
        return mw_say(in, MW_ERROR, "%s: a state of another FMU (not %s); the instance keeps its current state", fn,
                      MW_MODEL_NAME);
    if (st->phase < MW_INSTANTIATED || st->phase > MW_CT_MODE || st->invalid[MW_MSG - 1] != 0 ||
        st->output_error[MW_MSG - 1] != 0)
        return mw_say(in, MW_ERROR, "%s: a corrupt state; the instance keeps its current state", fn);
    if (mw_state_reachable(st, why) != MW_OK)
        return mw_say(in, MW_ERROR, "%s: %s ignored a state it cannot use (%s); the instance keeps its current state",
                      in->name, fn, why);
    return MW_OK;
}

static int mw_get_state(mw_instance *in, void **state, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (!state) return mw_say(in, MW_ERROR, "%s: NULL state pointer", fn);
    mw_state *copy = (mw_state *)(*state ? *state : malloc(sizeof(mw_state)));
    if (!copy) return mw_say(in, MW_ERROR, "%s: out of memory", fn);
    if (*state && mw_state_fits(in, copy, fn) != MW_OK) return MW_ERROR;
    memcpy(copy, &in->s, sizeof in->s);
    *state = copy;
    return MW_OK;
}

static int mw_set_state(mw_instance *in, const void *state, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (!state) return mw_say(in, MW_ERROR, "%s: NULL state", fn);
    if (mw_state_fits(in, (const mw_state *)state, fn) != MW_OK) return MW_ERROR;
    memcpy(&in->s, state, sizeof in->s);
    return MW_OK;
}

static int mw_serialize(mw_instance *in, const void *state, unsigned char *out, size_t size, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (!state || !out) return mw_say(in, MW_ERROR, "%s: NULL state or buffer", fn);
    if (size < MW_SERIAL_SIZE) return mw_say(in, MW_ERROR, "%s: buffer of %zu bytes, %zu needed", fn, size,
                                             (size_t)MW_SERIAL_SIZE);
    if (mw_state_fits(in, (const mw_state *)state, fn) != MW_OK) return MW_ERROR;
    uint32_t version = MW_STATE_VERSION, n = (uint32_t)sizeof(mw_state);
    uint64_t token = mw_token_hash();
    unsigned char *p = out;
    memcpy(p, MW_SERIAL_MAGIC, 8), p += 8;
    memcpy(p, &version, 4), p += 4;
    memcpy(p, &n, 4), p += 4;
    memcpy(p, &token, 8), p += 8;
    memcpy(p, state, sizeof(mw_state)), p += sizeof(mw_state);
    uint64_t sum = mw_keyed_sum(out, (size_t)(p - out));
    memcpy(p, &sum, 8);
    return MW_OK;
}

static int mw_deserialize(mw_instance *in, const unsigned char *data, size_t size, void **state, const char *fn) {
    if (!mw_live(in)) return MW_ERROR;
    if (!data || !state) return mw_say(in, MW_ERROR, "%s: NULL data or state pointer", fn);
    uint32_t version, n;
    uint64_t token, sum;
    if (size != MW_SERIAL_SIZE || memcmp(data, MW_SERIAL_MAGIC, 8) != 0)
        return mw_say(in, MW_ERROR, "%s: %zu bytes that are not a serialized state of an mwip-fmi standalone FMU", fn,
                      size);
    memcpy(&version, data + 8, 4);
    memcpy(&n, data + 12, 4);
    memcpy(&token, data + 16, 8);
    memcpy(&sum, data + MW_SERIAL_SIZE - 8, 8);
    if (version != MW_STATE_VERSION || n != sizeof(mw_state))
        return mw_say(in, MW_ERROR, "%s: a serialized state of version %u, this FMU reads version %u", fn, version,
                      (unsigned)MW_STATE_VERSION);
    if (token != mw_token_hash())
        return mw_say(in, MW_ERROR, "%s: a serialized state of another FMU (not %s)", fn, MW_MODEL_NAME);
    if (sum != mw_keyed_sum(data, MW_SERIAL_SIZE - 8))
        return mw_say(in, MW_ERROR, "%s: a corrupt serialized state (checksum mismatch)", fn);
    mw_state tmp;
    memcpy(&tmp, data + 24, sizeof tmp);
    if (mw_state_fits(in, &tmp, fn) != MW_OK) return MW_ERROR;
    mw_state *copy = (mw_state *)(*state ? *state : malloc(sizeof(mw_state)));
    if (!copy) return mw_say(in, MW_ERROR, "%s: out of memory", fn);
    memcpy(copy, &tmp, sizeof tmp);
    *state = copy;
    return MW_OK;
}

#endif
