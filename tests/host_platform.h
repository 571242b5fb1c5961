/* What the test hosts tests/win_host.c and tests/me_platform_host.c share: one source for
 * Windows (LoadLibrary, built with mingw-w64) and Linux (dlopen), and the loggers, which write
 * every message of the FMU to stdout as "log <status> [<category>] <message>". */
#ifndef HOST_PLATFORM_H
#define HOST_PLATFORM_H

#ifdef _WIN32
#include <windows.h>
#else
#include <dlfcn.h>
typedef void *HMODULE;
#define LoadLibraryA(path) dlopen((path), RTLD_NOW | RTLD_LOCAL)
#define GetProcAddress dlsym
#define FreeLibrary dlclose
#define GetLastError() 0UL
#endif

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                    fmi2String message, ...)
{
    va_list ap; /* FMI 2.0: the message is a printf format */
    (void)env, (void)name;
    printf("log %d [%s] ", (int)status, category ? category : "");
    va_start(ap, message);
    vprintf(message ? message : "", ap);
    va_end(ap);
    printf("\n");
    fflush(stdout);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    printf("log %d [%s] %s\n", (int)status, category ? category : "", message ? message : "");
    fflush(stdout);
}

#endif
