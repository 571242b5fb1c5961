/*
 * threads_host: one FMU library, N instances stepped concurrently from N threads (FMI 2.0
 * allows one instance per thread), as a parallel tool does.  The first fmi2Instantiate
 * calls race too, so the runtime's start of Python is exercised under contention.
 * Prints one line per thread: "<thread> <th_b after the run>"; the test compares them with
 * a run of one thread.  Usage: threads_host FMU_FOLDER MODEL_ID GUID N_THREADS N_STEPS
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

static fmi2InstantiateTYPE *instantiate;
static fmi2FreeInstanceTYPE *free_instance;
static fmi2SetupExperimentTYPE *setup;
static fmi2EnterInitializationModeTYPE *enter_init;
static fmi2ExitInitializationModeTYPE *exit_init;
static fmi2DoStepTYPE *do_step;
static fmi2GetRealTYPE *get_real;
static fmi2SetRealTYPE *set_real;
static const char *uri, *guid;
static long n_steps;
static fmi2ValueReference vr_tau, vr_th_b;
static pthread_barrier_t start;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status s, fmi2String cat, fmi2String msg, ...)
{
    (void)env, (void)cat;
    fprintf(stderr, "[%s] %d %s\n", name, (int)s, msg);
}

typedef struct {
    int id, ok;
    double th_b;
} Job;

static void *run(void *arg)
{
    Job *job = arg;
    char name[32];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    double tau = 10.0, t = 0.0;
    fmi2Component c;
    long k;
    snprintf(name, sizeof name, "plant%d", job->id);
    pthread_barrier_wait(&start);
    c = instantiate(name, fmi2CoSimulation, guid, uri, &cb, fmi2False, fmi2False);
    if (!c)
        return NULL;
    if (setup(c, fmi2False, 0, 0, fmi2False, 0) || enter_init(c) || exit_init(c))
        goto out;
    for (k = 0; k < n_steps; k++, t = (double)k * 1e-3) {
        if (set_real(c, &vr_tau, 1, &tau) || do_step(c, t, 1e-3, fmi2True))
            goto out;
    }
    job->ok = get_real(c, &vr_th_b, 1, &job->th_b) == fmi2OK;
out:
    free_instance(c);
    return NULL;
}

int main(int argc, char **argv)
{
    char lib[4096];
    void *h;
    int n, i, rc = 0;
    pthread_t *th;
    Job *jobs;
    if (argc != 8)
        return 2;
    snprintf(lib, sizeof lib, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        fprintf(stderr, "%s\n", dlerror());
        return 1;
    }
    instantiate = (fmi2InstantiateTYPE *)dlsym(h, "fmi2Instantiate");
    free_instance = (fmi2FreeInstanceTYPE *)dlsym(h, "fmi2FreeInstance");
    setup = (fmi2SetupExperimentTYPE *)dlsym(h, "fmi2SetupExperiment");
    enter_init = (fmi2EnterInitializationModeTYPE *)dlsym(h, "fmi2EnterInitializationMode");
    exit_init = (fmi2ExitInitializationModeTYPE *)dlsym(h, "fmi2ExitInitializationMode");
    do_step = (fmi2DoStepTYPE *)dlsym(h, "fmi2DoStep");
    get_real = (fmi2GetRealTYPE *)dlsym(h, "fmi2GetReal");
    set_real = (fmi2SetRealTYPE *)dlsym(h, "fmi2SetReal");
    snprintf(lib, sizeof lib, "file://%s/resources", argv[1]);
    uri = lib;
    guid = argv[3];
    vr_tau = (fmi2ValueReference)strtoul(argv[4], NULL, 10);
    vr_th_b = (fmi2ValueReference)strtoul(argv[5], NULL, 10);
    n = atoi(argv[6]);
    n_steps = atol(argv[7]);
    th = calloc((size_t)n, sizeof *th);
    jobs = calloc((size_t)n, sizeof *jobs);
    pthread_barrier_init(&start, NULL, (unsigned)n);
    for (i = 0; i < n; i++) {
        jobs[i].id = i;
        pthread_create(&th[i], NULL, run, &jobs[i]);
    }
    for (i = 0; i < n; i++) {
        pthread_join(th[i], NULL);
        if (!jobs[i].ok)
            rc = 1;
        printf("%d %.17g\n", i, jobs[i].th_b);
    }
    free(th);
    free(jobs);
    dlclose(h);
    return rc;
}
