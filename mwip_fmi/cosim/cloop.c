/* The master's stepping loop in C: mwip_fmi/cosim/loop.py plans the FMI calls of one
 * communication step (which row values to copy, which get/set/doStep to call) and this runs
 * them for a chunk of steps, so that a step costs the FMUs' own work and no Python call.
 *
 * Loaded with ctypes (mwip_fmi/cosim/cloop.py), not imported: it uses no Python API, and the
 * PyInit function exists only because setuptools builds it as an extension module (which is how
 * it gets compiled on `pip install`).  The semantics are those of the Python loop in loop.py
 * (tests/test_cloop.py checks that both give the same bits): per step the planned calls (copies,
 * then one get or set), the record of the row, then doStep of every component in order, and after a
 * step in which a component logged a message the reads of the outputs it holds (HeldOutputs: they
 * change only in a refused step or one in which the FMU says something); a status above
 * fmiXWarning stops it and says where; so does one that is not an FMI status at all (99, -1:
 * reported as it is, the run ends as for an Error). */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#if defined(_WIN32)
#define MWC_EXPORT __declspec(dllexport)
#else
#define MWC_EXPORT __attribute__((visibility("default")))
#endif

typedef unsigned int mwc_vr; /* fmi2ValueReference and fmi3ValueReference */
typedef int (*mwc_get2)(void *, const mwc_vr *, size_t, void *);
typedef int (*mwc_get3)(void *, const mwc_vr *, size_t, void *, size_t);
typedef int (*mwc_step2)(void *, double, double, int);
typedef int (*mwc_step3)(void *, double, double, bool, bool *, bool *, bool *, double *);

enum { MWC_AS_IS = 0, MWC_FROM_INT = 1, MWC_FROM_BOOL = 2 };

/* One get or set call, after the row copies it needs. */
typedef struct {
    void *fn;
    void *instance;
    const mwc_vr *vr;
    size_t n;
    void *values;          /* into the row (Real), or a buffer of ints / bools to convert */
    int32_t fmi3;          /* FMI 3.0 getters and setters take the number of values again */
    int32_t convert;       /* MWC_AS_IS, or the values' C type for row[first + i] = values[i] */
    int32_t first;
    int32_t n_copies;
    const int32_t *copies; /* row[copies[2 i]] = row[copies[2 i + 1]] before the call */
} mwc_call;

typedef struct {
    void *fn; /* fmi2DoStep or fmi3DoStep */
    void *instance;
    int32_t fmi3;
    int32_t terminated;    /* out: an FMI 3.0 FMU asked to terminate (reported as discard) */
    const long *log_count; /* the component's count of log messages (its logger counts) */
    long log_before;       /* out: that count before the step that failed */
    double last_time;      /* out: FMI 3.0 lastSuccessfulTime of that step */
    const mwc_call *held;  /* the reads of its held outputs, after a step in which it logged */
    int32_t n_held;
    int32_t held_failed;   /* out: the index of the held read that failed */
} mwc_stepper;

typedef struct {
    double *row;
    int32_t width;
    int32_t n_hot, n_record, n_steppers;
    const mwc_call *hot;    /* every step */
    const mwc_call *record; /* only for a recorded row */
    mwc_stepper *steppers;
    int64_t n_steps, record_every;
    double h;         /* the communication step every doStep gets */
    double *records;  /* rows of `width` doubles; room for every row the chunk records */
    int64_t n_records;
    int64_t k;        /* in/out: the communication point reached */
    int32_t failed;   /* out: the index of the failed call or stepper */
    int32_t status;   /* out: its FMI status */
    int64_t records_cap; /* rows `records` has room for: never written beyond */
} mwc_loop;

enum { MWC_DONE = 0, MWC_PAUSED = 1, MWC_CALL_FAILED = 2, MWC_RECORD_FAILED = 3, MWC_STEP_FAILED = 4,
       MWC_NO_ROOM = 5, MWC_BAD_LOOP = 6, MWC_HELD_FAILED = 7 };

static int mwc_invoke(const mwc_call *c, double *row) {
    for (int32_t i = 0; i < c->n_copies; i++) row[c->copies[2 * i]] = row[c->copies[2 * i + 1]];
    int status = c->fmi3 ? ((mwc_get3)c->fn)(c->instance, c->vr, c->n, c->values, c->n)
                         : ((mwc_get2)c->fn)(c->instance, c->vr, c->n, c->values);
    if (status < 0 || status > 1) return status;
    if (c->convert == MWC_FROM_INT)
        for (size_t i = 0; i < c->n; i++) row[c->first + i] = (double)((const int *)c->values)[i];
    else if (c->convert == MWC_FROM_BOOL)
        for (size_t i = 0; i < c->n; i++) row[c->first + i] = ((const bool *)c->values)[i] ? 1.0 : 0.0;
    return status;
}

static int mwc_do_step(mwc_stepper *s, double t, double h) {
    s->log_before = *s->log_count;
    if (!s->fmi3) return ((mwc_step2)s->fn)(s->instance, t, h, 1);
    bool event = false, terminate = false, early = false;
    double last = t;
    int status = ((mwc_step3)s->fn)(s->instance, t, h, true, &event, &terminate, &early, &last);
    s->last_time = last;
    if (status >= 0 && status <= 1 && terminate) {
        s->terminated = 1;
        return 2;
    }
    return status;
}

/* From point L->k (its exchange and record already done when `resume`) on: step, exchange,
 * record, up to point `k_end` (exchanged and recorded, not stepped: MWC_PAUSED) or the last
 * point (MWC_DONE).  `resume` = 2: only the step from point L->k, then MWC_PAUSED at the next
 * point before its exchange (the master sets a value there: --set-at).  `times[j]` is the time of point k_first + j (k_first <= L->k <= k_end),
 * computed by the caller as the Python loop does (t0 + k * h), so that both loops step at the
 * same times to the bit. */
MWC_EXPORT int mwc_run(mwc_loop *L, const double *times, int64_t k_first, int64_t k_end, int resume) {
    /* every size is checked before it is used (cloop.py checks them too) */
    if (!L || !times || !L->row || !L->records || L->width < 1 || L->n_hot < 0 || L->n_record < 0 ||
        L->n_steppers < 0 || (L->n_hot && !L->hot) || (L->n_record && !L->record) ||
        (L->n_steppers && !L->steppers) || L->n_steps < 0 || L->record_every < 1 || L->n_records < 0 ||
        L->n_records > L->records_cap || k_first < 0 || L->k < k_first || k_end < L->k || k_end > L->n_steps)
        return MWC_BAD_LOOP;
    int64_t k = L->k;
    double *row = L->row;
    int step_only = resume == 2;
    if (resume) goto step;
    for (int32_t i = 0; i < L->n_steppers; i++)
        if (L->steppers[i].n_held < 0 || (L->steppers[i].n_held && !L->steppers[i].held)) return MWC_BAD_LOOP;
    for (;;) {
        for (int32_t i = 0; i < L->n_hot; i++) {
            int status = mwc_invoke(&L->hot[i], row);
            if (status < 0 || status > 1) {
                L->k = k, L->failed = i, L->status = status;
                return MWC_CALL_FAILED;
            }
        }
        if (k % L->record_every == 0 || k == L->n_steps) {
            for (int32_t i = 0; i < L->n_record; i++) {
                int status = mwc_invoke(&L->record[i], row);
                if (status < 0 || status > 1) {
                    L->k = k, L->failed = i, L->status = status;
                    return MWC_RECORD_FAILED;
                }
            }
            row[0] = times[k - k_first];
            if (L->n_records >= L->records_cap) {
                L->k = k;
                return MWC_NO_ROOM;
            }
            memcpy(L->records + L->n_records * L->width, row, sizeof(double) * (size_t)L->width);
            L->n_records++;
        }
        if (k == L->n_steps) {
            L->k = k;
            return MWC_DONE;
        }
        if (k == k_end) {
            L->k = k;
            return MWC_PAUSED;
        }
    step:
        for (int32_t i = 0; i < L->n_steppers; i++) {
            mwc_stepper *s = &L->steppers[i];
            int status = mwc_do_step(s, times[k - k_first], L->h);
            if (status < 0 || status > 1) {
                L->k = k, L->failed = i, L->status = status;
                return MWC_STEP_FAILED;
            }
            if (s->n_held && *s->log_count != s->log_before) /* it said something: read what it holds */
                for (int32_t j = 0; j < s->n_held; j++) {
                    status = mwc_invoke(&s->held[j], row);
                    if (status < 0 || status > 1) {
                        L->k = k, L->failed = i, L->status = status, s->held_failed = j;
                        return MWC_HELD_FAILED;
                    }
                }
        }
        k++;
        if (step_only) {
            L->k = k;
            return MWC_PAUSED;
        }
    }
}

/* What cloop.py checks before it uses this library: the size of the loop structure it fills
 * in (a library compiled from another version of this file is refused, not written past). */
MWC_EXPORT int64_t mwc_abi(void) {
    return (int64_t)sizeof(mwc_stepper) * 1000000 + (int64_t)sizeof(mwc_loop) * 1000 + (int64_t)sizeof(mwc_call);
}

/* Never called: setuptools' build of an extension module exports this name (on Windows it must
 * exist).  Importing the library as a module fails; cloop.py loads it with ctypes instead. */
MWC_EXPORT void *PyInit__cloop(void) { return NULL; }
