/* Random-sequence fuzz of a standalone FMU's state deserializer and parameter setters, built with
 * AddressSanitizer + UBSan together with the FMU's FMI 2.0 layer (included, so that the mutated
 * states carry a valid keyed checksum and reach the content checks):
 *
 *   states: a state of a short run, serialized; each case applies the edits of one line of the
 *   seed corpus (tests/corpus/standalone_states.txt: "FIELD VALUE ..." with FIELD a member of
 *   mw_state or a variable's name) and then random byte and field mutations, re-keys the
 *   checksum and deserializes.  A state that is accepted must then set, step three times and be
 *   read without a sanitizer report; every refusal must be logged.
 *   parameters: random values (edge values and random doubles) set to random parameters, then
 *   initialization and steps: every status OK..Error, every Error logged.
 *
 *   standalone_state_fuzz TOKEN CORPUS SEED CASES   (prints "cases N accepted A refused R silent S") */
#include "fmi2.c"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int logged;
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env, (void)name, (void)status, (void)category;
    if (message && message[0]) logged = 1;
}

static uint64_t rs;
static uint64_t rnd(void) { rs ^= rs << 13; rs ^= rs >> 7; rs ^= rs << 17; return rs; }
static int pick(int n) { return (int)(rnd() % (uint64_t)n); }

static double edge(void) {
    static const double v[] = {0.0, -0.0, -1.0, 1.0, 1e300, -1e300, 5e-324, 1e-30, 1e9, 100000.0, 100001.0,
                               2147483647.0, -2147483648.0, 9.3e18, -9.3e18};
    switch (pick(5)) {
    case 0: return NAN;
    case 1: return pick(2) ? INFINITY : -INFINITY;
    case 2: return ((double)(rnd() % 2000001) - 1000000.0) / 1000.0;
    default: return v[pick((int)(sizeof v / sizeof v[0]))];
    }
}

/* one "FIELD VALUE" edit of the corpus; 0 if FIELD is unknown */
static int edit(mw_state *s, const char *field, double x) {
#define F(name, expr) if (strcmp(field, name) == 0) { expr; return 1; }
    F("time", s->time = x) F("start_time", s->start_time = x) F("t", s->t = x) F("t0", s->t0 = x)
    F("phase", s->phase = (int)fmax(-1e6, fmin(1e6, x))) F("valid", s->valid = (int)fmax(-9, fmin(9, x)))
    F("stale", s->stale = (int)fmax(-9, fmin(9, x))) F("fallen", s->fallen = (int)fmax(-9, fmin(9, x)))
    F("noise_index", s->noise_index = x >= 9.2e18 ? INT64_MAX : x <= -9.2e18 ? INT64_MIN : (int64_t)x)
    F("q0", s->q[0] = x) F("q1", s->q[1] = x) F("q2", s->q[2] = x) F("q3", s->q[3] = x)
    F("D_w_real", s->D_w = x) F("D_b_real", s->D_b = x) F("tau1_amplitude", s->tau1_amplitude = x)
    F("fall_time", s->fall_time = x) F("pp0", s->pp[0] = x) F("sd0", s->sd[0] = x) F("noise0", s->noise[0] = x)
    F("mem0", s->mem[0] = x) F("output_failed", s->output_failed = (int)fmax(-9, fmin(9, x)))
#undef F
    for (int i = 0; i < MW_NVARS; i++)
        if (strcmp(field, MW_VARS[i].name) == 0) {
            s->v[i] = x;
            return 1;
        }
    return 0;
}

static void apply_line(mw_state *s, const char *line) {
    char field[64], value[64];
    int used = 0;
    while (sscanf(line, "%63s %63s%n", field, value, &used) == 2) {
        edit(s, field, strcmp(value, "rand") == 0 ? edge() : strtod(value, NULL));
        line += used;
    }
}

int main(int argc, char **argv) {
    if (argc != 5) return 2;
    const char *token = argv[1];
    FILE *fp = fopen(argv[2], "r");
    if (!fp) return 2;
    char lines[256][256];
    int nlines = 0;
    while (nlines < 256 && fgets(lines[nlines], sizeof lines[0], fp))
        if (lines[nlines][0] != '#' && lines[nlines][0] != '\n') nlines++;
    fclose(fp);
    if (!nlines) return 2;
    rs = strtoull(argv[3], NULL, 10) * 2654435761u + 1;
    long cases = strtol(argv[4], NULL, 10), accepted = 0, refused = 0, silent = 0;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};

    for (long n = 0; n < cases; n++) {
        fmi2Component c = fmi2Instantiate("fuzz", fmi2CoSimulation, token, "", &cb, fmi2False, fmi2False);
        if (!c) return 3;
        int st;
        if (n % 2) { /* parameter setters, then initialization and steps */
            for (int k = 0, m = 1 + pick(4); k < m; k++) {
                fmi2ValueReference vr = (fmi2ValueReference)pick(MW_NVARS);
                double x = edge();
                logged = 0;
                if (MW_VARS[vr].type == MW_REAL) st = fmi2SetReal(c, &vr, 1, &x);
                else {
                    fmi2Integer i = isfinite(x) && fabs(x) < 2e9 ? (fmi2Integer)x : (fmi2Integer)rnd();
                    st = MW_VARS[vr].type == MW_INTEGER ? fmi2SetInteger(c, &vr, 1, &i) : fmi2SetBoolean(c, &vr, 1, &i);
                }
                if (st == fmi2Error && !logged) silent++;
            }
            logged = 0;
            fmi2SetupExperiment(c, 0, 0, 0, 0, 0);
            fmi2EnterInitializationMode(c);
            st = fmi2ExitInitializationMode(c);
            if (st == fmi2Error && !logged) silent++;
            for (int k = 0; k < 3 && st <= fmi2Warning; k++) {
                logged = 0;
                st = fmi2DoStep(c, k * 1e-3, pick(8) ? 1e-3 : edge(), fmi2True);
                if (st >= fmi2Discard && !logged) silent++;
            }
            st <= fmi2Warning ? accepted++ : refused++;
            fmi2FreeInstance(c);
            continue;
        }
        /* a state of a short run, mutated and re-keyed */
        fmi2SetupExperiment(c, 0, 0, 0, 0, 0);
        fmi2EnterInitializationMode(c);
        fmi2ExitInitializationMode(c);
        for (int k = 0, m = pick(20); k < m; k++) fmi2DoStep(c, k * 1e-3, 1e-3, fmi2True);
        fmi2FMUstate s = NULL;
        if (fmi2GetFMUstate(c, &s) != fmi2OK) return 3;
        unsigned char blob[MW_SERIAL_SIZE];
        fmi2SerializeFMUstate(c, s, (fmi2Byte *)blob, sizeof blob);
        fmi2FreeFMUstate(c, &s);
        mw_state *body = (mw_state *)malloc(sizeof *body);
        memcpy(body, blob + 24, sizeof *body);
        apply_line(body, lines[pick(nlines)]);
        for (int k = 0, m = pick(4); k < m; k++)
            ((unsigned char *)body)[pick((int)sizeof *body)] ^= (unsigned char)(1 + pick(255));
        memcpy(blob + 24, body, sizeof *body);
        free(body);
        uint64_t sum = mw_keyed_sum(blob, MW_SERIAL_SIZE - 8);
        memcpy(blob + MW_SERIAL_SIZE - 8, &sum, 8);
        logged = 0;
        st = fmi2DeSerializeFMUstate(c, (const fmi2Byte *)blob, sizeof blob, &s);
        if (st == fmi2OK) {
            st = fmi2SetFMUstate(c, s);
            fmi2FreeFMUstate(c, &s);
        }
        if (st == fmi2OK) {
            accepted++;
            double t = IN->s.time, x[4];
            fmi2ValueReference vr[4] = {0, 1, 2, 3};
            for (int k = 0; k < 3; k++) fmi2DoStep(c, t + k * 1e-3, 1e-3, fmi2True);
            fmi2GetReal(c, vr, MW_NVARS < 4 ? (size_t)MW_NVARS : 4, x);
        } else {
            refused++;
            if (!logged) silent++;
        }
        fmi2FreeInstance(c);
    }
    printf("cases %ld accepted %ld refused %ld silent %ld\n", cases, accepted, refused, silent);
    return 0;
}
