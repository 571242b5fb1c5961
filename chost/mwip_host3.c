/*
 * mwip_host3: the FMI 3.0 twin of mwip_host, kept small: the MWIP plant FMU and one
 * controller FMU (FMI 3.0 co-simulation, build/fmus/fmi3/) loaded through the plain FMI 3.0
 * C API (dlopen/dlsym) and coupled like mwip_fmi.cosim.master's Gauss-Seidel loop.
 *
 * Usage: mwip_host3 [--stop T] [--step H] [--repeat N] [--out FILE] PLANT_DIR CONTROLLER_DIR
 *   PLANT_DIR, CONTROLLER_DIR   extracted FMU folders
 *   --stop T (default 2), --step H (default 1e-3)
 *   --repeat N    run N times in this process, each time loading the libraries, instantiating,
 *                 simulating, freeing and unloading them (dlclose), as a tool's second run does;
 *                 every run must give the same numbers (else exit 1)
 *   --out FILE    CSV of time, plant th_b, dth_w and controller tau (default: stdout)
 *
 * Coupling: the controller's inputs th_w, th_b, dth_w, dth_b come from the plant's *_meas
 * outputs, its tau drives the plant's tau.  Exit status (as mwip_host and every mwip-fmi
 * command): 0 completed, 1 bad input (a missing folder, a .fmu file not extracted, an FMU that
 * cannot load or initialise, runs that differ), 2 usage error (the command line), 3 stopped
 * early (a step was discarded or set terminateSimulation: the body fell; the CSV holds the rows
 * up to that step).  Not linked with libpython.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "fmi3FunctionTypes.h"

#define NMEAS 4
static const char *MEAS[NMEAS] = {"th_w", "th_b", "dth_w", "dth_b"};

typedef struct {
    const char *role, *dir;
    char *md, *model, *token;
    void *lib;
    fmi3Instance c;
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3TerminateTYPE *terminate;
    fmi3DoStepTYPE *do_step;
    fmi3GetFloat64TYPE *get;
    fmi3SetFloat64TYPE *set;
} Fmu;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    static const char *names[] = {"OK", "Warning", "Discard", "Error", "Fatal"};
    if (status != fmi3OK)
        fprintf(stderr, "mwip_host3: %s [%s] %s: %s\n", (const char *)env,
                status <= fmi3Fatal ? names[status] : "?", category ? category : "", message ? message : "");
}

static char *slurp(const char *path)
{
    FILE *f = fopen(path, "rb");
    long n;
    char *buf;
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    n = ftell(f);
    rewind(f);
    buf = malloc((size_t)n + 1);
    if (buf && fread(buf, 1, (size_t)n, f) != (size_t)n) {
        free(buf);
        buf = NULL;
    }
    if (buf)
        buf[n] = 0;
    fclose(f);
    return buf;
}

/* The value of attribute `attr` after position `from` in the XML text (malloc'd), or NULL. */
static char *attribute(const char *from, const char *attr)
{
    char key[128];
    const char *p, *q;
    char *out;
    snprintf(key, sizeof key, " %s=\"", attr);
    p = strstr(from, key);
    if (!p)
        return NULL;
    p += strlen(key);
    q = strchr(p, '"');
    if (!q)
        return NULL;
    out = malloc((size_t)(q - p) + 1);
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = 0;
    return out;
}

/* The value reference of the variable `name` (scalars only), or -1. */
static long vr_of(const Fmu *f, const char *name)
{
    char key[160], *v;
    const char *p;
    long vr;
    snprintf(key, sizeof key, " name=\"%s\"", name);
    p = strstr(f->md, key);
    if (!p)
        return -1;
    v = attribute(p, "valueReference");
    vr = v ? strtol(v, NULL, 10) : -1;
    free(v);
    return vr;
}

static int load(Fmu *f)
{
    char path[4096];
#if defined(__aarch64__)
    snprintf(path, sizeof path, "%s/binaries/aarch64-linux/%s.so", f->dir, f->model);
#else
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", f->dir, f->model);
#endif
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "mwip_host3: %s: %s\n", f->role, dlerror());
        return -1;
    }
#define SYM(field, name)                                                                                           \
    if (!(*(void **)&f->field = dlsym(f->lib, name))) {                                                            \
        fprintf(stderr, "mwip_host3: %s: %s is missing\n", f->role, name);                                         \
        return -1;                                                                                                 \
    }
    SYM(instantiate, "fmi3InstantiateCoSimulation");
    SYM(free_instance, "fmi3FreeInstance");
    SYM(enter_init, "fmi3EnterInitializationMode");
    SYM(exit_init, "fmi3ExitInitializationMode");
    SYM(terminate, "fmi3Terminate");
    SYM(do_step, "fmi3DoStep");
    SYM(get, "fmi3GetFloat64");
    SYM(set, "fmi3SetFloat64");
#undef SYM
    snprintf(path, sizeof path, "%s/resources/", f->dir);
    f->c = f->instantiate(f->role, f->token, path, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0,
                          (fmi3InstanceEnvironment)f->role, logger, NULL);
    if (!f->c) {
        fprintf(stderr, "mwip_host3: %s: fmi3InstantiateCoSimulation failed\n", f->role);
        return -1;
    }
    if (f->enter_init(f->c, fmi3False, 0.0, 0.0, fmi3False, 0.0) > fmi3Warning ||
        f->exit_init(f->c) > fmi3Warning) {
        fprintf(stderr, "mwip_host3: %s: initialization failed\n", f->role);
        return -1;
    }
    return 0;
}

static void unload(Fmu *f)
{
    if (f->c) {
        f->terminate(f->c);
        f->free_instance(f->c);
        f->c = NULL;
    }
    if (f->lib && dlclose(f->lib) != 0)
        fprintf(stderr, "mwip_host3: %s: dlclose failed: %s\n", f->role, dlerror());
    f->lib = NULL;
}

/* One run: rows of (t, th_b, dth_w, tau); returns the number of rows, or -1 (error) / -3 (a step
 * discarded, or terminateSimulation: the body fell), the rows up to that step in *kept. */
static long run(Fmu *plant, Fmu *ctrl, double stop, double h, double *rows, long *kept)
{
    fmi3ValueReference meas[NMEAS], in[NMEAS], vtau, ptau, out2[2];
    fmi3Float64 y[NMEAS], tau, st[2];
    fmi3Boolean event, term, early;
    fmi3Float64 last;
    long n = (long)(stop / h + 0.5), k, rc = 0;
    int i;
    if (load(plant) || load(ctrl)) {
        rc = -1;
        goto done;
    }
    for (i = 0; i < NMEAS; i++) {
        char name[32];
        snprintf(name, sizeof name, "%s_meas", MEAS[i]);
        meas[i] = (fmi3ValueReference)vr_of(plant, name);
        in[i] = (fmi3ValueReference)vr_of(ctrl, MEAS[i]);
    }
    vtau = (fmi3ValueReference)vr_of(ctrl, "tau");
    ptau = (fmi3ValueReference)vr_of(plant, "tau");
    out2[0] = (fmi3ValueReference)vr_of(plant, "th_b");
    out2[1] = (fmi3ValueReference)vr_of(plant, "dth_w");
    for (k = 0; k <= n; k++) {
        double t = k * h; /* communication points t0 + k h, never an accumulated sum */
        if (plant->get(plant->c, meas, NMEAS, y, NMEAS) > fmi3Warning ||
            ctrl->set(ctrl->c, in, NMEAS, y, NMEAS) > fmi3Warning ||
            ctrl->get(ctrl->c, &vtau, 1, &tau, 1) > fmi3Warning ||
            plant->set(plant->c, &ptau, 1, &tau, 1) > fmi3Warning ||
            plant->get(plant->c, out2, 2, st, 2) > fmi3Warning) {
            rc = -1;
            goto done;
        }
        rows[3 * k] = t, rows[3 * k + 1] = st[0], rows[3 * k + 2] = st[1];
        rows[3 * (n + 1) + k] = tau;
        rc = *kept = k + 1;
        if (k == n)
            break;
        /* FMI 3.0 section 4.2.1: terminateSimulation ends the run after this step (the plant's
         * fall is fmi3OK with it), as a discarded step does */
        if (plant->do_step(plant->c, t, h, fmi3True, &event, &term, &early, &last) > fmi3Warning || term ||
            ctrl->do_step(ctrl->c, t, h, fmi3True, &event, &term, &early, &last) > fmi3Warning || term) {
            rc = -3;
            goto done;
        }
    }
done:
    unload(ctrl);
    unload(plant);
    return rc;
}

static int describe(Fmu *f)
{
    char path[4096];
    struct stat st;
    if (stat(f->dir, &st) != 0) {
        fprintf(stderr, "mwip_host3: %s: %s: no such FMU folder\n", f->role, f->dir);
        return -1;
    }
    if (!S_ISDIR(st.st_mode)) { /* a .fmu archive: this small host does not unzip (mwip_host does) */
        fprintf(stderr, "mwip_host3: %s: %s is a file; mwip_host3 needs an extracted FMU folder "
                        "(unzip %s -d FOLDER, then pass FOLDER)\n", f->role, f->dir, f->dir);
        return -1;
    }
    snprintf(path, sizeof path, "%s/modelDescription.xml", f->dir);
    f->md = slurp(path);
    if (!f->md || !strstr(f->md, "fmiVersion=\"3.0\"")) {
        fprintf(stderr, "mwip_host3: %s: %s is not an FMI 3.0 model description\n", f->role, path);
        return -1;
    }
    f->token = attribute(f->md, "instantiationToken");
    f->model = attribute(strstr(f->md, "<CoSimulation"), "modelIdentifier");
    return f->token && f->model ? 0 : -1;
}

int main(int argc, char **argv)
{
    Fmu plant = {.role = "plant"}, ctrl = {.role = "controller"};
    double stop = 2.0, h = 1e-3, *rows = NULL, *first = NULL;
    long repeat = 1, n, r, got = 0, k;
    const char *out = NULL;
    int i, status = 0;
    FILE *fp;
    for (i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--stop") && i + 1 < argc)
            stop = strtod(argv[++i], NULL);
        else if (!strcmp(argv[i], "--step") && i + 1 < argc)
            h = strtod(argv[++i], NULL);
        else if (!strcmp(argv[i], "--repeat") && i + 1 < argc)
            repeat = strtol(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--out") && i + 1 < argc)
            out = argv[++i];
        else if (!plant.dir)
            plant.dir = argv[i];
        else if (!ctrl.dir)
            ctrl.dir = argv[i];
        else
            plant.dir = NULL, i = argc; /* too many operands */
    }
    if (!plant.dir || !ctrl.dir || !(h > 0) || !(stop > 0) || repeat < 1 || repeat > 1000) {
        fprintf(stderr, "usage: mwip_host3 [--stop T] [--step H] [--repeat N] [--out FILE] PLANT_DIR CONTROLLER_DIR\n"
                        "exit codes: 0 completed, 1 bad input (a message says which), 2 usage error,\n"
                        "            3 stopped early (a step was discarded or asked to terminate: the body fell)\n");
        return 2;
    }
    if (describe(&plant) || describe(&ctrl))
        return 1;
    n = (long)(stop / h + 0.5);
    rows = calloc((size_t)(n + 1) * 4, sizeof *rows);
    first = calloc((size_t)(n + 1) * 4, sizeof *first);
    for (r = 0; r < repeat && status == 0; r++) {
        long kept = 0;
        got = run(&plant, &ctrl, stop, h, rows, &kept);
        if (got < 0)
            status = got == -3 ? 3 : 1;
        if (got == -3)
            got = kept; /* the rows up to the fall are written */
        else if (r == 0)
            memcpy(first, rows, (size_t)(n + 1) * 4 * sizeof *rows);
        else if (memcmp(first, rows, (size_t)(n + 1) * 4 * sizeof *rows) != 0) {
            fprintf(stderr, "mwip_host3: run %ld differs from run 1\n", r + 1);
            status = 1;
        }
    }
    fp = out ? fopen(out, "w") : stdout;
    if (!fp) {
        perror(out);
        return 1;
    }
    fprintf(fp, "time,plant.th_b,plant.dth_w,controller.tau\n");
    for (k = 0; k < got; k++)
        fprintf(fp, "%.17g,%.17g,%.17g,%.17g\n", rows[3 * k], rows[3 * k + 1], rows[3 * k + 2], rows[3 * (n + 1) + k]);
    if (out)
        fclose(fp);
    free(rows), free(first);
    free(plant.md), free(plant.model), free(plant.token), free(ctrl.md), free(ctrl.model), free(ctrl.token);
    return status;
}
