/* FMI 2.0 co-simulation host that runs several FMUs in one process (tests of issue 11).
 *
 * usage: matrix_host MODE NSTEPS DT  FMU...   with FMU = NAME:LIB:URI:GUID:VRS
 *   VRS   comma-separated value references of Real outputs to print ("" for none)
 *   MODE  "seq"        each FMU in turn: instantiate, initialise, NSTEPS steps, free;
 *         "mix"        instantiate all, step them interleaved, free in reverse order;
 *         "mix-rm"     as mix, and delete each FMU's extracted folder (the parent of
 *                      resources/) right after freeing it, then instantiate the first
 *                      FMU again from a fresh copy made before the run (URI + ".copy")
 *                      and step it;
 *         "nofree"     as mix, then return from main without freeing anything.
 * Prints "OK NAME v1 v2 ..." (values after the last step) or "FAILED NAME where status",
 * and "EXIT" just before returning 0. Every FMU gets its own dlopen(RTLD_LOCAL). */
#define _XOPEN_SOURCE 700
#include <dlfcn.h>
#include <ftw.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define MAXF 16
#define MAXV 16

typedef struct {
    char name[64], lib[1024], uri[1024], guid[128];
    fmi2ValueReference vr[MAXV];
    size_t nvr;
    void *h;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2DoStepTYPE *step;
    fmi2GetRealTYPE *get;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    int failed;
    double t;
} fmu_t;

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

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int load(fmu_t *f)
{
    f->h = dlopen(f->lib, RTLD_NOW | RTLD_LOCAL);
    if (!f->h) {
        printf("FAILED %s dlopen %s\n", f->name, dlerror());
        return -1;
    }
#define SYM(field, sym) f->field = (void *)dlsym(f->h, sym); \
    if (!f->field) { printf("FAILED %s dlsym %s\n", f->name, sym); return -1; }
    SYM(instantiate, "fmi2Instantiate")
    SYM(setup, "fmi2SetupExperiment")
    SYM(enter, "fmi2EnterInitializationMode")
    SYM(exit_init, "fmi2ExitInitializationMode")
    SYM(step, "fmi2DoStep")
    SYM(get, "fmi2GetReal")
    SYM(terminate, "fmi2Terminate")
    SYM(free_instance, "fmi2FreeInstance")
#undef SYM
    return 0;
}

static int start(fmu_t *f)
{
    f->c = f->instantiate(f->name, fmi2CoSimulation, f->guid, f->uri, &callbacks, fmi2False,
                          fmi2True);
    if (!f->c) {
        printf("FAILED %s instantiate\n", f->name);
        f->failed = 1;
        return -1;
    }
    fmi2Status st = f->setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    if (st == fmi2OK) st = f->enter(f->c);
    if (st == fmi2OK) st = f->exit_init(f->c);
    if (st != fmi2OK) {
        printf("FAILED %s init %d\n", f->name, (int)st);
        f->failed = 1;
        return -1;
    }
    f->t = 0.0;
    return 0;
}

static int step(fmu_t *f, double dt)
{
    fmi2Status st = f->step(f->c, f->t, dt, fmi2True);
    if (st != fmi2OK) {
        printf("FAILED %s step t=%g %d\n", f->name, f->t, (int)st);
        f->failed = 1;
        return -1;
    }
    f->t += dt;
    return 0;
}

static void report(fmu_t *f, int steps)
{
    double v[MAXV];
    if (f->nvr && f->get(f->c, f->vr, f->nvr, v) != fmi2OK) {
        printf("FAILED %s getReal\n", f->name);
        f->failed = 1;
        return;
    }
    printf("OK %s steps=%d", f->name, steps);
    for (size_t i = 0; i < f->nvr; i++)
        printf(" %.17g", v[i]);
    printf("\n");
}

static void stop(fmu_t *f)
{
    if (f->c) {
        f->terminate(f->c);
        f->free_instance(f->c);
        f->c = NULL;
    }
}

static int rm_entry(const char *path, const struct stat *sb, int flag, struct FTW *ftw)
{
    (void)sb; (void)flag; (void)ftw;
    return remove(path);
}

/* The extracted folder: the URI's path without "file://" and without "/resources". */
static void remove_extracted(const char *uri)
{
    char dir[1024];
    snprintf(dir, sizeof dir, "%s", uri + strlen("file://"));
    char *r = strstr(dir, "/resources");
    if (r) *r = '\0';
    nftw(dir, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
}

static int parse(fmu_t *f, char *arg)
{
    char *save = NULL;
    char *parts[5] = {0};
    parts[0] = strtok_r(arg, "|", &save);
    for (int i = 1; i < 5; i++)
        parts[i] = strtok_r(NULL, "|", &save);
    if (!parts[3]) return -1;
    snprintf(f->name, sizeof f->name, "%s", parts[0]);
    snprintf(f->lib, sizeof f->lib, "%s", parts[1]);
    snprintf(f->uri, sizeof f->uri, "%s", parts[2]);
    snprintf(f->guid, sizeof f->guid, "%s", parts[3]);
    f->nvr = 0;
    if (parts[4]) {
        char *s2 = NULL;
        for (char *v = strtok_r(parts[4], ",", &s2); v && f->nvr < MAXV; v = strtok_r(NULL, ",", &s2))
            f->vr[f->nvr++] = (fmi2ValueReference)strtoul(v, NULL, 10);
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc < 5) {
        fprintf(stderr, "usage: matrix_host MODE NSTEPS DT NAME|LIB|URI|GUID|VRS ...\n");
        return 2;
    }
    const char *mode = argv[1];
    int nsteps = atoi(argv[2]);
    double dt = atof(argv[3]);
    static fmu_t fmus[MAXF];
    int n = 0;
    for (int i = 4; i < argc && n < MAXF; i++, n++)
        if (parse(&fmus[n], argv[i])) {
            fprintf(stderr, "bad FMU argument %s\n", argv[i]);
            return 2;
        }
    for (int i = 0; i < n; i++)
        if (load(&fmus[i])) fmus[i].failed = 1;
    if (strcmp(mode, "seq") == 0) {
        for (int i = 0; i < n; i++) {
            fmu_t *f = &fmus[i];
            if (f->failed || start(f)) { stop(f); continue; }
            int k = 0;
            while (k < nsteps && step(f, dt) == 0) k++;
            if (!f->failed) report(f, k);
            stop(f);
        }
    } else {
        for (int i = 0; i < n; i++)
            if (!fmus[i].failed) start(&fmus[i]);
        for (int k = 0; k < nsteps; k++)
            for (int i = 0; i < n; i++)
                if (!fmus[i].failed) step(&fmus[i], dt);
        for (int i = 0; i < n; i++)
            if (!fmus[i].failed) report(&fmus[i], nsteps);
        if (strcmp(mode, "nofree") == 0) {
            printf("EXIT\n");
            fflush(stdout);
            return 0;
        }
        for (int i = n - 1; i >= 0; i--) {
            stop(&fmus[i]);
            if (strcmp(mode, "mix-rm") == 0)
                remove_extracted(fmus[i].uri);
        }
        if (strcmp(mode, "mix-rm") == 0 && n > 0) {
            /* again, from a second extraction of the first FMU */
            fmu_t *f = &fmus[0];
            char uri[1024];
            snprintf(uri, sizeof uri, "%s", f->uri);
            char *r = strstr(uri, "/resources");
            if (r && (size_t)(r - uri) + 16 < sizeof uri) memcpy(r, ".copy/resources", 16);
            snprintf(f->uri, sizeof f->uri, "%s", uri);
            f->failed = 0;
            snprintf(f->name, sizeof f->name, "%s", "again");
            if (start(f) == 0) {
                int k = 0;
                while (k < nsteps && step(f, dt) == 0) k++;
                if (!f->failed) report(f, k);
                stop(f);
            }
        }
    }
    printf("EXIT\n");
    fflush(stdout);
    return 0;
}
