/* The attacks of issue 31 on a standalone FMU, as a hostile host makes them, built with
 * AddressSanitizer + UBSan from the FMU's sources (tests/test_hostile_standalone.py):
 * FreeInstance twice, calls on a freed or foreign handle, huge counts, a NULL instance name, an
 * unknown logging category, crafted FMU states (flags, times, parameters, the noise index) and
 * serialized states whose plain checksum was recomputed, and (plant) the noise and step-size
 * inputs that would need unbounded work.  Compiled with -DMW_FMI3 for the FMI 3.0 layer.
 *
 *   standalone_hostile TOKEN    prints one line per case: "<case> <status> <last message>" */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "mw_model.h"
#ifdef MW_FMI3
#include "fmi3Functions.h"
typedef fmi3Instance inst_t;
typedef fmi3FMUState state_t;
#else
#include "fmi2Functions.h"
typedef fmi2Component inst_t;
typedef fmi2FMUstate state_t;
#endif

static char last[2048];
#ifdef MW_FMI3
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env, (void)status, (void)category;
    snprintf(last, sizeof last, "%s", message ? message : "");
}
static inst_t make(const char *name, const char *token) {
    return fmi3InstantiateCoSimulation(name, token, NULL, 0, 1, 0, 0, NULL, 0, NULL, logger, NULL);
}
#define FREE fmi3FreeInstance
static int get_real(inst_t c, const unsigned *vr, size_t n, double *v) { return fmi3GetFloat64(c, vr, n, v, n); }
static int set_real(inst_t c, const unsigned *vr, size_t n, const double *v) {
    return fmi3SetFloat64(c, vr, n, v, n);
}
static int init(inst_t c) {
    int st = fmi3EnterInitializationMode(c, 0, 0.0, 0.0, 0, 0.0);
    return st > 1 ? st : fmi3ExitInitializationMode(c);
}
static int step(inst_t c, double t, double h) {
    fmi3Boolean a, b, e;
    double l;
    return fmi3DoStep(c, t, h, 1, &a, &b, &e, &l);
}
static int logging(inst_t c, size_t n, const char *const cats[]) { return fmi3SetDebugLogging(c, 1, n, cats); }
#define GET_STATE fmi3GetFMUState
#define SET_STATE fmi3SetFMUState
#define FREE_STATE fmi3FreeFMUState
#define SERIALIZE fmi3SerializeFMUState
#define DESERIALIZE fmi3DeserializeFMUState
#define STATE_SIZE fmi3SerializedFMUStateSize
#else
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env, (void)name, (void)status, (void)category;
    snprintf(last, sizeof last, "%s", message ? message : "");
}
static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
static inst_t make(const char *name, const char *token) {
    return fmi2Instantiate(name, fmi2CoSimulation, token, "", &cb, 0, 1);
}
#define FREE fmi2FreeInstance
static int get_real(inst_t c, const unsigned *vr, size_t n, double *v) { return fmi2GetReal(c, vr, n, v); }
static int set_real(inst_t c, const unsigned *vr, size_t n, const double *v) { return fmi2SetReal(c, vr, n, v); }
static int init(inst_t c) {
    int st = fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0);
    if (st <= 1) st = fmi2EnterInitializationMode(c);
    return st > 1 ? st : fmi2ExitInitializationMode(c);
}
static int step(inst_t c, double t, double h) { return fmi2DoStep(c, t, h, 1); }
static int logging(inst_t c, size_t n, const char *const cats[]) { return fmi2SetDebugLogging(c, 1, n, cats); }
#define GET_STATE fmi2GetFMUstate
#define SET_STATE fmi2SetFMUstate
#define FREE_STATE fmi2FreeFMUstate
#define SERIALIZE fmi2SerializeFMUstate
#define DESERIALIZE fmi2DeSerializeFMUstate
#define STATE_SIZE fmi2SerializedFMUstateSize
#endif

static const char *token;

static void report(const char *what, int status) {
    printf("%s %d %s\n", what, status, last);
    last[0] = 0;
}

static int vr_of(const char *name) {
    for (int i = 0; i < MW_NVARS; i++)
        if (strcmp(MW_VARS[i].name, name) == 0) return i;
    return -1;
}

static int set1(inst_t c, const char *name, double x) {
    unsigned vr = (unsigned)vr_of(name);
    return set_real(c, &vr, 1, &x);
}

static uint64_t fnv(const unsigned char *p, size_t n) {
    uint64_t h = 1469598103934665603ull;
    for (size_t i = 0; i < n; i++) h = (h ^ p[i]) * 1099511628211ull;
    return h;
}

/* a state of an initialized instance, edited by `edit`, restored: must be refused (case name) */
typedef void (*edit_fn)(mw_state *s);
static void crafted(const char *what, edit_fn edit) {
    inst_t c = make("hostile", token);
    state_t st = NULL;
    init(c);
    step(c, 0.0, 1e-3);
    GET_STATE(c, &st);
    edit((mw_state *)st);
    report(what, SET_STATE(c, st));
    double x;
    unsigned vr = 0;
    report("still-usable", get_real(c, &vr, 1, &x) | step(c, 1e-3, 1e-3));
    FREE_STATE(c, &st);
    FREE(c);
}

static int IX(const char *name) { return vr_of(name); }
static void e_time_nan(mw_state *s) { s->time = NAN; }
static void e_flags(mw_state *s) { s->valid = 7; }
static void e_substeps_big(mw_state *s) { s->v[IX("substeps")] = 1e9; }
static void e_substeps_zero(mw_state *s) { s->v[IX("substeps")] = 0; }
static void e_substeps_neg(mw_state *s) { s->v[IX("substeps")] = -5; }
static void e_period_zero(mw_state *s) { s->v[IX("noise_period")] = 0; }
static void e_index_low(mw_state *s) { s->noise_index = -((int64_t)1 << 62); }
static void e_index_high(mw_state *s) { s->noise_index = (int64_t)1 << 62; }
static void e_q_nan(mw_state *s) { s->q[1] = NAN; }
static void e_pp(mw_state *s) { s->pp[0] *= 2; }
static void e_damping(mw_state *s) { s->D_b = -1; }
static void e_gain_nan(mw_state *s) { s->v[IX("k1")] = NAN; }

/* noise and step inputs: each must return within bounded work */
static void plant_input(const char *what, const char *name, double x, double t, double h) {
    inst_t c = make("hostile", token);
    int st = name ? set1(c, name, x) : 0;
    if (st <= 1) st = init(c);
    report(what, st <= 1 ? step(c, t, h) : st);
    FREE(c);
}

int main(int argc, char **argv) {
    if (argc != 2) return 2;
    token = argv[1];
    int plant = vr_of("noise_period") >= 0;
    double x[4];
    unsigned vr[4] = {0, 1, 2, 3};

    /* life cycle */
    inst_t c = make("hostile", token);
    FREE(c);
    FREE(c); /* ignored: no longer live */
    report("free-twice", 0);
    FREE(c);
    report("free-thrice", 0);
    report("get-after-free", get_real(c, vr, 1, x));
    report("step-after-free", step(c, 0.0, 1e-3));
    int local[64] = {0};
    report("foreign-handle", get_real((inst_t)local, vr, 1, x));
    report("null-name", make(NULL, token) == NULL);
    report("empty-name", make("", token) == NULL);
    report("wrong-token", make("hostile", "{not-this-fmu}") == NULL);

    c = make("hostile", token);
    report("huge-count", get_real(c, vr, (size_t)1 << 40, x));
    unsigned bad[3] = {(unsigned)MW_NVARS, 99, 0xffffffffu};
    for (int i = 0; i < 3; i++) report("undeclared-vr", get_real(c, &bad[i], 1, x) | set_real(c, &bad[i], 1, x));
    const char *cats[2] = {"logStatusError", "logBogus"};
    report("known-category", logging(c, 1, cats));
    report("unknown-category", logging(c, 2, cats));
    report("null-category", logging(c, 1, (const char *const[]){NULL}));

    /* a serialized state whose plain (unkeyed) checksum was recomputed after an edit */
    init(c);
    state_t st = NULL;
    size_t size = 0;
    GET_STATE(c, &st);
    STATE_SIZE(c, st, &size);
    unsigned char *blob = (unsigned char *)malloc(size);
    SERIALIZE(c, st, (void *)blob, size);
    state_t back = NULL;
    report("serialized-roundtrip", DESERIALIZE(c, (void *)blob, size, &back));
    if (back) FREE_STATE(c, &back);
    ((mw_state *)(blob + 24))->time = 1e3;
    uint64_t sum = fnv(blob, size - 8);
    memcpy(blob + size - 8, &sum, 8);
    report("recomputed-checksum", DESERIALIZE(c, (void *)blob, size, &back));
    free(blob);
    FREE_STATE(c, &st);
    FREE(c);

    crafted("state-time-nan", e_time_nan);
    crafted("state-flags", e_flags);
    if (plant) {
        crafted("state-substeps-1e9", e_substeps_big);
        crafted("state-substeps-0", e_substeps_zero);
        crafted("state-substeps--5", e_substeps_neg);
        crafted("state-noise-period-0", e_period_zero);
        crafted("state-noise-index-low", e_index_low);
        crafted("state-noise-index-high", e_index_high);
        crafted("state-q-nan", e_q_nan);
        crafted("state-derived", e_pp);
        crafted("state-damping", e_damping);
        plant_input("noise-period-1e-30", "noise_period", 1e-30, 0.0, 1e-3);
        plant_input("noise-period-1e-12", "noise_period", 1e-12, 0.0, 1e-3);
        plant_input("noise-period-1e-300", "noise_period", 1e-300, 0.0, 1e-3);
        plant_input("noise-period-0", "noise_period", 0.0, 0.0, 1e-3);
        plant_input("t-1e15", NULL, 0, 1e15, 1e-3);
        plant_input("t-1e300", NULL, 0, 1e300, 1e-3);
        plant_input("h-1e7", NULL, 0, 0.0, 1e7);
        plant_input("h-1e300", NULL, 0, 0.0, 1e300);
        plant_input("h-0", NULL, 0, 0.0, 0.0);
        plant_input("h--1", NULL, 0, 0.0, -1.0);
        plant_input("h-nan", NULL, 0, 0.0, NAN);
        plant_input("r-1e200", "r", 1e200, 0.0, 1e-3);
    } else if (vr_of("k1") >= 0) {
        crafted("state-gain-nan", e_gain_nan);
    }
    printf("done\n");
    return 0;
}
