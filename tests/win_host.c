/*
 * win_host.c: the smallest Windows FMI host, for the tests (cross-compiled with mingw-w64, run
 * under wine).  It does what a tool such as Simulink does with a co-simulation FMU's DLL:
 * LoadLibrary, instantiate, free the instance, FreeLibrary, and again (a second run).
 *
 *   win_host.exe 2|3 <dll> <resource location> <guid / instantiation token> <runs>
 *
 * Every log message goes to stdout as "log <status> [<category>] <message>", each run's outcome as
 * "run <n>: instantiated" or "run <n>: instantiation failed".  Exit status: 0 if every run
 * instantiated, 3 if an instantiation failed (and every run completed), 2 for bad use or a DLL
 * that does not load; a crash is none of these.
 *
 * To step (tests/test_binaries.py compares a standalone FMU's win64 DLL under wine with its
 * linux64 library in the same source compiled natively), up to two FMUs in a Gauss-Seidel loop:
 *
 *   win_host 2|3 <dll> <resources> <token> <runs> <t_stop> <h> <sets> <outs>
 *            [<dll2> <resources2> <token2> <sets2> <outs2> <connections>]
 *
 * <sets>: "vr=value,..." Real (Float64) values set after instantiation, "-" for none; <outs>:
 * "vr,..." the Real outputs written each communication point; <connections>: "1:vr>2:vr,..."
 * copied in that order at each communication point before the outputs are written and each FMU
 * steps (FMU 1, then FMU 2).  Each row: "row <t>,<outs of 1>,<outs of 2>" with %.17g; a step that
 * is not OK (a fall) ends the run with "stop <t> <status>".
 */
#include "host_platform.h"

/* One run: load, instantiate, free, unload.  1 if it instantiated, 0 if not, -1 if the DLL or a
 * function is missing. */
static int run(int version, const char *dll, const char *resources, const char *token)
{
    HMODULE lib = LoadLibraryA(dll);
    int ok = 0;
    if (!lib) {
        printf("cannot load %s (error %lu)\n", dll, (unsigned long)GetLastError());
        return -1;
    }
    if (version == 2) {
        fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)(void (*)(void))GetProcAddress(lib, "fmi2Instantiate");
        fmi2FreeInstanceTYPE *free_inst =
            (fmi2FreeInstanceTYPE *)(void (*)(void))GetProcAddress(lib, "fmi2FreeInstance");
        fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
        fmi2Component c;
        if (!inst || !free_inst) {
            FreeLibrary(lib);
            return -1;
        }
        c = inst("instance", fmi2CoSimulation, token, resources, &cb, fmi2False, fmi2True);
        ok = c != NULL;
        if (c)
            free_inst(c);
    } else {
        fmi3InstantiateCoSimulationTYPE *inst =
            (fmi3InstantiateCoSimulationTYPE *)(void (*)(void))GetProcAddress(lib, "fmi3InstantiateCoSimulation");
        fmi3FreeInstanceTYPE *free_inst =
            (fmi3FreeInstanceTYPE *)(void (*)(void))GetProcAddress(lib, "fmi3FreeInstance");
        fmi3Instance c;
        if (!inst || !free_inst) {
            FreeLibrary(lib);
            return -1;
        }
        c = inst("instance", token, resources, fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0, NULL, logger3,
                 NULL);
        ok = c != NULL;
        if (c)
            free_inst(c);
    }
    FreeLibrary(lib);
    return ok;
}

/* -- stepping ------------------------------------------------------------------------------ */

#define MAXV 64
#define SYM(lib, type, name) ((type *)(void (*)(void))GetProcAddress((lib), (name)))

typedef struct {
    HMODULE lib;
    void *c;
    unsigned int set_vr[MAXV], out_vr[MAXV];
    double set_v[MAXV];
    int nset, nout;
} slave;

static int parse_sets(slave *s, const char *text)
{
    const char *p = text;
    s->nset = 0;
    if (strcmp(text, "-") == 0)
        return 1;
    while (*p && s->nset < MAXV) {
        char *end;
        s->set_vr[s->nset] = (unsigned int)strtoul(p, &end, 10);
        if (*end != '=')
            return 0;
        s->set_v[s->nset++] = strtod(end + 1, &end);
        p = *end == ',' ? end + 1 : end;
    }
    return 1;
}

static int parse_outs(slave *s, const char *text)
{
    const char *p = text;
    s->nout = 0;
    while (*p && s->nout < MAXV) {
        char *end;
        s->out_vr[s->nout++] = (unsigned int)strtoul(p, &end, 10);
        if (end == p)
            return 0;
        p = *end == ',' ? end + 1 : end;
    }
    return s->nout > 0;
}

static int get(int version, slave *s, const unsigned int *vr, int n, double *v)
{
    if (version == 2)
        return SYM(s->lib, fmi2GetRealTYPE, "fmi2GetReal")(s->c, vr, (size_t)n, v);
    return SYM(s->lib, fmi3GetFloat64TYPE, "fmi3GetFloat64")(s->c, vr, (size_t)n, v, (size_t)n);
}

static int set(int version, slave *s, const unsigned int *vr, int n, const double *v)
{
    if (version == 2)
        return SYM(s->lib, fmi2SetRealTYPE, "fmi2SetReal")(s->c, vr, (size_t)n, v);
    return SYM(s->lib, fmi3SetFloat64TYPE, "fmi3SetFloat64")(s->c, vr, (size_t)n, v, (size_t)n);
}

/* Load, instantiate, set, initialize one FMU; 0 if any of it failed. */
static int start(int version, slave *s, const char *dll, const char *resources, const char *token, double t_stop)
{
    static fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
    if (!(s->lib = LoadLibraryA(dll))) {
        printf("cannot load %s (error %lu)\n", dll, (unsigned long)GetLastError());
        return 0;
    }
    if (version == 2)
        s->c = SYM(s->lib, fmi2InstantiateTYPE, "fmi2Instantiate")("instance", fmi2CoSimulation, token, resources,
                                                                   &cb, fmi2False, fmi2False);
    else
        s->c = SYM(s->lib, fmi3InstantiateCoSimulationTYPE, "fmi3InstantiateCoSimulation")(
            "instance", token, resources, fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0, NULL, logger3, NULL);
    if (!s->c || (s->nset && set(version, s, s->set_vr, s->nset, s->set_v) != 0))
        return 0;
    if (version == 2)
        return SYM(s->lib, fmi2SetupExperimentTYPE, "fmi2SetupExperiment")(s->c, fmi2False, 0, 0, fmi2True, t_stop)
                   == fmi2OK &&
               SYM(s->lib, fmi2EnterInitializationModeTYPE, "fmi2EnterInitializationMode")(s->c) == fmi2OK &&
               SYM(s->lib, fmi2ExitInitializationModeTYPE, "fmi2ExitInitializationMode")(s->c) == fmi2OK;
    return SYM(s->lib, fmi3EnterInitializationModeTYPE, "fmi3EnterInitializationMode")(s->c, fmi3False, 0, 0,
                                                                                        fmi3True, t_stop) == fmi3OK &&
           SYM(s->lib, fmi3ExitInitializationModeTYPE, "fmi3ExitInitializationMode")(s->c) == fmi3OK;
}

static int step(int version, slave *s, double t, double h)
{
    fmi3Boolean event, terminate = fmi3False, early;
    fmi3Float64 last;
    int st;
    if (version == 2)
        return SYM(s->lib, fmi2DoStepTYPE, "fmi2DoStep")(s->c, t, h, fmi2True);
    st = SYM(s->lib, fmi3DoStepTYPE, "fmi3DoStep")(s->c, t, h, fmi3True, &event, &terminate, &early, &last);
    return st == fmi3OK && terminate ? fmi3Discard : st;
}

static void stop(int version, slave *s)
{
    if (s->c && version == 2) {
        SYM(s->lib, fmi2TerminateTYPE, "fmi2Terminate")(s->c);
        SYM(s->lib, fmi2FreeInstanceTYPE, "fmi2FreeInstance")(s->c);
    } else if (s->c) {
        SYM(s->lib, fmi3TerminateTYPE, "fmi3Terminate")(s->c);
        SYM(s->lib, fmi3FreeInstanceTYPE, "fmi3FreeInstance")(s->c);
    }
    if (s->lib)
        FreeLibrary(s->lib);
    s->lib = NULL, s->c = NULL;
}

/* One stepping run over argv (see the top of the file); 1 if it completed (a fall included). */
static int simulate(int version, int n, char **argv)
{
    slave s[2];
    int from[MAXV], to[MAXV], vr_from[MAXV], vr_to[MAXV], nconn = 0, i, k, ok = 1;
    double t_stop = strtod(argv[5], NULL), h = strtod(argv[6], NULL);
    long steps = (long)(t_stop / h + 0.5);
    memset(s, 0, sizeof s);
    for (i = 0; i < n; i++) {
        char **a = i == 0 ? argv : argv + 9;
        if (!parse_sets(&s[i], i == 0 ? a[7] : a[3]) || !parse_outs(&s[i], i == 0 ? a[8] : a[4])) {
            fprintf(stderr, "bad sets or outs\n");
            return 0;
        }
    }
    if (n == 2) {
        const char *p = argv[14];
        while (*p && nconn < MAXV) {
            char *end;
            from[nconn] = (int)strtol(p, &end, 10) - 1;
            vr_from[nconn] = (int)strtol(end + 1, &end, 10);
            to[nconn] = (int)strtol(end + 1, &end, 10) - 1;
            vr_to[nconn++] = (int)strtol(end + 1, &end, 10);
            p = *end == ',' ? end + 1 : end;
        }
    }
    for (i = 0; i < n && ok; i++)
        ok = i == 0 ? start(version, &s[0], argv[1], argv[2], argv[3], t_stop)
                    : start(version, &s[1], argv[9], argv[10], argv[11], t_stop);
    for (k = 0; ok && k <= steps; k++) {
        double t = k * h, v[MAXV];
        int status = 0;
        for (i = 0; i < nconn && ok; i++) {
            unsigned int a = (unsigned int)vr_from[i], b = (unsigned int)vr_to[i];
            ok = get(version, &s[from[i]], &a, 1, v) == 0 && set(version, &s[to[i]], &b, 1, v) == 0;
        }
        printf("row %.17g", t);
        for (i = 0; i < n && ok; i++) {
            int j;
            ok = get(version, &s[i], s[i].out_vr, s[i].nout, v) == 0;
            for (j = 0; j < s[i].nout; j++)
                printf(",%.17g", v[j]);
        }
        printf("\n");
        for (i = 0; i < n && ok && k < steps && !status; i++)
            status = step(version, &s[i], t, h);
        if (status) {
            printf("stop %.17g %d\n", t + h, status);
            break;
        }
    }
    fflush(stdout);
    for (i = 0; i < n; i++)
        stop(version, &s[i]);
    return ok;
}

int main(int argc, char **argv)
{
    int version, runs, i, failed = 0;
    if ((argc != 6 && argc != 10 && argc != 16) || (argv[1][0] != '2' && argv[1][0] != '3') ||
        (runs = atoi(argv[5])) < 1) {
        fprintf(stderr, "usage: win_host 2|3 <dll> <resource location> <guid> <runs> "
                        "[<t_stop> <h> <sets> <outs> [<dll2> <resources2> <token2> <sets2> <outs2> <connections>]]\n");
        return 2;
    }
    version = argv[1][0] - '0';
    for (i = 1; i <= runs; i++) {
        int r = argc == 6 ? run(version, argv[2], argv[3], argv[4])
                          : simulate(version, argc == 10 ? 1 : 2, argv + 1);
        if (r < 0)
            return 2;
        printf("run %d: %s\n", i, r ? "instantiated" : "instantiation failed");
        fflush(stdout);
        failed |= !r;
    }
    return failed ? 3 : 0;
}
