/* Minimal FMI 2.0 co-simulation host: dlopen, instantiate, step, free.
 * usage: host LIB RESOURCE_URI GUID NSTEPS DT [s:VR=VALUE ...] [g:VR ...]
 * Prints one line "STEP k t status v1 v2 ..." per step with the requested outputs.
 * Builds for Linux (gcc, -ldl) and for Windows (mingw-w64: LoadLibrary/GetProcAddress),
 * so that the win64 binary of a native FMU runs under wine with the same host. */
#ifdef _WIN32
#include <windows.h>
typedef HMODULE library;
#define LIB_OPEN(path) LoadLibraryA(path)
#define LIB_SYMBOL(lib, name) ((void (*)(void))GetProcAddress(lib, name))
#define LIB_ERROR() "LoadLibrary failed"
#else
#include <dlfcn.h>
typedef void *library;
#define LIB_OPEN(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define LIB_SYMBOL(lib, name) dlsym(lib, name)
#define LIB_ERROR() dlerror()
#endif
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    printf("LOG %s status=%d category=%s: ", name, (int)status, category ? category : "");
    vprintf(message, args);
    printf("\n");
    va_end(args);
}

#define LOAD(T, name) T *name = (T *)LIB_SYMBOL(lib, #name); \
    if (!name) { printf("DLSYM_FAILED %s\n", #name); return 4; }

int main(int argc, char **argv) {
    if (argc < 6) { fprintf(stderr, "usage: host LIB URI GUID NSTEPS DT [s:VR=V] [g:VR]\n"); return 2; }
    library lib = LIB_OPEN(argv[1]);
    if (!lib) { printf("DLOPEN_FAILED %s\n", LIB_ERROR()); return 3; }
    LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(fmi2SetRealTYPE, fmi2SetReal)
    LOAD(fmi2GetRealTYPE, fmi2GetReal)
    LOAD(fmi2DoStepTYPE, fmi2DoStep)
    LOAD(fmi2TerminateTYPE, fmi2Terminate)
    LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)

    int nsteps = atoi(argv[4]);
    double dt = atof(argv[5]);
    fmi2ValueReference svr[64], gvr[64];
    fmi2Real sval[64], gval[64];
    size_t ns = 0, ng = 0;
    for (int i = 6; i < argc && ns < 64 && ng < 64; i++) {
        if (strncmp(argv[i], "s:", 2) == 0) {
            char *eq = strchr(argv[i], '=');
            if (!eq) return 2;
            svr[ns] = (fmi2ValueReference)strtoul(argv[i] + 2, NULL, 10);
            sval[ns++] = atof(eq + 1);
        } else if (strncmp(argv[i], "g:", 2) == 0) {
            gvr[ng++] = (fmi2ValueReference)strtoul(argv[i] + 2, NULL, 10);
        }
    }

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("host", fmi2CoSimulation, argv[3], argv[2], &cb, fmi2False, fmi2True);
    if (!c) { printf("INSTANTIATE_FAILED\n"); return 5; }
    fmi2Status st = fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    if (st == fmi2OK) st = fmi2EnterInitializationMode(c);
    if (st == fmi2OK && ns) st = fmi2SetReal(c, svr, ns, sval);
    if (st == fmi2OK) st = fmi2ExitInitializationMode(c);
    printf("INIT status=%d\n", (int)st);
    double t = 0.0;
    for (int k = 0; k < nsteps && st <= fmi2Warning; k++) {
        st = fmi2DoStep(c, t, dt, fmi2True);
        t += dt;
        fmi2Status gst = ng ? fmi2GetReal(c, gvr, ng, gval) : fmi2OK;
        printf("STEP %d %.17g %d %d", k, t, (int)st, (int)gst);
        for (size_t j = 0; j < ng; j++) printf(" %.17g", gval[j]);
        printf("\n");
    }
    if (st <= fmi2Warning) fmi2Terminate(c);
    fmi2FreeInstance(c);
    printf("FREED\n");
    return 0;
}
