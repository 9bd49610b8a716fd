/* One FMI cycle of a native FMU called from C, timed: benchmarks/native.py.
 *
 * usage: cycle_timing LIB GUID INPUTS.bin ROWS NIN VR_IN... NOUT VR_OUT... N PASSES
 * Loads the FMU binary LIB, instantiates and initialises it, then PASSES times runs N
 * cycles fmi2SetReal(NIN inputs from the next row of INPUTS.bin) + fmi2DoStep(t, 1 ms)
 * + fmi2GetReal(NOUT outputs), and prints "PASS ns_per_cycle" per pass: the cost a C
 * master (a real-time target's) pays per sample, without fmpy's ctypes in between. */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)category;
    fprintf(stderr, "%s status %d: %s\n", name, (int)status, message);
}

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

#define LOAD(T, name) T *name = (T *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "cycle_timing: no %s\n", #name); return 3; }

int main(int argc, char **argv) {
    if (argc < 8) { fprintf(stderr, "usage: see the header of cycle_timing.c\n"); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "cycle_timing: %s\n", dlerror()); return 3; }
    LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(fmi2SetRealTYPE, fmi2SetReal)
    LOAD(fmi2GetRealTYPE, fmi2GetReal)
    LOAD(fmi2DoStepTYPE, fmi2DoStep)
    LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    int a = 3;
    const char *inputs = argv[a++];
    long rows = atol(argv[a++]);
    size_t nin = (size_t)atol(argv[a++]);
    fmi2ValueReference vin[64], vout[64];
    for (size_t i = 0; i < nin && a < argc; i++) vin[i] = (fmi2ValueReference)atol(argv[a++]);
    size_t nout = (size_t)atol(argv[a++]);
    for (size_t i = 0; i < nout && a < argc; i++) vout[i] = (fmi2ValueReference)atol(argv[a++]);
    if (a + 2 != argc || nin > 64 || nout > 64) { fprintf(stderr, "cycle_timing: bad arguments\n"); return 2; }
    long n = atol(argv[a]), passes = atol(argv[a + 1]);
    double *table = malloc(sizeof(double) * nin * (size_t)rows);
    FILE *f = fopen(inputs, "rb");
    if (!table || !f || fread(table, sizeof(double) * nin, (size_t)rows, f) != (size_t)rows) {
        fprintf(stderr, "cycle_timing: cannot read %ld rows of %zu from %s\n", rows, nin, inputs);
        return 2;
    }
    fclose(f);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("cycle_timing", fmi2CoSimulation, argv[2], "", &cb,
                                      fmi2False, fmi2False);
    if (!c || fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK ||
        fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK) {
        fprintf(stderr, "cycle_timing: the FMU did not initialise\n");
        return 3;
    }
    const double dt = 1e-3;
    fmi2Real out[64];
    volatile double sink = 0.0;
    long k = 0;
    for (long p = 0; p < passes; p++) {
        double t0 = now_ns();
        for (long i = 0; i < n; i++, k++) {
            if (fmi2SetReal(c, vin, nin, table + nin * (size_t)(k % rows)) > fmi2Warning ||
                fmi2DoStep(c, (double)k * dt, dt, fmi2True) > fmi2Warning ||
                fmi2GetReal(c, vout, nout, out) > fmi2Warning) {
                fprintf(stderr, "cycle_timing: FMI call failed at cycle %ld\n", k);
                return 4;
            }
            sink += out[0];
        }
        printf("PASS %.3f\n", (now_ns() - t0) / (double)n);
    }
    fmi2FreeInstance(c);
    free(table);
    return sink == sink ? 0 : 5;
}
