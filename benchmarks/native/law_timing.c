/* Law (11) of the native ArmController, timed in C: benchmarks/native.py.
 *
 * usage: law_timing INPUTS.bin N PASSES R TAU_OUT.bin
 * INPUTS.bin holds N rows of 10 doubles (x_hat[4], q_ref[2], q_dot_ref[2],
 * q_ddot_ref[2]) recorded from a closed loop. The controller is instantiated and
 * configured through the model interface the FMI glue calls (native/src/npc_model.h;
 * R_11 = R_22 = R), then the model file's torque() (eq. (11), the very function
 * fmi2GetReal evaluates) runs over the N rows,
 * PASSES times; each pass prints "PASS ns_per_evaluation". TAU_OUT.bin receives the N
 * torques (from an untimed pass first), for the caller to compare with the Python law. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ArmController.c"

static void logger(npc_host *host, fmi2Status status, const char *category,
                   const char *text) {
    (void)host; (void)category;
    fprintf(stderr, "law_timing status %d: %s\n", (int)status, text);
}

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 6) {
        fprintf(stderr, "usage: law_timing INPUTS.bin N PASSES R TAU_OUT.bin\n");
        return 2;
    }
    long n = atol(argv[2]), passes = atol(argv[3]);
    double weight = atof(argv[4]);
    double *rows = malloc(sizeof(double) * 10 * (size_t)n);
    double *taus = malloc(sizeof(double) * 2 * (size_t)n);
    FILE *f = fopen(argv[1], "rb");
    if (!rows || !taus || !f || fread(rows, sizeof(double) * 10, (size_t)n, f) != (size_t)n) {
        fprintf(stderr, "law_timing: cannot read %ld rows from %s\n", n, argv[1]);
        return 2;
    }
    fclose(f);
    npc_host host;
    npc_declaration decl;
    npc_model *m = NULL;
    memset(&host, 0, sizeof host);
    host.log = logger;
    fmi2ValueReference vrs[2] = {vr_R_11, vr_R_22};
    fmi2Real values[2] = {weight, weight};
    if (npc_model_declare(&host, NULL, &decl) ||
        !(m = npc_model_instantiate(&host, &decl, "law_timing", NULL, 0, 0)) ||
        npc_model_setup_experiment(m, 0.0, 0, 0.0, 0, 0.0) != fmi2OK ||
        npc_model_enter_initialization(m) != fmi2OK ||
        npc_model_set(m, NPC_REAL, vrs, 2, values) != fmi2OK ||
        npc_model_exit_initialization(m) != fmi2OK) {
        fprintf(stderr, "law_timing: the controller did not initialise: %s\n", host.message);
        return 3;
    }
    npc_instance *c = npc_slave_instance(m);
    const ModelState *s = STATE(c);
    volatile double sink = 0.0;
    for (long i = 0; i < n; i++) { /* untimed: the torques to compare with Python's */
        const double *r = rows + 10 * i;
        if (torque(c, s, r, r + 4, r + 6, r + 8, NULL, taus + 2 * i)) return 4;
    }
    for (long p = 0; p < passes; p++) {
        double t0 = now_ns();
        for (long i = 0; i < n; i++) {
            const double *r = rows + 10 * i;
            double tau[2];
            if (torque(c, s, r, r + 4, r + 6, r + 8, NULL, tau)) return 4;
            sink += tau[0];
        }
        double t1 = now_ns();
        printf("PASS %.3f\n", (t1 - t0) / (double)n);
    }
    f = fopen(argv[5], "wb");
    if (!f || fwrite(taus, sizeof(double) * 2, (size_t)n, f) != (size_t)n) return 2;
    fclose(f);
    npc_model_free(m);
    free(rows);
    free(taus);
    return sink == sink ? 0 : 5;
}
