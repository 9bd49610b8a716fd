/* Two FMUs in one non-Python process: ArmController and TwoLinkArm in closed loop.
 * usage: loop_host CTL_LIB CTL_URI CTL_GUID ARM_LIB ARM_URI ARM_GUID NSTEPS DT
 *                  CTL_Y0..3 CTL_TAU0..1 ARM_TAU0..1 ARM_Y0..3   (value references)
 * Each step: y = arm outputs; set y into the controller; read its torque (direct
 * feedthrough); set it into the arm; doStep both. Prints the last y and tau. */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    (void)category;
    if (status >= fmi2Warning) printf("LOG %s status=%d: %s\n", name, (int)status, message);
}

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2DoStepTYPE *step;
    fmi2GetRealTYPE *get;
    fmi2SetRealTYPE *set;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2Component c;
} Fmu;

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int load(Fmu *f, const char *lib, const char *uri, const char *guid, const char *name) {
    void *h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!h) { printf("DLOPEN_FAILED %s\n", dlerror()); return 1; }
    f->instantiate = (fmi2InstantiateTYPE *)dlsym(h, "fmi2Instantiate");
    f->setup = (fmi2SetupExperimentTYPE *)dlsym(h, "fmi2SetupExperiment");
    f->enter = (fmi2EnterInitializationModeTYPE *)dlsym(h, "fmi2EnterInitializationMode");
    f->exit_init = (fmi2ExitInitializationModeTYPE *)dlsym(h, "fmi2ExitInitializationMode");
    f->step = (fmi2DoStepTYPE *)dlsym(h, "fmi2DoStep");
    f->get = (fmi2GetRealTYPE *)dlsym(h, "fmi2GetReal");
    f->set = (fmi2SetRealTYPE *)dlsym(h, "fmi2SetReal");
    f->free_instance = (fmi2FreeInstanceTYPE *)dlsym(h, "fmi2FreeInstance");
    f->c = f->instantiate(name, fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (!f->c) { printf("INSTANTIATE_FAILED %s\n", name); return 2; }
    if (f->setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return 3;
    if (f->enter(f->c) != fmi2OK) return 3;
    return f->exit_init(f->c) != fmi2OK ? 3 : 0;
}

int main(int argc, char **argv) {
    if (argc != 21) { fprintf(stderr, "usage: see the header\n"); return 2; }
    Fmu ctl, arm;
    if (load(&ctl, argv[1], argv[2], argv[3], "ctl") || load(&arm, argv[4], argv[5], argv[6], "arm"))
        return 3;
    int nsteps = atoi(argv[7]);
    double dt = atof(argv[8]);
    fmi2ValueReference cy[4], ctau[2], atau[2], ay[4];
    for (int i = 0; i < 4; i++) cy[i] = (fmi2ValueReference)atoi(argv[9 + i]);
    for (int i = 0; i < 2; i++) ctau[i] = (fmi2ValueReference)atoi(argv[13 + i]);
    for (int i = 0; i < 2; i++) atau[i] = (fmi2ValueReference)atoi(argv[15 + i]);
    for (int i = 0; i < 4; i++) ay[i] = (fmi2ValueReference)atoi(argv[17 + i]);
    double y[4], tau[2];
    for (int k = 0; k < nsteps; k++) {
        if (arm.get(arm.c, ay, 4, y) || ctl.set(ctl.c, cy, 4, y) || ctl.get(ctl.c, ctau, 2, tau) ||
            arm.set(arm.c, atau, 2, tau)) { printf("EXCHANGE_FAILED %d\n", k); return 4; }
        if (ctl.step(ctl.c, k * dt, dt, fmi2True) || arm.step(arm.c, k * dt, dt, fmi2True)) {
            printf("STEP_FAILED %d\n", k);
            return 4;
        }
    }
    arm.get(arm.c, ay, 4, y);
    printf("RESULT %.17g %.17g %.17g %.17g %.17g %.17g\n", y[0], y[1], y[2], y[3], tau[0], tau[1]);
    ctl.free_instance(ctl.c);
    arm.free_instance(arm.c);
    printf("FREED\n");
    return 0;
}
