/* A co-simulation loop of native FMUs driven from C, timed: the physical floor of
 * benchmarks/master.py (issue 22).
 *
 * usage: loop_timing PLAN
 * PLAN is a text file written by benchmarks/master.py from the master's own exchange
 * order (taylor_npc.cosim.master._exchange), so this loop makes the FMI calls the
 * master makes, with nothing around them: no Python, no record, no checks of the
 * values, every FMU due at every step.
 *
 *   fmus N
 *   fmu LIB GUID RESOURCE_URI NREAL (VR VALUE)... NBOOL (VR VALUE)...   (N times)
 *   ports M
 *   port FMU KIND N VR... SLOT...    (M times; KIND 2 is fmi2SetReal, else fmi2GetReal)
 *   slots S
 *   run STEPS DT PASSES
 *
 * Each FMU is loaded, instantiated, set up at t = 0, its parameters set, initialised
 * with one pass of the ports; then PASSES times STEPS steps of the ports followed by
 * fmi2DoStep of every FMU, and "PASS ns_per_step" printed per pass. */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

#define MAX_FMUS 16
#define MAX_PORTS 64
#define MAX_VALUES 64

typedef struct {
    fmi2Component c;
    fmi2SetRealTYPE *setReal;
    fmi2GetRealTYPE *getReal;
    fmi2DoStepTYPE *doStep;
    fmi2ExitInitializationModeTYPE *exitInit;
} fmu_t;

typedef struct {
    int fmu, kind, n;
    fmi2ValueReference vr[MAX_VALUES];
    int slot[MAX_VALUES];
} port_t;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)category;
    if (status > fmi2OK) fprintf(stderr, "%s status %d: %s\n", name, (int)status, message);
}

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static int fail(const char *what) {
    fprintf(stderr, "loop_timing: %s\n", what);
    return 3;
}

static int exchange(fmu_t *fmus, port_t *ports, int n_ports, double *slots) {
    fmi2Real v[MAX_VALUES];
    for (int p = 0; p < n_ports; p++) {
        port_t *q = &ports[p];
        fmu_t *f = &fmus[q->fmu];
        if (q->kind == 2) {
            for (int i = 0; i < q->n; i++) v[i] = slots[q->slot[i]];
            if (f->setReal(f->c, q->vr, (size_t)q->n, v) > fmi2Warning) return 1;
        } else {
            if (f->getReal(f->c, q->vr, (size_t)q->n, v) > fmi2Warning) return 1;
            for (int i = 0; i < q->n; i++) slots[q->slot[i]] = v[i];
        }
    }
    return 0;
}

int main(int argc, char **argv) {
    static fmu_t fmus[MAX_FMUS];
    static port_t ports[MAX_PORTS];
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    char lib[4096], guid[256], uri[4096];
    int n_fmus, n_ports, n_slots, passes;
    long steps;
    double dt;
    if (argc != 2) return fail("usage: loop_timing PLAN");
    FILE *in = fopen(argv[1], "r");
    if (!in || fscanf(in, " fmus %d", &n_fmus) != 1 || n_fmus > MAX_FMUS) return fail("bad plan");
    for (int i = 0; i < n_fmus; i++) {
        int nr, nb;
        if (fscanf(in, " fmu %4095s %255s %4095s %d", lib, guid, uri, &nr) != 4) return fail("bad fmu");
        void *h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
        if (!h) return fail(dlerror());
        fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(h, "fmi2Instantiate");
        fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)dlsym(h, "fmi2SetupExperiment");
        fmi2EnterInitializationModeTYPE *enter =
            (fmi2EnterInitializationModeTYPE *)dlsym(h, "fmi2EnterInitializationMode");
        fmi2SetBooleanTYPE *setBoolean = (fmi2SetBooleanTYPE *)dlsym(h, "fmi2SetBoolean");
        fmus[i].setReal = (fmi2SetRealTYPE *)dlsym(h, "fmi2SetReal");
        fmus[i].getReal = (fmi2GetRealTYPE *)dlsym(h, "fmi2GetReal");
        fmus[i].doStep = (fmi2DoStepTYPE *)dlsym(h, "fmi2DoStep");
        if (!inst || !setup || !enter || !setBoolean || !fmus[i].setReal || !fmus[i].getReal ||
            !fmus[i].doStep)
            return fail("an FMI function is missing");
        fmus[i].c = inst("loop_timing", fmi2CoSimulation, guid, uri, &cb, fmi2False, fmi2False);
        if (!fmus[i].c || setup(fmus[i].c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning)
            return fail("instantiate or setup failed");
        for (int j = 0; j < nr; j++) {
            fmi2ValueReference vr;
            fmi2Real x;
            if (fscanf(in, " %u %lf", &vr, &x) != 2 || fmus[i].setReal(fmus[i].c, &vr, 1, &x) > fmi2Warning)
                return fail("bad real parameter");
        }
        if (fscanf(in, " %d", &nb) != 1) return fail("bad boolean count");
        for (int j = 0; j < nb; j++) {
            fmi2ValueReference vr;
            int b;
            if (fscanf(in, " %u %d", &vr, &b) != 2) return fail("bad boolean parameter");
            fmi2Boolean x = b ? fmi2True : fmi2False;
            if (setBoolean(fmus[i].c, &vr, 1, &x) > fmi2Warning) return fail("setBoolean failed");
        }
        if (enter(fmus[i].c) > fmi2Warning) return fail("enter initialisation failed");
        fmus[i].exitInit = (fmi2ExitInitializationModeTYPE *)dlsym(h, "fmi2ExitInitializationMode");
        if (!fmus[i].exitInit) return fail("no fmi2ExitInitializationMode");
    }
    if (fscanf(in, " ports %d", &n_ports) != 1 || n_ports > MAX_PORTS) return fail("bad ports");
    for (int p = 0; p < n_ports; p++) {
        port_t *q = &ports[p];
        if (fscanf(in, " port %d %d %d", &q->fmu, &q->kind, &q->n) != 3 || q->n > MAX_VALUES ||
            q->fmu < 0 || q->fmu >= n_fmus)
            return fail("bad port");
        for (int i = 0; i < q->n; i++)
            if (fscanf(in, " %u", &q->vr[i]) != 1) return fail("bad port vr");
        for (int i = 0; i < q->n; i++)
            if (fscanf(in, " %d", &q->slot[i]) != 1) return fail("bad port slot");
    }
    if (fscanf(in, " slots %d run %ld %lf %d", &n_slots, &steps, &dt, &passes) != 4) return fail("bad run");
    fclose(in);
    double *slots = calloc((size_t)n_slots, sizeof(double));
    for (int p = 0; p < n_ports; p++)
        for (int i = 0; i < ports[p].n; i++)
            if (ports[p].slot[i] < 0 || ports[p].slot[i] >= n_slots) return fail("bad slot");
    if (!slots || exchange(fmus, ports, n_ports, slots)) return fail("initial exchange failed");
    for (int i = 0; i < n_fmus; i++)
        if (fmus[i].exitInit(fmus[i].c) > fmi2Warning) return fail("exit initialisation failed");
    long k = 0;
    for (int pass = 0; pass < passes; pass++) {
        double t0 = now_ns();
        for (long s = 0; s < steps; s++, k++) {
            if (exchange(fmus, ports, n_ports, slots)) return fail("exchange failed");
            for (int i = 0; i < n_fmus; i++)
                if (fmus[i].doStep(fmus[i].c, (double)k * dt, dt, fmi2True) > fmi2Warning)
                    return fail("doStep failed");
        }
        printf("PASS %.1f\n", (now_ns() - t0) / (double)steps);
    }
    return 0;
}
