/*
 * hostile_runtime.c: a C host that makes the calls an adversarial or broken FMI host makes,
 * linked directly with the FMUs' native runtime (built with AddressSanitizer and
 * UndefinedBehaviorSanitizer by tests/test_runtime_sanitized.py), FMI 2.0 or (with -DFMI3)
 * FMI 3.0.  Every call must answer Error (or be ignored) with a message, never crash or
 * touch memory it does not own; the sanitizers abort the process on any invalid access.
 *
 * Usage: hostile_runtime RESOURCES_DIR [fork N]   (the resources folder of an extracted plant FMU)
 * Prints "ok NAME" or "FAIL NAME: why" per case; exit status 0 when every case is ok.
 * With "fork N": a second thread steps an instance and a third calls with a foreign handle, both
 * without pause, while the main thread forks N times (N at most 256); each child must complete
 * an FMI call on that instance within 10 s (SIGALRM otherwise: "child K: signal 14").
 */
#define _GNU_SOURCE
#include <errno.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#ifdef FMI3
#include "fmi3Functions.h"
#else
#include "fmi2Functions.h"
#endif

static char last[8192];
static int failures;

static void check(int ok, const char *name, const char *why)
{
    if (ok)
        printf("ok %s\n", name);
    else
        printf("FAIL %s: %s (last message: %s)\n", name, why, last);
    failures += !ok;
    fflush(stdout);
}

static int said(const char *text)
{
    return strstr(last, text) != NULL;
}

static char *token_of(const char *resources)
{
    char path[4096], line[4096];
    FILE *fp;
    snprintf(path, sizeof path, "%s/mwip_python.txt", resources);
    fp = fopen(path, "r");
    if (!fp)
        return NULL;
    while (fgets(line, sizeof line, fp))
        if (strncmp(line, "guid=", 5) == 0) {
            fclose(fp);
            line[strcspn(line, "\r\n")] = 0;
            return strdup(line + 5);
        }
    fclose(fp);
    return NULL;
}

static int one_call(void *c); /* an FMI get call on c: 0 if it answered OK */
static int one_step(void *c, double t); /* a step from t */
static volatile int g_stop;

static void *stepper(void *c)
{
    double t = 0;
    while (!g_stop) {
        one_step(c, t);
        one_call(c);
        t += 1e-3;
    }
    return NULL;
}

/* Calls with a foreign handle without pause: each is refused at the handle check (the
 * live-instance lookup, under its own lock and outside the GIL), so this thread is inside that
 * lookup at many forks (a child that inherited the lock held used to block in its first call:
 * before the fix more than a quarter of the children did). */
static void *prober(void *unused)
{
    static char fake[512];
    (void)unused;
    memset(fake, 0x6d, sizeof fake);
    while (!g_stop)
        one_call(fake);
    return NULL;
}

/* Fork n times while two other threads are inside the FMU; the number of children that hung
 * or could not be forked.
 * The children run side by side (each ends within its 10 s alarm), so a run that fails
 * still ends in about 10 s, and each failing child prints a line. */
static int fork_test(void *c, int n)
{
    pthread_t th[2];
    pid_t pids[256];
    int k, hung = 0;
    if (n < 1 || n > (int)(sizeof pids / sizeof pids[0])) {
        printf("FAIL fork_while_in_fmu: the fork count %d is not in 1..%d\n", n, (int)(sizeof pids / sizeof pids[0]));
        return -1;
    }
    fflush(stdout); /* nothing buffered is inherited by a child */
    pthread_create(&th[0], NULL, stepper, c);
    pthread_create(&th[1], NULL, prober, NULL);
    for (k = 0; k < n; k++) {
        usleep(2000 + 997 * (k % 7)); /* fork at varying points of the other threads' calls */
        pids[k] = fork();
        if (pids[k] == 0) {
            alarm(10); /* a deadlock ends with SIGALRM */
            _exit(one_call(c) == 0 ? 0 : 3);
        }
        if (pids[k] < 0) {
            hung++;
            printf("child %d: fork failed: %s\n", k, strerror(errno));
        }
    }
    g_stop = 1;
    pthread_join(th[0], NULL);
    pthread_join(th[1], NULL);
    for (k = 0; k < n; k++) {
        int status = 0;
        pid_t r;
        if (pids[k] < 0)
            continue;
        while ((r = waitpid(pids[k], &status, 0)) < 0 && errno == EINTR)
            ;
        if (r != pids[k]) {
            hung++;
            printf("child %d: waitpid failed: %s\n", k, strerror(errno));
        } else if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
            hung++;
            printf("child %d: %s %d\n", k, WIFSIGNALED(status) ? "signal" : "exit",
                   WIFSIGNALED(status) ? WTERMSIG(status) : WEXITSTATUS(status));
        }
    }
    fflush(stdout);
    return hung;
}

#ifndef FMI3
/* ------------------------------------------------------------------ FMI 2.0 */
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env, (void)name, (void)status, (void)category;
    snprintf(last, sizeof last, "%s", message);
}

static const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};

static fmi2Component make(const char *uri, const char *guid)
{
    return fmi2Instantiate("hostile", fmi2CoSimulation, guid, uri, &cb, fmi2False, fmi2False);
}

static int one_call(void *c)
{
    fmi2ValueReference vr = 0;
    fmi2Real r;
    return fmi2GetReal(c, &vr, 1, &r) == fmi2OK ? 0 : 1;
}

static int one_step(void *c, double t)
{
    return fmi2DoStep(c, t, 1e-3, fmi2True) == fmi2OK ? 0 : 1;
}

int main(int argc, char **argv)
{
    char uri[4200], bad_uri[4200];
    char *guid;
    fmi2Component c, gone;
    fmi2ValueReference vr[4] = {0, 1, 2, 3};
    fmi2Real r[4];
    fmi2Integer i[4];
    fmi2Boolean b[4];
    fmi2String s[4] = {"a", "b", "c", "d"};
    size_t huge[] = {(size_t)1 << 40, SIZE_MAX / 8, SIZE_MAX};
    unsigned k;
    char fake[512];
    fmi2FMUstate st = NULL;
    if (argc != 2 && argc != 4)
        return 2;
    guid = token_of(argv[1]);
    if (argc == 4) {
        int hung;
        snprintf(uri, sizeof uri, "file://%s", argv[1]);
        c = make(uri, guid);
        if (!c || fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0) != fmi2OK ||
            fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK)
            return 1;
        hung = fork_test(c, atoi(argv[3]));
        check(hung == 0, "fork_while_in_fmu", "a child hung or failed");
        return failures ? 1 : 0;
    }
    snprintf(uri, sizeof uri, "file://%s", argv[1]);
    snprintf(bad_uri, sizeof bad_uri, "file://%s/nowhere", argv[1]);
    check(make(bad_uri, guid) == NULL && said("is not this FMU's resources folder"), "wrong_resource_location",
          "instantiated, or a misleading message");
    c = make(uri, guid);
    check(c != NULL, "instantiate", "no instance");
    if (!c)
        return 1;
    for (k = 0; k < sizeof huge / sizeof huge[0]; k++) {
        size_t n = huge[k];
        last[0] = 0;
        check(fmi2GetReal(c, vr, n, r) == fmi2Error && said("value references is more"), "huge_get_real", "not Error");
        check(fmi2SetReal(c, vr, n, r) == fmi2Error, "huge_set_real", "not Error");
        check(fmi2GetInteger(c, vr, n, i) == fmi2Error, "huge_get_integer", "not Error");
        check(fmi2SetInteger(c, vr, n, i) == fmi2Error, "huge_set_integer", "not Error");
        check(fmi2GetBoolean(c, vr, n, b) == fmi2Error, "huge_get_boolean", "not Error");
        check(fmi2SetBoolean(c, vr, n, b) == fmi2Error, "huge_set_boolean", "not Error");
        check(fmi2GetString(c, vr, n, s) == fmi2Error, "huge_get_string", "not Error");
        check(fmi2SetString(c, vr, n, s) == fmi2Error, "huge_set_string", "not Error");
        check(fmi2SetDebugLogging(c, fmi2True, n, s) == fmi2Error, "huge_debug_categories", "not Error");
    }
    check(fmi2GetReal(c, NULL, 2, r) == fmi2Error && said("NULL"), "null_vr", "not Error");
    check(fmi2GetReal(c, vr, 2, NULL) == fmi2Error && said("NULL"), "null_values", "not Error");
    check(fmi2SetString(c, vr, 1, NULL) == fmi2Error, "null_strings", "not Error");
    memset(fake, 0x6d, sizeof fake); /* bytes that spell the instance magic, but no instance */
    check(fmi2GetReal((fmi2Component)fake, vr, 1, r) == fmi2Error, "foreign_pointer", "not Error");
    fmi2FreeInstance((fmi2Component)fake);
    check(fmi2GetFMUstate(c, NULL) == fmi2Error, "null_state_out", "not Error");
    st = (fmi2FMUstate)fake;
    check(fmi2SetFMUstate(c, st) == fmi2Error, "foreign_state", "not Error");
    check(fmi2FreeFMUstate(c, &st) == fmi2Error, "free_foreign_state", "not Error");
    check(fmi2DeSerializeFMUstate(c, NULL, 100, &st) == fmi2Error, "deserialize_null", "not Error");
    fmi2SetupExperiment(c, fmi2False, 0, 0.0 / 0.0, fmi2True, 1);
    check(fmi2EnterInitializationMode(c) == fmi2Error && said("is not a finite number"),
          "nan_start_time", "accepted, or a misleading message");
    check(fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2True, 1) == fmi2OK, "setup", "not OK");
    check(fmi2EnterInitializationMode(c) == fmi2OK && fmi2ExitInitializationMode(c) == fmi2OK, "initialize",
          "not OK");
    check(fmi2DoStep(c, 0, 1e-3, fmi2True) == fmi2OK, "step", "not OK");
    check(fmi2Terminate(c) == fmi2OK, "terminate", "not OK");
    check(fmi2EnterInitializationMode(c) == fmi2Error && said("call fmi2Reset first"), "reinitialize_after_terminate",
          "accepted");
    check(fmi2Reset(c) == fmi2OK, "reset", "not OK");
    gone = c;
    fmi2FreeInstance(c);
    check(fmi2GetReal(gone, vr, 1, r) == fmi2Error, "use_after_free", "not Error");
    check(fmi2DoStep(gone, 0, 1e-3, fmi2True) == fmi2Error, "step_after_free", "not Error");
    fmi2FreeInstance(gone); /* a double free: ignored */
    check(1, "double_free", "");
    free(guid);
    return failures ? 1 : 0;
}

#else
/* ------------------------------------------------------------------ FMI 3.0 */
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env, (void)status, (void)category;
    snprintf(last, sizeof last, "%s", message);
}

static fmi3Instance make(const char *path, const char *token)
{
    return fmi3InstantiateCoSimulation("hostile", token, path, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0,
                                       NULL, logger, NULL);
}

static int one_call(void *c)
{
    fmi3ValueReference vr = 0;
    fmi3Float64 r;
    return fmi3GetFloat64(c, &vr, 1, &r, 1) == fmi3OK ? 0 : 1;
}

static int one_step(void *c, double t)
{
    fmi3Boolean ev, term, early;
    fmi3Float64 lst;
    return fmi3DoStep(c, t, 1e-3, fmi3True, &ev, &term, &early, &lst) == fmi3OK ? 0 : 1;
}

int main(int argc, char **argv)
{
    char bad[4200];
    char *token;
    fmi3Instance c, gone;
    fmi3ValueReference vr[4] = {0, 1, 2, 3};
    fmi3Float64 r[4];
    fmi3Int32 i[4];
    fmi3Boolean b[4];
    fmi3String s[4] = {"a", "b", "c", "d"};
    size_t huge[] = {(size_t)1 << 40, SIZE_MAX / 8, SIZE_MAX};
    unsigned k;
    char fake[512];
    fmi3FMUState st = NULL;
    fmi3Boolean ev, term, early;
    fmi3Float64 lst;
    if (argc != 2 && argc != 4)
        return 2;
    token = token_of(argv[1]);
    if (argc == 4) {
        int hung;
        c = make(argv[1], token);
        if (!c || fmi3EnterInitializationMode(c, fmi3False, 0, 0, fmi3False, 0) != fmi3OK ||
            fmi3ExitInitializationMode(c) != fmi3OK)
            return 1;
        hung = fork_test(c, atoi(argv[3]));
        check(hung == 0, "fork_while_in_fmu", "a child hung or failed");
        return failures ? 1 : 0;
    }
    snprintf(bad, sizeof bad, "%s/nowhere", argv[1]);
    check(make(bad, token) == NULL && said("is not this FMU's resources folder"), "wrong_resource_location",
          "instantiated, or a misleading message");
    c = make(argv[1], token);
    check(c != NULL, "instantiate", "no instance");
    if (!c)
        return 1;
    for (k = 0; k < sizeof huge / sizeof huge[0]; k++) {
        size_t n = huge[k];
        last[0] = 0;
        check(fmi3GetFloat64(c, vr, n, r, n) == fmi3Error && said("value references is more"), "huge_get_float64",
              "not Error");
        check(fmi3SetFloat64(c, vr, n, r, n) == fmi3Error, "huge_set_float64", "not Error");
        check(fmi3GetInt32(c, vr, n, i, n) == fmi3Error, "huge_get_int32", "not Error");
        check(fmi3SetInt32(c, vr, n, i, n) == fmi3Error, "huge_set_int32", "not Error");
        check(fmi3GetBoolean(c, vr, n, b, n) == fmi3Error, "huge_get_boolean", "not Error");
        check(fmi3SetBoolean(c, vr, n, b, n) == fmi3Error, "huge_set_boolean", "not Error");
        check(fmi3GetFloat64(c, vr, 1, r, n) == fmi3Error, "huge_nvalues", "not Error");
        check(fmi3SetDebugLogging(c, fmi3True, n, s) == fmi3Error, "huge_debug_categories", "not Error");
    }
    check(fmi3GetFloat64(c, NULL, 2, r, 2) == fmi3Error && said("NULL"), "null_vr", "not Error");
    check(fmi3SetFloat64(c, vr, 2, NULL, 2) == fmi3Error && said("NULL"), "null_values", "not Error");
    memset(fake, 0x6d, sizeof fake);
    check(fmi3GetFloat64((fmi3Instance)fake, vr, 1, r, 1) == fmi3Error, "foreign_pointer", "not Error");
    fmi3FreeInstance((fmi3Instance)fake);
    check(fmi3GetFMUState(c, NULL) == fmi3Error, "null_state_out", "not Error");
    st = (fmi3FMUState)fake;
    check(fmi3SetFMUState(c, st) == fmi3Error, "foreign_state", "not Error");
    check(fmi3FreeFMUState(c, &st) == fmi3Error, "free_foreign_state", "not Error");
    check(fmi3DeserializeFMUState(c, NULL, 100, &st) == fmi3Error, "deserialize_null", "not Error");
    check(fmi3GetClock(c, vr, 1, b) == fmi3Error, "unsupported_function", "not Error");
    check(fmi3EnterInitializationMode(c, fmi3False, 0, 0.0 / 0.0, fmi3True, 1) == fmi3Error &&
              said("is not a finite number"),
          "nan_start_time", "accepted, or a misleading message");
    check(fmi3EnterInitializationMode(c, fmi3False, 0, 0, fmi3True, 1) == fmi3OK &&
              fmi3ExitInitializationMode(c) == fmi3OK,
          "initialize", "not OK");
    check(fmi3DoStep(c, 0, 1e-3, fmi3True, &ev, &term, &early, &lst) == fmi3OK, "step", "not OK");
    check(fmi3Terminate(c) == fmi3OK, "terminate", "not OK");
    check(fmi3EnterInitializationMode(c, fmi3False, 0, 0, fmi3True, 1) == fmi3Error && said("call fmi3Reset first"),
          "reinitialize_after_terminate", "accepted");
    check(fmi3Reset(c) == fmi3OK, "reset", "not OK");
    gone = c;
    fmi3FreeInstance(c);
    check(fmi3GetFloat64(gone, vr, 1, r, 1) == fmi3Error, "use_after_free", "not Error");
    check(fmi3DoStep(gone, 0, 1e-3, fmi3True, &ev, &term, &early, &lst) == fmi3Error, "step_after_free",
          "not Error");
    fmi3FreeInstance(gone);
    check(1, "double_free", "");
    free(token);
    return failures ? 1 : 0;
}
#endif
