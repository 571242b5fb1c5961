/*
 * mwip_host: a small FMI 2.0 co-simulation master in C for the MWIP plant FMU and
 * one controller FMU (SMC1, SMC2 or LQR), loaded through the plain FMI C API
 * (dlopen/dlsym), the way any C/C++ simulation tool loads them.
 *
 * It exists to show, and to test, what a non-Python host needs for the pythonfmu
 * FMUs of this project (see docs/IMPORT_GUIDE.md and `mwip-fmi doctor`), and it
 * reproduces the Gauss-Seidel loop of mwip_fmi.cosim.master step for step, so its
 * CSV can be compared with the fmpy master's result.
 *
 * Usage: mwip_host [options] PLANT CONTROLLER
 *   PLANT, CONTROLLER   an extracted FMU folder, or a .fmu file (extracted with `unzip`
 *                       into a temporary folder that is removed at the end)
 *   --start T           start time (default: the plant's DefaultExperiment, else 0)
 *   --stop T            stop time (default: the plant's DefaultExperiment)
 *   --step H            communication step (default: the plant's DefaultExperiment)
 *   --set plant.NAME=VALUE | controller.NAME=VALUE   (repeatable) parameter or input
 *   --out FILE          CSV file (default: stdout)
 *   --record-every K    write every K-th row (and the last of a completed run), as `mwip-fmi run --record-every`
 *                       does (default 1: every row)
 *   --repeat N          run N times in this process, each time loading the libraries,
 *                       instantiating, simulating, freeing and unloading them (dlclose),
 *                       as a tool does for a second simulation; run k > 1 writes FILE.k
 *   --verbose           echo every FMU log message to stderr
 *
 * Coupling (the project's naming convention, mwip_fmi/fmu/interface.py): every Real
 * input X of the controller that has a plant output X_meas is fed from it, and the
 * controller output tau drives the plant input tau.
 *
 * Exit status (the same as every mwip-fmi command, mwip_fmi/cosim/exits.py):
 *   0 completed; 1 bad input (a missing file, a wrong name or value, FMUs that do not fit,
 *   an FMU that cannot load or initialise -- e.g. its Python runtime is missing: run
 *   `mwip-fmi doctor`); 2 usage error (the command line); 3 stopped early (the body fell or
 *   an FMU returned an error during the run: the CSV holds the rows up to that step).
 *
 * Build: see chost/Makefile (cc -I<fmpy>/c-code mwip_host.c -ldl). It is not linked
 * with libpython: a generic host is not.  The FMUs' native runtime finds Python by
 * itself; for FMUs that carry pythonfmu's binary instead, the host says what is missing.
 *
 * At the end it terminates and frees every instance and dlcloses every library, and
 * leaves with a normal exit, like a simulation tool.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <ftw.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fmi2FunctionTypes.h"

#define EXIT_FMI 1     /* bad input: the FMU cannot load, instantiate or initialise */
#define EXIT_INPUT 1   /* bad input: a file, name or value */
#define EXIT_USAGE 2   /* the command line */
#define MAX_STEPS 1e8 /* communication steps of one run, as mwip_fmi.cosim.master.MAX_STEPS */
#define EXIT_DISCARD 3 /* stopped early: an FMU discarded a step (the body fell) */
#define EXIT_STOPPED 3 /* stopped early: an FMU error during the run; rows written */
#define EXIT_PYTHON 1  /* bad input: the FMU's Python runtime is missing (the message says so) */

static const char *DOCTOR_HINT =
    "These FMUs run Python inside the host process. Their native runtime loads the Python\n"
    "recorded at build time (or the one MWIP_FMI_PYTHON names), which needs the packages the\n"
    "FMUs import (numpy); an FMU that carries pythonfmu's binary instead needs libpython\n"
    "preloaded. Run `mwip-fmi doctor` to see what this machine has and lacks.\n";

/* ------------------------------------------------------------------------------------ */

typedef struct {
    char *name;
    fmi2ValueReference vr;
    char type; /* R(eal) I(nteger) B(oolean) S(tring) E(numeration) */
    char causality[24];
} Var;

typedef struct {
    fmi2Status status;
    char *text;
} LogMsg;

typedef struct {
    const char *role; /* "plant" or "controller": instance name and --set prefix */
    char dir[PATH_MAX];
    char tmpdir[PATH_MAX]; /* non-empty when we extracted a .fmu and must remove it */
    char *xml;
    char guid[256], model_id[256];
    int has_start, has_stop, has_step;
    double def_start, def_stop, def_step;
    Var *vars;
    int nvars;
    void *lib;
    fmi2Component c;
    fmi2CallbackFunctions cb;
    int verbose;
    LogMsg *log;
    int nlog, caplog;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
} Fmu;

static const char *status_name(fmi2Status s)
{
    static const char *names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};
    return (s >= 0 && s <= 5) ? names[s] : "unknown status";
}

static void *xmalloc(size_t n)
{
    void *p = malloc(n ? n : 1);
    if (!p) {
        fprintf(stderr, "mwip_host: out of memory\n");
        exit(EXIT_FMI);
    }
    return p;
}

static char *xstrdup(const char *s)
{
    char *p = xmalloc(strlen(s) + 1);
    strcpy(p, s);
    return p;
}

/* The FMU's logger callback: messages are kept per FMU so an error report can quote the
 * FMU's own explanation (pythonfmu passes its text as "%s", message, so formatting with
 * the variadic arguments is what the standard asks and is safe). */
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    Fmu *f = (Fmu *)env;
    char buf[8192];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message ? message : "", ap);
    va_end(ap);
    if (f == NULL)
        return;
    if (f->verbose)
        fprintf(stderr, "[%s] %s %s: %s\n", instance ? instance : f->role, status_name(status),
                category ? category : "", buf);
    if (f->nlog == f->caplog) {
        f->caplog = f->caplog ? 2 * f->caplog : 16;
        f->log = realloc(f->log, (size_t)f->caplog * sizeof *f->log);
        if (!f->log) {
            fprintf(stderr, "mwip_host: out of memory\n");
            exit(EXIT_FMI);
        }
    }
    f->log[f->nlog].status = status;
    f->log[f->nlog].text = xstrdup(buf);
    f->nlog++;
}

/* Print the messages the FMU logged since mark (all of them: pythonfmu logs the Python
 * exception that made the call fail). */
static void print_log_since(const Fmu *f, int mark)
{
    int i, any = 0;
    for (i = mark; i < f->nlog; i++) {
        if (!any)
            fprintf(stderr, "  %s (%s) says:\n", f->role, f->model_id);
        any = 1;
        fprintf(stderr, "    %s: %s\n", status_name(f->log[i].status), f->log[i].text);
    }
}

static int log_mentions(const Fmu *f, int mark, const char *needle)
{
    int i;
    for (i = mark; i < f->nlog; i++)
        if (strstr(f->log[i].text, needle))
            return 1;
    return 0;
}

/* A fatal error inside the embedded interpreter (e.g. no standard library at the
 * PYTHONHOME it was given) aborts the process from inside the FMU; say why before dying. */
static void on_fatal_signal(int sig)
{
    static const char msg[] =
        "\nmwip_host: the process was killed inside an FMU call (signal from the embedded Python\n"
        "interpreter or the FMU). A wrong PYTHONHOME/PYTHONPATH or a libpython of another version\n"
        "than the packages were built for does this. Run `mwip-fmi doctor` and use its settings.\n";
    ssize_t ignored = write(2, msg, sizeof msg - 1);
    (void)ignored;
    signal(sig, SIG_DFL);
    raise(sig);
}

/* Python's start-up ends the process with exit(1) when it cannot find its standard
 * library (wrong PYTHONHOME, a libpython without its files); this is how the host still
 * says why, and removes its temporary folders. */
static const char *g_in_call = NULL;
static void cleanup_all(void);

static void on_exit_during_call(void)
{
    if (g_in_call)
        fprintf(stderr, "\nmwip_host: the process was ended inside %s (the embedded Python interpreter\n"
                        "could not start: see its message above).\n%s",
                g_in_call, DOCTOR_HINT);
    cleanup_all();
}

/* ------------------------------------------------------------------------------------ */
/* A minimal modelDescription.xml reader: start tags and their attributes, which is all
 * a co-simulation master needs (no XML library, so the host builds anywhere). */

typedef struct {
    const char *name;
    size_t name_len;
    const char *attrs; /* start of the attribute text */
    const char *end;   /* the '>' (or "/>") closing the tag */
} Tag;

/* Next start tag at or after *pos; skips comments, processing instructions, end tags. */
static int next_tag(const char **pos, Tag *tag)
{
    const char *p = *pos;
    for (;;) {
        p = strchr(p, '<');
        if (!p)
            return 0;
        if (strncmp(p, "<!--", 4) == 0) {
            p = strstr(p + 4, "-->");
            if (!p)
                return 0;
            p += 3;
            continue;
        }
        if (p[1] == '?' || p[1] == '/' || p[1] == '!') {
            p++;
            continue;
        }
        break;
    }
    tag->name = p + 1;
    tag->name_len = strcspn(tag->name, " \t\r\n/>");
    tag->attrs = tag->name + tag->name_len;
    {
        const char *q = tag->attrs;
        char quote = 0;
        for (; *q; q++) {
            if (quote) {
                if (*q == quote)
                    quote = 0;
            } else if (*q == '"' || *q == '\'') {
                quote = *q;
            } else if (*q == '>') {
                break;
            }
        }
        if (!*q)
            return 0;
        tag->end = q;
        *pos = q + 1;
    }
    return 1;
}

static int tag_is(const Tag *t, const char *name)
{
    return t->name_len == strlen(name) && strncmp(t->name, name, t->name_len) == 0;
}

static void decode_entities(char *s)
{
    static const struct {
        const char *ent;
        char c;
    } ents[] = {{"&lt;", '<'}, {"&gt;", '>'}, {"&amp;", '&'}, {"&quot;", '"'}, {"&apos;", '\''}};
    char *r = s, *w = s;
    while (*r) {
        size_t i, done = 0;
        if (*r == '&')
            for (i = 0; i < sizeof ents / sizeof ents[0]; i++)
                if (strncmp(r, ents[i].ent, strlen(ents[i].ent)) == 0) {
                    *w++ = ents[i].c;
                    r += strlen(ents[i].ent);
                    done = 1;
                    break;
                }
        if (!done)
            *w++ = *r++;
    }
    *w = 0;
}

/* Attribute `attr` of the tag into out; attributes are tokenised in order so that e.g.
 * name= never matches inside description="... name=..." or modelName=. */
static int tag_attr(const Tag *t, const char *attr, char *out, size_t n)
{
    const char *p = t->attrs;
    while (p < t->end) {
        const char *key, *val;
        size_t klen, vlen;
        char quote;
        while (p < t->end && strchr(" \t\r\n", *p))
            p++;
        key = p;
        while (p < t->end && !strchr("= \t\r\n/>", *p))
            p++;
        klen = (size_t)(p - key);
        while (p < t->end && strchr(" \t\r\n", *p))
            p++;
        if (p >= t->end || *p != '=') {
            if (klen == 0)
                p++;
            continue;
        }
        p++;
        while (p < t->end && strchr(" \t\r\n", *p))
            p++;
        if (p >= t->end || (*p != '"' && *p != '\''))
            return 0;
        quote = *p++;
        val = p;
        while (p < t->end && *p != quote)
            p++;
        vlen = (size_t)(p - val);
        p++;
        if (klen == strlen(attr) && strncmp(key, attr, klen) == 0) {
            if (vlen >= n)
                vlen = n - 1;
            memcpy(out, val, vlen);
            out[vlen] = 0;
            decode_entities(out);
            return 1;
        }
    }
    return 0;
}

static char *read_file(const char *path)
{
    FILE *fp = fopen(path, "rb");
    long n;
    char *buf;
    if (!fp)
        return NULL;
    fseek(fp, 0, SEEK_END);
    n = ftell(fp);
    fseek(fp, 0, SEEK_SET);
    buf = xmalloc((size_t)n + 1);
    if (fread(buf, 1, (size_t)n, fp) != (size_t)n) {
        fclose(fp);
        free(buf);
        return NULL;
    }
    buf[n] = 0;
    fclose(fp);
    return buf;
}

static int parse_model_description(Fmu *f)
{
    char path[PATH_MAX + 32], val[512];
    const char *pos;
    Tag t;
    int cap = 64, in_var = 0;
    snprintf(path, sizeof path, "%s/modelDescription.xml", f->dir);
    f->xml = read_file(path);
    if (!f->xml) {
        fprintf(stderr, "mwip_host: %s: cannot read %s (%s); is it an extracted FMU folder or a .fmu file?\n",
                f->role, path, strerror(errno));
        return 0;
    }
    f->vars = xmalloc((size_t)cap * sizeof *f->vars);
    pos = f->xml;
    while (next_tag(&pos, &t)) {
        if (tag_is(&t, "fmiModelDescription")) {
            if (!tag_attr(&t, "fmiVersion", val, sizeof val) || strcmp(val, "2.0") != 0) {
                fprintf(stderr, "mwip_host: %s: %s is not an FMI 2.0 model description\n", f->role, path);
                return 0;
            }
            tag_attr(&t, "guid", f->guid, sizeof f->guid);
        } else if (tag_is(&t, "CoSimulation")) {
            tag_attr(&t, "modelIdentifier", f->model_id, sizeof f->model_id);
        } else if (tag_is(&t, "DefaultExperiment")) {
            if (tag_attr(&t, "startTime", val, sizeof val))
                f->has_start = 1, f->def_start = strtod(val, NULL);
            if (tag_attr(&t, "stopTime", val, sizeof val))
                f->has_stop = 1, f->def_stop = strtod(val, NULL);
            if (tag_attr(&t, "stepSize", val, sizeof val))
                f->has_step = 1, f->def_step = strtod(val, NULL);
        } else if (tag_is(&t, "ScalarVariable")) {
            Var *v;
            if (f->nvars == cap) {
                cap *= 2;
                f->vars = realloc(f->vars, (size_t)cap * sizeof *f->vars);
                if (!f->vars)
                    return 0;
            }
            v = &f->vars[f->nvars++];
            memset(v, 0, sizeof *v);
            tag_attr(&t, "name", val, sizeof val);
            v->name = xstrdup(val);
            v->vr = tag_attr(&t, "valueReference", val, sizeof val) ? (fmi2ValueReference)strtoul(val, NULL, 10) : 0;
            if (!tag_attr(&t, "causality", v->causality, sizeof v->causality))
                strcpy(v->causality, "local"); /* the FMI 2.0 default */
            in_var = 1;
        } else if (in_var && (tag_is(&t, "Real") || tag_is(&t, "Integer") || tag_is(&t, "Boolean") ||
                              tag_is(&t, "String") || tag_is(&t, "Enumeration"))) {
            f->vars[f->nvars - 1].type = t.name[0];
            in_var = 0;
        }
    }
    if (!f->model_id[0]) {
        fprintf(stderr, "mwip_host: %s: %s declares no <CoSimulation>; a co-simulation FMU is needed\n", f->role,
                path);
        return 0;
    }
    return 1;
}

static Var *find_var(Fmu *f, const char *name)
{
    int i;
    for (i = 0; i < f->nvars; i++)
        if (strcmp(f->vars[i].name, name) == 0)
            return &f->vars[i];
    return NULL;
}

/* ------------------------------------------------------------------------------------ */
/* Extracting a .fmu (a zip file): done with the `unzip` tool rather than a zip library
 * so that the host stays one C file with no dependency beyond libc. */

static int rm_entry(const char *path, const struct stat *sb, int flag, struct FTW *ftw)
{
    (void)sb, (void)flag, (void)ftw;
    return remove(path);
}

static int extract_fmu(Fmu *f, const char *fmu)
{
    const char *tmp = getenv("TMPDIR");
    pid_t pid;
    int status;
    snprintf(f->tmpdir, sizeof f->tmpdir, "%s/mwip_host_%s_XXXXXX", tmp && *tmp ? tmp : "/tmp", f->role);
    if (!mkdtemp(f->tmpdir)) {
        fprintf(stderr, "mwip_host: %s: cannot create a temporary folder (%s)\n", f->role, strerror(errno));
        f->tmpdir[0] = 0;
        return 0;
    }
    pid = fork();
    if (pid == 0) {
        execlp("unzip", "unzip", "-q", "-o", fmu, "-d", f->tmpdir, (char *)NULL);
        _exit(127);
    }
    if (pid < 0 || waitpid(pid, &status, 0) < 0 || !WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        fprintf(stderr, "mwip_host: %s: cannot extract %s with `unzip`%s; extract it yourself and pass the folder\n",
                f->role, fmu, (pid > 0 && WIFEXITED(status) && WEXITSTATUS(status) == 127) ? " (not installed)" : "");
        return 0;
    }
    snprintf(f->dir, sizeof f->dir, "%s", f->tmpdir);
    return 1;
}

static void cleanup_fmu_dir(Fmu *f)
{
    if (f->tmpdir[0])
        nftw(f->tmpdir, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
    f->tmpdir[0] = 0;
}

/* ------------------------------------------------------------------------------------ */

#if defined(__APPLE__)
#define PLATFORM "darwin64"
#define SHLIB_EXT ".dylib"
#elif defined(__aarch64__)
#define PLATFORM "aarch64-linux" /* FMI 2.0.4 section 2.3: the FMI 3.0 tuple for non-x86 platforms */
#define SHLIB_EXT ".so"
#else
#define PLATFORM (sizeof(void *) == 8 ? "linux64" : "linux32")
#define SHLIB_EXT ".so"
#endif

static void *sym(Fmu *f, const char *name, int *ok)
{
    void *p = dlsym(f->lib, name);
    if (!p) {
        fprintf(stderr, "mwip_host: %s: %s does not export %s\n", f->role, f->model_id, name);
        *ok = 0;
    }
    return p;
}


/* Says what went wrong; a Python cause gets the doctor hint and its own exit code. */
static int python_advice(int python, const char *python_msg, const char *other_msg)
{
    if (python)
        fprintf(stderr, "mwip_host: %s\n%s", python_msg, DOCTOR_HINT);
    else
        fprintf(stderr, "mwip_host: %s\n", other_msg);
    return python ? EXIT_PYTHON : EXIT_FMI;
}

static int load_library(Fmu *f)
{
    char path[PATH_MAX * 2];
    struct stat st;
    int ok = 1;
    snprintf(path, sizeof path, "%s/binaries/%s/%s%s", f->dir, PLATFORM, f->model_id, SHLIB_EXT);
    if (stat(path, &st) != 0) {
        fprintf(stderr, "mwip_host: %s: %s has no binary for this platform (%s not found)\n", f->role,
                f->model_id, path);
        return EXIT_FMI;
    }
    /* RTLD_NOW: an unresolved symbol (the Python C API when libpython is not loaded) is
     * reported here, by name, instead of crashing at the first call that needs it. */
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        const char *err = dlerror();
        int python = err && (strstr(err, "undefined symbol: Py") || strstr(err, "undefined symbol: _Py"));
        fprintf(stderr, "mwip_host: %s: cannot load the FMU's shared library %s:\n  %s\n", f->role, path,
                err ? err : "(no reason given)");
        return python_advice(python, "the Python runtime (libpython) is not loaded in this process.",
                             "if the missing piece is Python related, run `mwip-fmi doctor`.");
    }
    f->instantiate = (fmi2InstantiateTYPE *)sym(f, "fmi2Instantiate", &ok);
    f->free_instance = (fmi2FreeInstanceTYPE *)sym(f, "fmi2FreeInstance", &ok);
    f->setup_experiment = (fmi2SetupExperimentTYPE *)sym(f, "fmi2SetupExperiment", &ok);
    f->enter_init = (fmi2EnterInitializationModeTYPE *)sym(f, "fmi2EnterInitializationMode", &ok);
    f->exit_init = (fmi2ExitInitializationModeTYPE *)sym(f, "fmi2ExitInitializationMode", &ok);
    f->terminate = (fmi2TerminateTYPE *)sym(f, "fmi2Terminate", &ok);
    f->do_step = (fmi2DoStepTYPE *)sym(f, "fmi2DoStep", &ok);
    f->get_real = (fmi2GetRealTYPE *)sym(f, "fmi2GetReal", &ok);
    f->set_real = (fmi2SetRealTYPE *)sym(f, "fmi2SetReal", &ok);
    f->set_integer = (fmi2SetIntegerTYPE *)sym(f, "fmi2SetInteger", &ok);
    f->set_boolean = (fmi2SetBooleanTYPE *)sym(f, "fmi2SetBoolean", &ok);
    return ok ? 0 : EXIT_FMI;
}

static int instantiate(Fmu *f)
{
    char real_dir[PATH_MAX], uri[PATH_MAX * 3 + 16], *w;
    const char *r;
    int mark = f->nlog;
    if (!realpath(f->dir, real_dir)) {
        fprintf(stderr, "mwip_host: %s: %s: %s\n", f->role, f->dir, strerror(errno));
        return EXIT_FMI;
    }
    /* file:// URI of the resources folder; pythonfmu 0.7 decodes only %20, so only
     * spaces are escaped (other characters are passed as they are). */
    w = uri + sprintf(uri, "file://");
    for (r = real_dir; *r; r++) {
        if (*r == ' ')
            w += sprintf(w, "%%20");
        else
            *w++ = *r;
    }
    strcpy(w, "/resources");
    f->cb.logger = logger;
    f->cb.allocateMemory = calloc;
    f->cb.freeMemory = free;
    f->cb.stepFinished = NULL;
    f->cb.componentEnvironment = f;
    g_in_call = "fmi2Instantiate";
    f->c = f->instantiate(f->role, fmi2CoSimulation, f->guid, uri, &f->cb, fmi2False, fmi2True);
    g_in_call = NULL;
    if (!f->c) {
        int py = log_mentions(f, mark, "ModuleNotFoundError") || log_mentions(f, mark, "ImportError") ||
                 log_mentions(f, mark, "No module named") || log_mentions(f, mark, "no usable Python") ||
                 log_mentions(f, mark, "needs the Python module");
        fprintf(stderr, "mwip_host: %s: fmi2Instantiate of %s failed\n", f->role, f->model_id);
        print_log_since(f, mark);
        return python_advice(py, "the embedded Python interpreter cannot import what the FMU needs.",
                             "run `mwip-fmi doctor` to check this machine's Python set-up.");
    }
    return 0;
}

/* Report a non-OK status; fmi2Warning is only shown (it is a success). */
static int check(Fmu *f, fmi2Status s, int mark, const char *what)
{
    if (s == fmi2OK)
        return 0;
    if (s == fmi2Warning) {
        if (!f->verbose) {
            fprintf(stderr, "mwip_host: %s: %s returned fmi2Warning\n", f->role, what);
            print_log_since(f, mark);
        }
        return 0;
    }
    fprintf(stderr, "mwip_host: %s: %s returned %s\n", f->role, what, status_name(s));
    print_log_since(f, mark);
    return s == fmi2Discard ? EXIT_DISCARD : EXIT_FMI;
}

static int parse_bool(const char *s, fmi2Boolean *out)
{
    if (!strcmp(s, "true") || !strcmp(s, "1"))
        return *out = fmi2True, 1;
    if (!strcmp(s, "false") || !strcmp(s, "0"))
        return *out = fmi2False, 1;
    return 0;
}

/* Set one NAME=VALUE on the FMU, with the variable's own type; only parameters and
 * inputs may be set (as in the fmpy master's --set). */
static int set_value(Fmu *f, const char *name, const char *value)
{
    Var *v = find_var(f, name);
    char *end = NULL, what[512];
    fmi2Status s;
    int mark = f->nlog;
    if (!v) {
        fprintf(stderr, "mwip_host: --set %s.%s: %s has no variable %s (see its modelDescription.xml)\n", f->role,
                name, f->model_id, name);
        return EXIT_INPUT;
    }
    if (strcmp(v->causality, "parameter") && strcmp(v->causality, "input")) {
        fprintf(stderr, "mwip_host: --set %s.%s: %s is an %s, not a parameter or input\n", f->role, name, name,
                v->causality);
        return EXIT_INPUT;
    }
    snprintf(what, sizeof what, "setting %s = %s", name, value);
    if (v->type == 'R') {
        fmi2Real x = strtod(value, &end);
        if (end == value || *end) {
            fprintf(stderr, "mwip_host: --set %s.%s=%s: not a number\n", f->role, name, value);
            return EXIT_INPUT;
        }
        s = f->set_real(f->c, &v->vr, 1, &x);
    } else if (v->type == 'I' || v->type == 'E') {
        long x = strtol(value, &end, 10);
        fmi2Integer i = (fmi2Integer)x;
        if (end == value || *end || x != (long)i) {
            fprintf(stderr, "mwip_host: --set %s.%s=%s: not an integer\n", f->role, name, value);
            return EXIT_INPUT;
        }
        s = f->set_integer(f->c, &v->vr, 1, &i);
    } else if (v->type == 'B') {
        fmi2Boolean b;
        if (!parse_bool(value, &b)) {
            fprintf(stderr, "mwip_host: --set %s.%s=%s: not a Boolean (true/false/1/0)\n", f->role, name, value);
            return EXIT_INPUT;
        }
        s = f->set_boolean(f->c, &v->vr, 1, &b);
    } else {
        fprintf(stderr, "mwip_host: --set %s.%s: variables of this type are not supported\n", f->role, name);
        return EXIT_INPUT;
    }
    return check(f, s, mark, what);
}

/* ------------------------------------------------------------------------------------ */

typedef struct {
    const char *fmu_arg[2];
    const char *out;
    const char **sets;
    int nsets;
    int has_start, has_stop, has_step, verbose;
    double start, stop, step;
    long repeat, record_every;
} Options;

static void usage(FILE *fp)
{
    fprintf(fp,
            "usage: mwip_host [--start T] [--stop T] [--step H] [--set plant.NAME=VALUE]...\n"
            "                 [--set controller.NAME=VALUE]... [--out FILE.csv] [--record-every K] [--repeat N]\n"
            "                 [--verbose]\n"
            "                 PLANT CONTROLLER\n"
            "PLANT and CONTROLLER are extracted FMU folders or .fmu files.\n"
            "exit codes: 0 completed, 1 bad input (a message says which), 2 usage error,\n"
            "            3 stopped early (the body fell or an FMU error; the CSV holds the rows so far)\n");
}

static int parse_number(const char *opt, const char *s, double *out)
{
    char *end;
    *out = strtod(s, &end);
    if (end == s || *end || !isfinite(*out)) {
        fprintf(stderr, "mwip_host: %s %s: not a finite number\n", opt, s);
        return 0;
    }
    return 1;
}

static int parse_args(int argc, char **argv, Options *o)
{
    int i, npos = 0;
    memset(o, 0, sizeof *o);
    o->repeat = 1;
    o->record_every = 1;
    o->sets = xmalloc((size_t)argc * sizeof *o->sets);
    for (i = 1; i < argc; i++) {
        const char *a = argv[i];
        int has_value = i + 1 < argc;
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            usage(stdout);
            exit(0);
        } else if (!strcmp(a, "--verbose") || !strcmp(a, "-v")) {
            o->verbose = 1;
        } else if (!strcmp(a, "--start") || !strcmp(a, "--stop") || !strcmp(a, "--step") || !strcmp(a, "--out") ||
                   !strcmp(a, "--set") || !strcmp(a, "--repeat") || !strcmp(a, "--record-every")) {
            if (!has_value) {
                fprintf(stderr, "mwip_host: %s needs a value\n", a);
                return 0;
            }
            i++;
            if (!strcmp(a, "--out"))
                o->out = argv[i];
            else if (!strcmp(a, "--record-every")) {
                char *end;
                o->record_every = strtol(argv[i], &end, 10);
                if (end == argv[i] || *end || o->record_every < 1 || o->record_every > 1000000000L) {
                    fprintf(stderr, "mwip_host: --record-every %s: expected a whole number from 1 to 1e9\n", argv[i]);
                    return 0;
                }
            } else if (!strcmp(a, "--repeat")) {
                char *end;
                o->repeat = strtol(argv[i], &end, 10);
                if (end == argv[i] || *end || o->repeat < 1 || o->repeat > 1000) {
                    fprintf(stderr, "mwip_host: --repeat %s: expected a whole number from 1 to 1000\n", argv[i]);
                    return 0;
                }
            }
            else if (!strcmp(a, "--set"))
                o->sets[o->nsets++] = argv[i];
            else if (!strcmp(a, "--start")) {
                if (!parse_number(a, argv[i], &o->start))
                    return 0;
                o->has_start = 1;
            } else if (!strcmp(a, "--stop")) {
                if (!parse_number(a, argv[i], &o->stop))
                    return 0;
                o->has_stop = 1;
            } else {
                if (!parse_number(a, argv[i], &o->step))
                    return 0;
                o->has_step = 1;
            }
        } else if (a[0] == '-' && a[1]) {
            fprintf(stderr, "mwip_host: unknown option %s\n", a);
            return 0;
        } else if (npos < 2) {
            o->fmu_arg[npos++] = a;
        } else {
            fprintf(stderr, "mwip_host: unexpected argument %s\n", a);
            return 0;
        }
    }
    if (npos != 2) {
        fprintf(stderr, "mwip_host: give the plant and the controller FMU\n");
        return 0;
    }
    return 1;
}

static Fmu fmus[2]; /* plant, controller */

static void cleanup_all(void)
{
    cleanup_fmu_dir(&fmus[0]);
    cleanup_fmu_dir(&fmus[1]);
}

/* Terminate and free the instances (controller first), then unload the libraries, as a
 * tool does at the end of a simulation run. */
static void release(void)
{
    int i;
    for (i = 1; i >= 0; i--) {
        Fmu *f = &fmus[i];
        if (f->c) {
            f->terminate(f->c);
            f->free_instance(f->c);
            f->c = NULL;
        }
    }
    for (i = 1; i >= 0; i--) {
        Fmu *f = &fmus[i];
        if (f->lib && dlclose(f->lib) != 0)
            fprintf(stderr, "mwip_host: %s: dlclose failed: %s\n", f->role, dlerror());
        f->lib = NULL;
    }
}

static void free_fmu(Fmu *f)
{
    int i;
    for (i = 0; i < f->nvars; i++)
        free(f->vars[i].name);
    free(f->vars);
    for (i = 0; i < f->nlog; i++)
        free(f->log[i].text);
    free(f->log);
    free(f->xml);
    f->vars = NULL, f->log = NULL, f->xml = NULL;
    f->nvars = f->nlog = f->caplog = 0;
}

/* Free everything and leave with a normal exit (its atexit handler removes the
 * temporary folders). */
static void quit(int rc)
{
    release();
    cleanup_all();
    free_fmu(&fmus[0]);
    free_fmu(&fmus[1]);
    fflush(stdout);
    fflush(stderr);
    exit(rc);
}

int main(int argc, char **argv)
{
    Options o;
    Fmu *plant = &fmus[0], *ctrl = &fmus[1];
    fmi2ValueReference meas_vr[8], in_vr[8], tau_c_vr, tau_p_vr, rec_vr[4];
    static const char *rec_names[4] = {"th_w", "th_b", "dth_w", "dth_b"};
    double meas[8], rec[4], tau, t0, t1, h;
    long long k, n_steps;
    int i, n_in = 0, rc = 0, mark, run;
    FILE *out = stdout;
    char what[128], out_path[PATH_MAX + 16] = "";

    if (!parse_args(argc, argv, &o)) {
        usage(stderr);
        return EXIT_USAGE;
    }
    atexit(on_exit_during_call);
    signal(SIGABRT, on_fatal_signal);
    signal(SIGSEGV, on_fatal_signal);
    plant->role = "plant";
    ctrl->role = "controller";
    for (i = 0; i < 2; i++) {
        struct stat st;
        Fmu *f = &fmus[i];
        f->verbose = o.verbose;
        if (stat(o.fmu_arg[i], &st) != 0) {
            fprintf(stderr, "mwip_host: %s: %s: %s\n", f->role, o.fmu_arg[i], strerror(errno));
            return EXIT_INPUT;
        }
        if (S_ISDIR(st.st_mode))
            snprintf(f->dir, sizeof f->dir, "%s", o.fmu_arg[i]);
        else if (!extract_fmu(f, o.fmu_arg[i])) {
            quit(EXIT_FMI);
        }
        if (!parse_model_description(f)) {
            quit(EXIT_FMI);
        }
    }

    /* The coupling, by the project's connector names (see the header comment). */
    for (i = 0; i < ctrl->nvars && n_in < 8; i++) {
        Var *v = &ctrl->vars[i], *src;
        char src_name[300];
        if (strcmp(v->causality, "input") || v->type != 'R')
            continue;
        snprintf(src_name, sizeof src_name, "%s_meas", v->name);
        src = find_var(plant, src_name);
        if (src && !strcmp(src->causality, "output") && src->type == 'R') {
            in_vr[n_in] = v->vr;
            meas_vr[n_in++] = src->vr;
        }
    }
    {
        Var *tc = find_var(ctrl, "tau"), *tp = find_var(plant, "tau");
        if (!tc || strcmp(tc->causality, "output") || !tp || strcmp(tp->causality, "input") || n_in == 0) {
            fprintf(stderr, "mwip_host: %s and %s do not fit together as plant and controller "
                            "(need controller output tau, plant input tau and plant outputs X_meas for "
                            "controller inputs X)\n", plant->model_id, ctrl->model_id);
            quit(EXIT_INPUT);
        }
        tau_c_vr = tc->vr;
        tau_p_vr = tp->vr;
        for (i = 0; i < 4; i++) {
            Var *v = find_var(plant, rec_names[i]);
            if (!v || v->type != 'R') {
                fprintf(stderr, "mwip_host: %s has no Real output %s\n", plant->model_id, rec_names[i]);
                quit(EXIT_INPUT);
            }
            rec_vr[i] = v->vr;
        }
    }

    /* Experiment: command line, else the plant's DefaultExperiment (as the SSP carries). */
    t0 = o.has_start ? o.start : (plant->has_start ? plant->def_start : 0.0);
    t1 = o.has_stop ? o.stop : plant->def_stop;
    h = o.has_step ? o.step : plant->def_step;
    if (!o.has_stop && !plant->has_stop) {
        fprintf(stderr, "mwip_host: no stop time: pass --stop\n");
        return EXIT_USAGE;
    }
    if (!o.has_step && !plant->has_step) {
        fprintf(stderr, "mwip_host: no step size: pass --step\n");
        return EXIT_USAGE;
    }
    if (!(h > 0) || !(t1 > t0)) {
        fprintf(stderr, "mwip_host: need step > 0 and stop > start (got start %.17g, stop %.17g, step %.17g)\n", t0,
                t1, h);
        return EXIT_INPUT;
    }
    /* The same step limit and whole-number-of-steps rule as the fmpy master (MAX_STEPS). */
    if (!((t1 - t0) / h <= MAX_STEPS)) {
        fprintf(stderr, "mwip_host: (stop - start) / step = %.4g communication steps, more than the limit of %.0e; "
                "shorten the run or use a larger step\n", (t1 - t0) / h, MAX_STEPS);
        return EXIT_INPUT;
    }
    n_steps = llround((t1 - t0) / h);
    if (fabs((double)n_steps * h - (t1 - t0)) > 1e-9 * fmax(1.0, fabs(t1))) {
        fprintf(stderr, "mwip_host: (stop - start) = %.17g s is not a whole number of steps of %.17g s\n", t1 - t0, h);
        return EXIT_INPUT;
    }
    for (i = 0; i < o.nsets; i++) {
        const char *dot = strchr(o.sets[i], '.'), *eq = strchr(o.sets[i], '=');
        if (!dot || !eq || dot > eq || eq[1] == 0 ||
            (strncmp(o.sets[i], "plant.", 6) && strncmp(o.sets[i], "controller.", 11))) {
            fprintf(stderr, "mwip_host: --set %s: expected plant.NAME=VALUE or controller.NAME=VALUE\n", o.sets[i]);
            return EXIT_USAGE;
        }
    }

    for (run = 1; run <= o.repeat && rc == 0; run++) {
        /* Each FMU: load, instantiate, setupExperiment(t0), parameters -- then both are
         * initialised, in the order of mwip_fmi.cosim.master. */
        for (i = 0; i < 2; i++) {
            Fmu *f = &fmus[i];
            int j;
            size_t plen = strlen(f->role);
            if ((rc = load_library(f)) || (rc = instantiate(f))) {
                quit(rc);
            }
            mark = f->nlog;
            if ((rc = check(f, f->setup_experiment(f->c, fmi2False, 0.0, t0, fmi2False, 0.0), mark, "fmi2SetupExperiment"))) {
                quit(rc);
            }
            for (j = 0; j < o.nsets; j++) {
                const char *s = o.sets[j];
                if (strncmp(s, f->role, plen) == 0 && s[plen] == '.') {
                    char name[256];
                    const char *eq = strchr(s, '=');
                    snprintf(name, sizeof name, "%.*s", (int)(eq - s - plen - 1), s + plen + 1);
                    if ((rc = set_value(f, name, eq + 1))) {
                        quit(rc);
                    }
                }
            }
        }
        for (i = 0; i < 2; i++) {
            Fmu *f = &fmus[i];
            mark = f->nlog;
            if ((rc = check(f, f->enter_init(f->c), mark, "fmi2EnterInitializationMode")) ||
                (rc = check(f, f->exit_init(f->c), mark, "fmi2ExitInitializationMode"))) {
                quit(rc == EXIT_DISCARD ? EXIT_FMI : rc);
            }
        }

        out = stdout;
        if (o.out && strcmp(o.out, "-")) {
            if (run == 1)
                snprintf(out_path, sizeof out_path, "%s", o.out);
            else
                snprintf(out_path, sizeof out_path, "%s.%d", o.out, run);
            out = fopen(out_path, "w");
            if (!out) {
                fprintf(stderr, "mwip_host: cannot write %s: %s\n", out_path, strerror(errno));
                quit(EXIT_INPUT);
            }
        }
        fprintf(out, "time,plant.th_w,plant.th_b,plant.dth_w,plant.dth_b,controller.tau\n");

    /* One Gauss-Seidel exchange: plant measurements -> controller inputs, controller tau ->
     * plant tau (the controller's tau is a direct feedthrough of its inputs). */
#define EXCHANGE()                                                                                         \
        do {                                                                                                   \
            mark = plant->nlog;                                                                                \
            if ((rc = check(plant, plant->get_real(plant->c, meas_vr, (size_t)n_in, meas), mark, "fmi2GetReal"))) \
                goto done;                                                                                     \
            mark = ctrl->nlog;                                                                                 \
            if ((rc = check(ctrl, ctrl->set_real(ctrl->c, in_vr, (size_t)n_in, meas), mark, "fmi2SetReal")) ||  \
                (rc = check(ctrl, ctrl->get_real(ctrl->c, &tau_c_vr, 1, &tau), mark, "fmi2GetReal")))          \
                goto done;                                                                                     \
            mark = plant->nlog;                                                                                \
            if ((rc = check(plant, plant->set_real(plant->c, &tau_p_vr, 1, &tau), mark, "fmi2SetReal")))       \
                goto done;                                                                                     \
        } while (0)

        EXCHANGE(); /* at t0 before the loop, as the fmpy master does */
        for (k = 0; k <= n_steps; k++) {
            double t = t0 + (double)k * h; /* not accumulated: the same t_k as the fmpy master */
            EXCHANGE();
            if (k % o.record_every == 0 || k == n_steps) { /* the coupling's six calls a step, and a row */
                mark = plant->nlog;
                if ((rc = check(plant, plant->get_real(plant->c, rec_vr, 4, rec), mark, "fmi2GetReal")))
                    goto done;
                fprintf(out, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", t, rec[0], rec[1], rec[2], rec[3], tau);
            }
            if (k == n_steps)
                break;
            for (i = 0; i < 2; i++) {
                Fmu *f = &fmus[i];
                fmi2Status st;
                mark = f->nlog;
                st = f->do_step(f->c, t, h, fmi2True);
                if (st != fmi2OK) { /* the message's text only when there is one to print */
                    snprintf(what, sizeof what, "fmi2DoStep(t = %.9g s, h = %.9g s)", t, h);
                    if ((rc = check(f, st, mark, what)))
                        goto done;
                }
            }
        }
done:
        if (rc == EXIT_FMI)
            rc = EXIT_STOPPED; /* an error after the first rows: they are written, the run stopped early */
        if (rc == EXIT_STOPPED)
            fprintf(stderr, "mwip_host: the run stopped there; %s holds the rows up to that step\n",
                    out == stdout ? "the CSV" : out_path);
        if (out != stdout)
            fclose(out);
        else
            fflush(out);
        release(); /* free the instances and unload the libraries after every run */
    }
    quit(rc);
    return rc; /* not reached */
}

