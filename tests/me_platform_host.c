/*
 * me_platform_host.c: a small Model Exchange host for the tests, the same source built for every
 * platform the standalone FMUs ship a binary for that can run here (natively for linux64, with
 * mingw-w64 for win64 under wine, with aarch64-linux-gnu-gcc for aarch64 under qemu-user), so that
 * one FMU's libraries can be compared on the same calls (tests/test_binaries.py,
 * tests/test_platforms.py).  It is tests/me_host.py's integrator in C, written from the FMI
 * standard's Model Exchange pseudo-code:
 *
 *   me_platform_host 2|3 <library> <guid / instantiation token> <nx> <nz> <runs> <t_stop> <h> <sets>
 *                    <outs> <knowns> <unknowns> <jac_every>
 *
 * <nx>, <nz>: the numbers of continuous states and event indicators (the model description's; an
 * FMI 3.0 FMU is asked too, and must agree);
 * <sets>: start values set after instantiation, "-" for none: "r<vr>=<value>" Real (Float64),
 * "i<vr>=<value>" Integer (Int32), "b<vr>=<0|1>" Boolean, comma-separated; <outs>: the Real
 * (Float64) value references written in each row after the states, derivatives and event
 * indicators; <knowns>, <unknowns>: the value references of the directional derivatives, "-" for
 * none; <jac_every>: every how many grid steps the Jacobian d unknowns / d knowns is written.
 *
 * Per run: instantiate (FMI 2.0: fmi2ModelExchange; FMI 3.0: fmi3InstantiateModelExchange), set,
 * initialize, the event iteration, Continuous-Time Mode; then classical RK4 with the fixed step
 * <h> (fmiXSetTime, fmiXSetContinuousStates, fmiXGetDerivatives per stage), each step cut at the
 * next time event (nextEventTime); after each step fmiXCompletedIntegratorStep, and a sign change
 * of an event indicator is a state event, located by bisection on the step (at most MAX_BISECT
 * halvings, to EVENT_TOL) at the first point past it.  At a time or state event: Event Mode, the
 * event iteration, the states read again if they changed, and the run ends where the FMU asks to
 * terminate.  Lines written (numbers with %.17g):
 *
 *   row <t>,<states>,<derivatives>,<event indicators>,<outs>   at the start and after every step
 *   event <t> time|state                                        at each event
 *   jac <t>,<column of known 1>,...                             every <jac_every> grid steps
 *   stop <t> terminate                                          where the FMU asked to terminate
 *   run <n>: completed | run <n>: failed                       after each run
 *   log <status> [<category>] <message>                         every message of the FMU
 *
 * Exit status: 0 if every run completed (a termination requested by the FMU included), 3 if an
 * FMI call failed (the line "failed <function> <status>" says which), 2 for bad use or a library
 * that does not load.  Bounded: at most MAXN states, event indicators, outputs and knowns, 1e7
 * steps, MAX_EVENTS_PER_STEP events per step, a time event never at or before the current time.
 */
#include <math.h>

#include "host_platform.h"

#define MAXN 64
#define MAX_BISECT 64
#define MAX_EVENTS_PER_STEP 64 /* a bound on the loop: events (and the steps they cut) per step on average */
#define EVENT_TOL 1e-12 /* s: the width to which a state event is located (tests/me_host.py EVENT_TOL) */
#define SYM(type, name) ((type *)(void (*)(void))GetProcAddress(lib, (name)))

static HMODULE lib;
static void *inst;
static int version;
static size_t nx, nz;

/* a call's status: 0 (OK) or 1 (Warning) go on, anything else ends the run */
static int ok(int status, const char *fn) {
    if (status == 0 || status == 1) return 1;
    printf("failed %s %d\n", fn, status);
    return 0;
}

/* -- the FMI calls, one name for both versions ------------------------------------------------ */

static int set_time(double t) {
    return version == 2 ? ok(SYM(fmi2SetTimeTYPE, "fmi2SetTime")(inst, t), "fmi2SetTime")
                        : ok(SYM(fmi3SetTimeTYPE, "fmi3SetTime")(inst, t), "fmi3SetTime");
}

static int set_states(const double *x) {
    return version == 2
               ? ok(SYM(fmi2SetContinuousStatesTYPE, "fmi2SetContinuousStates")(inst, x, nx), "fmi2SetContinuousStates")
               : ok(SYM(fmi3SetContinuousStatesTYPE, "fmi3SetContinuousStates")(inst, x, nx), "fmi3SetContinuousStates");
}

static int get_states(double *x) {
    return version == 2
               ? ok(SYM(fmi2GetContinuousStatesTYPE, "fmi2GetContinuousStates")(inst, x, nx), "fmi2GetContinuousStates")
               : ok(SYM(fmi3GetContinuousStatesTYPE, "fmi3GetContinuousStates")(inst, x, nx), "fmi3GetContinuousStates");
}

static int get_derivatives(double *dx) {
    return version == 2 ? ok(SYM(fmi2GetDerivativesTYPE, "fmi2GetDerivatives")(inst, dx, nx), "fmi2GetDerivatives")
                        : ok(SYM(fmi3GetContinuousStateDerivativesTYPE, "fmi3GetContinuousStateDerivatives")(inst, dx, nx),
                             "fmi3GetContinuousStateDerivatives");
}

static int get_indicators(double *z) {
    if (nz == 0) return 1;
    return version == 2 ? ok(SYM(fmi2GetEventIndicatorsTYPE, "fmi2GetEventIndicators")(inst, z, nz), "fmi2GetEventIndicators")
                        : ok(SYM(fmi3GetEventIndicatorsTYPE, "fmi3GetEventIndicators")(inst, z, nz), "fmi3GetEventIndicators");
}

static int get_real(const unsigned *vr, size_t n, double *v) {
    if (n == 0) return 1;
    return version == 2 ? ok(SYM(fmi2GetRealTYPE, "fmi2GetReal")(inst, vr, n, v), "fmi2GetReal")
                        : ok(SYM(fmi3GetFloat64TYPE, "fmi3GetFloat64")(inst, vr, n, v, n), "fmi3GetFloat64");
}

static int directional(const unsigned *unknown, size_t nu, const unsigned *known, size_t nk, const double *seed,
                       double *out) {
    return version == 2 ? ok(SYM(fmi2GetDirectionalDerivativeTYPE, "fmi2GetDirectionalDerivative")(
                                 inst, unknown, nu, known, nk, seed, out), "fmi2GetDirectionalDerivative")
                        : ok(SYM(fmi3GetDirectionalDerivativeTYPE, "fmi3GetDirectionalDerivative")(
                                 inst, unknown, nu, known, nk, seed, nk, out, nu), "fmi3GetDirectionalDerivative");
}

static int mode(int event) {
    if (version == 2)
        return event ? ok(SYM(fmi2EnterEventModeTYPE, "fmi2EnterEventMode")(inst), "fmi2EnterEventMode")
                     : ok(SYM(fmi2EnterContinuousTimeModeTYPE, "fmi2EnterContinuousTimeMode")(inst),
                          "fmi2EnterContinuousTimeMode");
    return event ? ok(SYM(fmi3EnterEventModeTYPE, "fmi3EnterEventMode")(inst), "fmi3EnterEventMode")
                 : ok(SYM(fmi3EnterContinuousTimeModeTYPE, "fmi3EnterContinuousTimeMode")(inst),
                      "fmi3EnterContinuousTimeMode");
}

/* The event iteration (in Event Mode): at most MAXN rounds.  1 if it completed; *terminate,
 * *changed (the continuous states jumped), *next_defined and *next as the FMU says. */
static int event_iteration(int *terminate, int *changed, int *next_defined, double *next) {
    *changed = 0;
    for (int round = 0; round < MAXN; round++) {
        int needed;
        if (version == 2) {
            fmi2EventInfo info;
            memset(&info, 0, sizeof info);
            if (!ok(SYM(fmi2NewDiscreteStatesTYPE, "fmi2NewDiscreteStates")(inst, &info), "fmi2NewDiscreteStates"))
                return 0;
            needed = info.newDiscreteStatesNeeded, *terminate = info.terminateSimulation;
            *changed |= info.valuesOfContinuousStatesChanged;
            *next_defined = info.nextEventTimeDefined, *next = info.nextEventTime;
        } else {
            fmi3Boolean need = fmi3False, term = fmi3False, nominals = fmi3False, values = fmi3False, defined = fmi3False;
            fmi3Float64 t_next = 0.0;
            if (!ok(SYM(fmi3UpdateDiscreteStatesTYPE, "fmi3UpdateDiscreteStates")(inst, &need, &term, &nominals, &values,
                                                                                  &defined, &t_next),
                    "fmi3UpdateDiscreteStates"))
                return 0;
            needed = need, *terminate = term, *changed |= values, *next_defined = defined, *next = t_next;
        }
        if (*terminate || !needed) return 1;
    }
    printf("failed event iteration: still not settled after %d rounds\n", MAXN);
    return 0;
}

/* -- the arguments ---------------------------------------------------------------------------- */

typedef struct {
    char kind[MAXN];
    unsigned vr[MAXN];
    double value[MAXN];
    int n;
} sets_t;

static int parse_sets(sets_t *s, const char *text) {
    const char *p = text;
    s->n = 0;
    if (strcmp(text, "-") == 0) return 1;
    while (*p) {
        char *end;
        if (s->n >= MAXN || (*p != 'r' && *p != 'i' && *p != 'b')) return 0;
        s->kind[s->n] = *p;
        s->vr[s->n] = (unsigned)strtoul(p + 1, &end, 10);
        if (end == p + 1 || *end != '=') return 0;
        s->value[s->n++] = strtod(end + 1, &end);
        if (*end != ',' && *end != 0) return 0;
        p = *end == ',' ? end + 1 : end;
    }
    return 1;
}

static int parse_refs(unsigned *vr, size_t *n, const char *text) {
    const char *p = text;
    *n = 0;
    if (strcmp(text, "-") == 0) return 1;
    while (*p) {
        char *end;
        if (*n >= MAXN) return 0;
        vr[(*n)++] = (unsigned)strtoul(p, &end, 10);
        if (end == p || (*end != ',' && *end != 0)) return 0;
        p = *end == ',' ? end + 1 : end;
    }
    return 1;
}

static int apply_sets(const sets_t *s) {
    for (int i = 0; i < s->n; i++) {
        int st;
        if (s->kind[i] == 'r')
            st = version == 2 ? SYM(fmi2SetRealTYPE, "fmi2SetReal")(inst, &s->vr[i], 1, &s->value[i])
                              : SYM(fmi3SetFloat64TYPE, "fmi3SetFloat64")(inst, &s->vr[i], 1, &s->value[i], 1);
        else if (s->kind[i] == 'i') {
            int v = (int)s->value[i];
            st = version == 2 ? SYM(fmi2SetIntegerTYPE, "fmi2SetInteger")(inst, &s->vr[i], 1, &v)
                              : SYM(fmi3SetInt32TYPE, "fmi3SetInt32")(inst, &s->vr[i], 1, &v, 1);
        } else if (version == 2) {
            fmi2Boolean v = s->value[i] != 0.0;
            st = SYM(fmi2SetBooleanTYPE, "fmi2SetBoolean")(inst, &s->vr[i], 1, &v);
        } else {
            fmi3Boolean v = s->value[i] != 0.0;
            st = SYM(fmi3SetBooleanTYPE, "fmi3SetBoolean")(inst, &s->vr[i], 1, &v, 1);
        }
        if (!ok(st, "set")) return 0;
    }
    return 1;
}

/* -- one run ---------------------------------------------------------------------------------- */

typedef struct {
    const char *library, *token;
    double t_stop, h;
    sets_t sets;
    unsigned outs[MAXN], known[MAXN], unknown[MAXN];
    size_t nout, nk, nu;
    long jac_every;
} args_t;

static int row(double t, const args_t *a) {
    double x[MAXN], dx[MAXN], z[MAXN], y[MAXN];
    if (!get_states(x) || !get_derivatives(dx) || !get_indicators(z) || !get_real(a->outs, a->nout, y))
        return 0;
    printf("row %.17g", t);
    for (size_t i = 0; i < nx; i++) printf(",%.17g", x[i]);
    for (size_t i = 0; i < nx; i++) printf(",%.17g", dx[i]);
    for (size_t i = 0; i < nz; i++) printf(",%.17g", z[i]);
    for (size_t i = 0; i < a->nout; i++) printf(",%.17g", y[i]);
    printf("\n");
    return 1;
}

/* the Jacobian, one column per known (a unit seed each) */
static int jacobian(double t, const args_t *a) {
    double out[MAXN];
    printf("jac %.17g", t);
    for (size_t j = 0; j < a->nk; j++) {
        double seed = 1.0;
        if (!directional(a->unknown, a->nu, &a->known[j], 1, &seed, out)) return 0;
        for (size_t i = 0; i < a->nu; i++) printf(",%.17g", out[i]);
    }
    printf("\n");
    return 1;
}

static int rhs(double t, const double *x, double *dx) { return set_time(t) && set_states(x) && get_derivatives(dx); }

/* classical RK4 from (t, x0) over dt into x1 */
static int rk4(double t, const double *x0, double dt, double *x1) {
    double k1[MAXN], k2[MAXN], k3[MAXN], k4[MAXN], xs[MAXN];
    size_t i;
    if (!rhs(t, x0, k1)) return 0;
    for (i = 0; i < nx; i++) xs[i] = x0[i] + dt / 2 * k1[i];
    if (!rhs(t + dt / 2, xs, k2)) return 0;
    for (i = 0; i < nx; i++) xs[i] = x0[i] + dt / 2 * k2[i];
    if (!rhs(t + dt / 2, xs, k3)) return 0;
    for (i = 0; i < nx; i++) xs[i] = x0[i] + dt * k3[i];
    if (!rhs(t + dt, xs, k4)) return 0;
    for (i = 0; i < nx; i++) x1[i] = x0[i] + dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    return 1;
}

static int crossed(const double *z0, const double *z1) {
    for (size_t i = 0; i < nz; i++)
        if ((z0[i] > 0 && z1[i] <= 0) || (z0[i] < 0 && z1[i] >= 0)) return 1;
    return 0;
}

/* the state x1 at time t (RK4 from x0 at now), set in the FMU, and its event indicators */
static int put(double now, const double *x0, double t, double *x1, double *z1) {
    return rk4(now, x0, t - now, x1) && set_time(t) && set_states(x1) && get_indicators(z1);
}

static int simulate(const args_t *a) {
    static fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
    double x0[MAXN], x1[MAXN], z0[MAXN], z1[MAXN], now = 0.0, next = 0.0;
    int terminate = 0, changed = 0, next_defined = 0, result = 0;
    long k = 0, steps = (long)(a->t_stop / a->h + 0.5), iterations = 0;
    if (!(lib = LoadLibraryA(a->library))) {
        printf("cannot load %s (error %lu)\n", a->library, (unsigned long)GetLastError());
        return -1;
    }
    if (version == 2) {
        inst = SYM(fmi2InstantiateTYPE, "fmi2Instantiate")("me", fmi2ModelExchange, a->token, "", &cb, fmi2False,
                                                          fmi2False);
    } else {
        fmi3InstantiateModelExchangeTYPE *f = SYM(fmi3InstantiateModelExchangeTYPE, "fmi3InstantiateModelExchange");
        inst = f ? f("me", a->token, "", fmi3False, fmi3False, NULL, logger3) : NULL;
    }
    if (!inst) {
        printf("failed instantiate\n");
        goto done;
    }
    if (version == 3) {
        size_t n;
        if (!ok(SYM(fmi3GetNumberOfContinuousStatesTYPE, "fmi3GetNumberOfContinuousStates")(inst, &n),
                "fmi3GetNumberOfContinuousStates"))
            goto done;
        if (n != nx) {
            printf("failed sizes: the FMU has %zu continuous states, the description %zu\n", n, nx);
            goto done;
        }
        if (!ok(SYM(fmi3GetNumberOfEventIndicatorsTYPE, "fmi3GetNumberOfEventIndicators")(inst, &n),
                "fmi3GetNumberOfEventIndicators"))
            goto done;
        if (n != nz) {
            printf("failed sizes: the FMU has %zu event indicators, the description %zu\n", n, nz);
            goto done;
        }
    }
    if (nx < 1 || nx > MAXN || nz > MAXN) {
        printf("failed sizes: %zu states, %zu event indicators (at most %d)\n", nx, nz, MAXN);
        goto done;
    }
    if (!apply_sets(&a->sets)) goto done;
    if (version == 2) {
        if (!ok(SYM(fmi2SetupExperimentTYPE, "fmi2SetupExperiment")(inst, fmi2False, 0, 0, fmi2True, a->t_stop),
                "fmi2SetupExperiment") ||
            !ok(SYM(fmi2EnterInitializationModeTYPE, "fmi2EnterInitializationMode")(inst), "fmi2EnterInitializationMode") ||
            !ok(SYM(fmi2ExitInitializationModeTYPE, "fmi2ExitInitializationMode")(inst), "fmi2ExitInitializationMode"))
            goto done;
    } else if (!ok(SYM(fmi3EnterInitializationModeTYPE, "fmi3EnterInitializationMode")(inst, fmi3False, 0, 0, fmi3True,
                                                                                        a->t_stop),
                   "fmi3EnterInitializationMode") ||
               !ok(SYM(fmi3ExitInitializationModeTYPE, "fmi3ExitInitializationMode")(inst), "fmi3ExitInitializationMode"))
        goto done;
    if (!event_iteration(&terminate, &changed, &next_defined, &next)) goto done; /* Event Mode after initialization */
    if (terminate) {
        printf("stop %.17g terminate\n", now);
        result = 1;
        goto done;
    }
    if (!mode(0) || !row(now, a) || (a->jac_every > 0 && a->nk && !jacobian(now, a))) goto done;
    while (k < steps) {
        double grid = (double)(k + 1) * a->h, target = grid, tol = 1e-12 * (fabs(grid) > 1.0 ? fabs(grid) : 1.0);
        int timed = next_defined && next <= grid + tol, state = 0;
        fmi2Boolean enter2 = fmi2False, term2 = fmi2False;
        fmi3Boolean enter3 = fmi3False, term3 = fmi3False;
        if (timed && !(next > now)) {
            printf("failed nextEventTime %.17g is not after t = %.17g\n", next, now);
            goto done;
        }
        if (++iterations > MAX_EVENTS_PER_STEP * (steps + 1)) {
            printf("failed more than %d events per step\n", MAX_EVENTS_PER_STEP);
            goto done;
        }
        if (timed) target = next;
        if (!get_states(x0) || !get_indicators(z0) || !put(now, x0, target, x1, z1)) goto done;
        if (crossed(z0, z1)) { /* bisection: the first point past the crossing */
            double lo = 0.0, hi = target - now;
            for (int it = 0; it < MAX_BISECT && hi - lo > EVENT_TOL; it++) {
                double mid = (lo + hi) / 2;
                if (!put(now, x0, now + mid, x1, z1)) goto done;
                if (crossed(z0, z1)) hi = mid;
                else lo = mid;
            }
            if (!put(now, x0, now + hi, x1, z1)) goto done;
            target = now + hi, state = 1, timed = 0;
        }
        now = target;
        if (version == 2 ? !ok(SYM(fmi2CompletedIntegratorStepTYPE, "fmi2CompletedIntegratorStep")(inst, fmi2True,
                                                                                                   &enter2, &term2),
                               "fmi2CompletedIntegratorStep")
                         : !ok(SYM(fmi3CompletedIntegratorStepTYPE, "fmi3CompletedIntegratorStep")(inst, fmi3True,
                                                                                                   &enter3, &term3),
                               "fmi3CompletedIntegratorStep"))
            goto done;
        if (term2 || term3) {
            printf("stop %.17g terminate\n", now);
            result = 1;
            goto done;
        }
        if (state || timed || enter2 || enter3) {
            printf("event %.17g %s\n", now, state ? "state" : timed ? "time" : "step");
            if (!mode(1) || !event_iteration(&terminate, &changed, &next_defined, &next)) goto done;
            if (terminate) {
                if (!row(now, a)) goto done;
                printf("stop %.17g terminate\n", now);
                result = 1;
                goto done;
            }
            if (!mode(0)) goto done;
        }
        if (!state && fabs(now - grid) <= tol) now = grid, k++; /* the grid point reached */
        if (!row(now, a)) goto done;
        if (a->jac_every > 0 && a->nk && now == grid && k % a->jac_every == 0 && !jacobian(now, a)) goto done;
    }
    result = 1;
done:
    fflush(stdout);
    if (inst) {
        if (version == 2) {
            SYM(fmi2TerminateTYPE, "fmi2Terminate")(inst);
            SYM(fmi2FreeInstanceTYPE, "fmi2FreeInstance")(inst);
        } else {
            SYM(fmi3TerminateTYPE, "fmi3Terminate")(inst);
            SYM(fmi3FreeInstanceTYPE, "fmi3FreeInstance")(inst);
        }
    }
    FreeLibrary(lib);
    lib = NULL, inst = NULL;
    return result;
}

int main(int argc, char **argv) {
    args_t a;
    int runs, failed = 0;
    long want_x, want_z;
    memset(&a, 0, sizeof a);
    if (argc != 14 || (argv[1][0] != '2' && argv[1][0] != '3') || argv[1][1] || (want_x = atol(argv[4])) < 1 ||
        want_x > MAXN || (want_z = atol(argv[5])) < 0 || want_z > MAXN || (runs = atoi(argv[6])) < 1 ||
        !parse_sets(&a.sets, argv[9]) || !parse_refs(a.outs, &a.nout, argv[10]) ||
        !parse_refs(a.known, &a.nk, argv[11]) || !parse_refs(a.unknown, &a.nu, argv[12]) ||
        !((a.t_stop = strtod(argv[7], NULL)) > 0) || !((a.h = strtod(argv[8], NULL)) > 0) || a.t_stop / a.h > 1e7) {
        fprintf(stderr, "usage: me_platform_host 2|3 <library> <token> <nx> <nz> <runs> <t_stop> <h> <sets> <outs> "
                        "<knowns> <unknowns> <jac_every>\n");
        return 2;
    }
    version = argv[1][0] - '0';
    a.library = argv[2], a.token = argv[3], a.jac_every = atol(argv[13]);
    for (int i = 1; i <= runs; i++) {
        int r;
        nx = (size_t)want_x, nz = (size_t)want_z;
        r = simulate(&a);
        if (r < 0) return 2;
        printf("run %d: %s\n", i, r ? "completed" : "failed");
        fflush(stdout);
        failed |= !r;
    }
    return failed ? 3 : 0;
}
