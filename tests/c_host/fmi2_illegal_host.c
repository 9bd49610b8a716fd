/* A C host that makes every illegal call a host can make with a pointer: after
 * fmi2FreeInstance, twice fmi2FreeInstance, a NULL instance, NULL arrays and state
 * pointers, a short or foreign serialised state, a step of 1e9 s, unknown log categories,
 * fmi2Instantiate with bad arguments. Built and run under AddressSanitizer and UBSan by
 * tests/fmi/test_native.py: any use of freed memory, overflow or undefined behaviour in
 * the FMU aborts the host.
 *
 * usage: fmi2_illegal_host LIB RESOURCE_URI GUID
 * prints "CASE <name> <status>" per call (status: the fmi2Status, or 0/1 for NULL/non-NULL
 * from fmi2Instantiate), then "DONE". */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name)

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)instance;
    (void)category;
    (void)message;
    (void)status; /* the messages are tested elsewhere; here only that nothing breaks */
}

#define CASE(name, expr) printf("CASE %s %d\n", name, (int)(expr))

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: %s LIB RESOURCE_URI GUID\n", argv[0]);
        return 2;
    }
    setvbuf(stdout, NULL, _IOLBF, 0); /* every line out even if a sanitizer aborts */
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "%s\n", dlerror());
        return 2;
    }
    LOAD(fmi2Instantiate);
    LOAD(fmi2FreeInstance);
    LOAD(fmi2SetupExperiment);
    LOAD(fmi2EnterInitializationMode);
    LOAD(fmi2ExitInitializationMode);
    LOAD(fmi2Terminate);
    LOAD(fmi2Reset);
    LOAD(fmi2DoStep);
    LOAD(fmi2GetReal);
    LOAD(fmi2SetReal);
    LOAD(fmi2GetBoolean);
    LOAD(fmi2SetInteger);
    LOAD(fmi2SetDebugLogging);
    LOAD(fmi2GetFMUstate);
    LOAD(fmi2SetFMUstate);
    LOAD(fmi2FreeFMUstate);
    LOAD(fmi2SerializedFMUstateSize);
    LOAD(fmi2SerializeFMUstate);
    LOAD(fmi2DeSerializeFMUstate);
    LOAD(fmi2GetRealStatus);
    LOAD(fmi2CancelStep);
    const char *uri = argv[2], *guid = argv[3];
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference vr0 = 0;
    fmi2Real r = 0.0;
    fmi2Boolean b = fmi2False;
    fmi2Integer k = 0;

    /* fmi2Instantiate with bad arguments: NULL, never a crash */
    CASE("instantiate-null-name", fmi2Instantiate(NULL, fmi2CoSimulation, guid, uri, &cb, 0, 0) != NULL);
    CASE("instantiate-empty-name", fmi2Instantiate("", fmi2CoSimulation, guid, uri, &cb, 0, 0) != NULL);
    CASE("instantiate-model-exchange", fmi2Instantiate("x", fmi2ModelExchange, guid, uri, &cb, 0, 0) != NULL);
    CASE("instantiate-wrong-guid", fmi2Instantiate("x", fmi2CoSimulation, "{0}", uri, &cb, 0, 0) != NULL);
    CASE("instantiate-null-guid", fmi2Instantiate("x", fmi2CoSimulation, NULL, uri, &cb, 0, 0) != NULL);

    /* a NULL instance, in every kind of call */
    CASE("null-setup", fmi2SetupExperiment(NULL, 0, 0.0, 0.0, 0, 0.0));
    CASE("null-step", fmi2DoStep(NULL, 0.0, 1e-3, 0));
    CASE("null-get", fmi2GetReal(NULL, &vr0, 1, &r));
    CASE("null-set", fmi2SetReal(NULL, &vr0, 1, &r));
    CASE("null-getstate", fmi2GetFMUstate(NULL, NULL));
    CASE("null-reset", fmi2Reset(NULL));
    fmi2FreeInstance(NULL);

    /* an instance without callbacks: messages go to stderr */
    fmi2Component quiet = fmi2Instantiate("quiet", fmi2CoSimulation, guid, uri, NULL, 0, 0);
    CASE("instantiate-no-callbacks", quiet != NULL);
    CASE("quiet-illegal-step", fmi2DoStep(quiet, 0.0, 1e-3, 0));
    fmi2FreeInstance(quiet);

    fmi2Component c = fmi2Instantiate("illegal", fmi2CoSimulation, guid, uri, &cb, 0, 1);
    CASE("instantiate", c != NULL);
    if (c == NULL)
        return 1;
    /* NULL arrays and pointers on a live instance */
    CASE("debug-logging-null-categories", fmi2SetDebugLogging(c, 1, 2, NULL));
    {
        const char *unknown[] = {"logAll", "noSuchCategory"};
        CASE("debug-logging-unknown-category", fmi2SetDebugLogging(c, 1, 2, unknown));
        const char *null_entry[] = {NULL};
        CASE("debug-logging-null-category", fmi2SetDebugLogging(c, 1, 1, null_entry));
    }
    CASE("setup-nan-start", fmi2SetupExperiment(c, 0, 0.0, NAN, 0, 0.0));
    CASE("setup-stop-before-start", fmi2SetupExperiment(c, 0, 0.0, 1.0, 1, 0.5));
    CASE("set-null-vr", fmi2SetReal(c, NULL, 1, &r));
    CASE("set-null-values", fmi2SetReal(c, &vr0, 1, NULL));
    CASE("set-none-null", fmi2SetReal(c, NULL, 0, NULL));
    CASE("set-integer-unknown-vr", fmi2SetInteger(c, &vr0, 1, &k));
    CASE("setup", fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0));
    CASE("enter", fmi2EnterInitializationMode(c));
    CASE("exit", fmi2ExitInitializationMode(c));
    CASE("get-null-vr", fmi2GetReal(c, NULL, 1, &r));
    CASE("get-null-values", fmi2GetBoolean(c, &vr0, 1, NULL));
    CASE("get-vr-max", fmi2GetReal(c, (fmi2ValueReference[]){0xffffffffu}, 1, &r));
    CASE("get-boolean-of-a-real", fmi2GetBoolean(c, &vr0, 1, &b));
    CASE("status-null-value", fmi2GetRealStatus(c, fmi2LastSuccessfulTime, NULL));
    CASE("cancel", fmi2CancelStep(c));
    CASE("step-nan-size", fmi2DoStep(c, 0.0, NAN, 0));
    CASE("step-nan-time", fmi2DoStep(c, NAN, 1e-3, 0));
    CASE("getstate-null", fmi2GetFMUstate(c, NULL));
    CASE("setstate-null", fmi2SetFMUstate(c, NULL));
    CASE("freestate-null", fmi2FreeFMUstate(c, NULL));
    {
        fmi2FMUstate none = NULL;
        CASE("freestate-null-state", fmi2FreeFMUstate(c, &none));
        char junk[64] = {0};
        CASE("setstate-junk", fmi2SetFMUstate(c, (fmi2FMUstate)junk));
        CASE("size-junk", fmi2SerializedFMUstateSize(c, (fmi2FMUstate)junk, NULL));
    }
    fmi2FMUstate state = NULL;
    CASE("getstate", fmi2GetFMUstate(c, &state));
    CASE("getstate-again", fmi2GetFMUstate(c, &state)); /* reuses the record */
    size_t size = 0;
    CASE("size-null", fmi2SerializedFMUstateSize(c, state, NULL));
    CASE("size", fmi2SerializedFMUstateSize(c, state, &size));
    char *bytes = malloc(size + 1);
    CASE("serialize-short-buffer", fmi2SerializeFMUstate(c, state, bytes, size - 1));
    CASE("serialize-null-buffer", fmi2SerializeFMUstate(c, state, NULL, size));
    CASE("serialize", fmi2SerializeFMUstate(c, state, bytes, size));
    fmi2FMUstate copy = NULL;
    CASE("deserialize-null", fmi2DeSerializeFMUstate(c, NULL, size, &copy));
    CASE("deserialize-truncated", fmi2DeSerializeFMUstate(c, bytes, size - 1, &copy));
    CASE("deserialize-too-long", fmi2DeSerializeFMUstate(c, bytes, size + 1, &copy));
    CASE("deserialize-null-state", fmi2DeSerializeFMUstate(c, bytes, size, NULL));
    bytes[0] ^= 1;
    CASE("deserialize-bad-magic", fmi2DeSerializeFMUstate(c, bytes, size, &copy));
    bytes[0] ^= 1;
    bytes[12] ^= 1; /* inside the GUID */
    CASE("deserialize-other-guid", fmi2DeSerializeFMUstate(c, bytes, size, &copy));
    bytes[12] ^= 1;
    CASE("deserialize", fmi2DeSerializeFMUstate(c, bytes, size, &copy));
    CASE("setstate", fmi2SetFMUstate(c, copy));
    CASE("step", fmi2DoStep(c, 0.0, 1e-3, 0));
    CASE("freestate", fmi2FreeFMUstate(c, &copy));
    CASE("freestate-twice", fmi2FreeFMUstate(c, &copy)); /* *copy is NULL now */
    CASE("freestate-last", fmi2FreeFMUstate(c, &state));
    free(bytes);
    CASE("step-1e9", fmi2DoStep(c, 1e-3, 1e9, 0)); /* refused or done, in bounded time */
    CASE("terminate", fmi2Terminate(c));
    CASE("terminate-twice", fmi2Terminate(c));
    CASE("reset", fmi2Reset(c));
    CASE("exit-after-reset", fmi2ExitInitializationMode(c));

    /* after fmi2FreeInstance: ignored, and no byte of freed memory is read */
    fmi2FreeInstance(c);
    CASE("step-after-free", fmi2DoStep(c, 0.0, 1e-3, 0));
    CASE("get-after-free", fmi2GetReal(c, &vr0, 1, &r));
    CASE("set-after-free", fmi2SetReal(c, &vr0, 1, &r));
    CASE("getstate-after-free", fmi2GetFMUstate(c, &state));
    CASE("reset-after-free", fmi2Reset(c));
    CASE("terminate-after-free", fmi2Terminate(c));
    CASE("logging-after-free", fmi2SetDebugLogging(c, 0, 0, NULL));
    fmi2FreeInstance(c); /* twice */
    CASE("freed-twice", 0);
    puts("DONE");
    dlclose(lib);
    return 0;
}
