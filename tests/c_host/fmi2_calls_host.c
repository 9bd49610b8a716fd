/* Scripted FMI 2.0 host: runs one call per argument on one FMU and prints its status.
 *
 * usage: calls_host LIB URI GUID CALL...
 * CALL is one of
 *   inst               fmi2Instantiate (logger prints "LOG ...")
 *   setup:T0           fmi2SetupExperiment(startTime = T0)
 *   enter | exit | term | reset | cancel
 *   step:T:H           fmi2DoStep(T, H)
 *   setr:VR:V | getr:VR | setb:VR:0|1 | getb:VR | seti:VR:V | geti:VR
 *   getstate | setstate | freestate | serialize | deserialize | deser-junk
 *   free               fmi2FreeInstance (twice is allowed: the FMU must ignore it)
 *   null               fmi2DoStep and fmi2FreeInstance with a NULL instance
 * Prints "CALL <call> status=<s>" (and " value=<v>" for getters), then "EXIT". */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    va_list args;
    va_start(args, message);
    printf("LOG %s status=%d category=%s: ", name, (int)status, category ? category : "");
    vprintf(message, args);
    printf("\n");
    va_end(args);
    fflush(stdout);
}

#define LOAD(T, name) T *name = (T *)dlsym(lib, #name); \
    if (!name) { printf("DLSYM_FAILED %s\n", #name); return 4; }

int main(int argc, char **argv)
{
    if (argc < 4) {
        fprintf(stderr, "usage: calls_host LIB URI GUID CALL...\n");
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("DLOPEN_FAILED %s\n", dlerror()); return 3; }
    LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(fmi2TerminateTYPE, fmi2Terminate)
    LOAD(fmi2ResetTYPE, fmi2Reset)
    LOAD(fmi2CancelStepTYPE, fmi2CancelStep)
    LOAD(fmi2DoStepTYPE, fmi2DoStep)
    LOAD(fmi2SetRealTYPE, fmi2SetReal)
    LOAD(fmi2GetRealTYPE, fmi2GetReal)
    LOAD(fmi2SetBooleanTYPE, fmi2SetBoolean)
    LOAD(fmi2GetBooleanTYPE, fmi2GetBoolean)
    LOAD(fmi2SetIntegerTYPE, fmi2SetInteger)
    LOAD(fmi2GetIntegerTYPE, fmi2GetInteger)
    LOAD(fmi2GetFMUstateTYPE, fmi2GetFMUstate)
    LOAD(fmi2SetFMUstateTYPE, fmi2SetFMUstate)
    LOAD(fmi2FreeFMUstateTYPE, fmi2FreeFMUstate)
    LOAD(fmi2SerializedFMUstateSizeTYPE, fmi2SerializedFMUstateSize)
    LOAD(fmi2SerializeFMUstateTYPE, fmi2SerializeFMUstate)
    LOAD(fmi2DeSerializeFMUstateTYPE, fmi2DeSerializeFMUstate)
    LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = NULL;
    fmi2FMUstate state = NULL;
    static char buffer[1 << 20];
    size_t nbytes = 0;
    for (int i = 4; i < argc; i++) {
        char call[256];
        snprintf(call, sizeof call, "%s", argv[i]);
        char *a1 = strchr(call, ':'), *a2 = NULL;
        if (a1) { *a1++ = '\0'; a2 = strchr(a1, ':'); if (a2) *a2++ = '\0'; }
        fmi2ValueReference vr = a1 ? (fmi2ValueReference)strtoul(a1, NULL, 10) : 0;
        fmi2Status st = fmi2OK;
        char value[64] = "";
        if (!strcmp(call, "inst")) {
            c = fmi2Instantiate("calls", fmi2CoSimulation, argv[3], argv[2], &cb, fmi2False,
                                fmi2True);
            st = c ? fmi2OK : fmi2Error;
        } else if (!strcmp(call, "setup")) {
            st = fmi2SetupExperiment(c, fmi2False, 0.0, a1 ? atof(a1) : 0.0, fmi2False, 0.0);
        } else if (!strcmp(call, "enter")) {
            st = fmi2EnterInitializationMode(c);
        } else if (!strcmp(call, "exit")) {
            st = fmi2ExitInitializationMode(c);
        } else if (!strcmp(call, "term")) {
            st = fmi2Terminate(c);
        } else if (!strcmp(call, "reset")) {
            st = fmi2Reset(c);
        } else if (!strcmp(call, "cancel")) {
            st = fmi2CancelStep(c);
        } else if (!strcmp(call, "step")) {
            st = fmi2DoStep(c, atof(a1), atof(a2), fmi2True);
        } else if (!strcmp(call, "setr")) {
            fmi2Real v = atof(a2);
            st = fmi2SetReal(c, &vr, 1, &v);
        } else if (!strcmp(call, "getr")) {
            fmi2Real v = -1.0;
            st = fmi2GetReal(c, &vr, 1, &v);
            snprintf(value, sizeof value, " value=%.17g", v);
        } else if (!strcmp(call, "setb")) {
            fmi2Boolean v = atoi(a2);
            st = fmi2SetBoolean(c, &vr, 1, &v);
        } else if (!strcmp(call, "getb")) {
            fmi2Boolean v = -1;
            st = fmi2GetBoolean(c, &vr, 1, &v);
            snprintf(value, sizeof value, " value=%d", (int)v);
        } else if (!strcmp(call, "seti")) {
            fmi2Integer v = atoi(a2);
            st = fmi2SetInteger(c, &vr, 1, &v);
        } else if (!strcmp(call, "geti")) {
            fmi2Integer v = -1;
            st = fmi2GetInteger(c, &vr, 1, &v);
        } else if (!strcmp(call, "getstate")) {
            st = fmi2GetFMUstate(c, &state);
        } else if (!strcmp(call, "setstate")) {
            st = fmi2SetFMUstate(c, state);
        } else if (!strcmp(call, "freestate")) {
            st = fmi2FreeFMUstate(c, &state);
        } else if (!strcmp(call, "serialize")) {
            st = fmi2SerializedFMUstateSize(c, state, &nbytes);
            if (st == fmi2OK && nbytes <= sizeof buffer)
                st = fmi2SerializeFMUstate(c, state, buffer, nbytes);
        } else if (!strcmp(call, "deserialize")) {
            st = fmi2DeSerializeFMUstate(c, buffer, nbytes, &state);
        } else if (!strcmp(call, "deser-junk")) {
            for (size_t k = 0; k < 200; k++) buffer[k] = (char)(k * 37 + 11);
            fmi2FMUstate junk = NULL;
            st = fmi2DeSerializeFMUstate(c, buffer, 200, &junk);
        } else if (!strcmp(call, "free")) {
            fmi2FreeInstance(c);
        } else if (!strcmp(call, "null")) {
            st = fmi2DoStep(NULL, 0.0, 1e-3, fmi2True);
            fmi2FreeInstance(NULL);
        } else {
            fprintf(stderr, "unknown call %s\n", call);
            return 2;
        }
        printf("CALL %s status=%d%s\n", argv[i], (int)st, value);
        fflush(stdout);
    }
    printf("EXIT\n");
    return 0;
}
