/* The co-simulation master's stepping loop in C (issue 22): taylor_npc.cosim.kernel.
 *
 * master.py does everything that happens once per run in Python, with fmpy: it loads
 * the FMUs, instantiates and initialises them, orders the exchange along the
 * feedthrough graph and allocates every array below. npc_run() then takes many
 * communication steps in one call. At each communication point t_k it
 *
 *   1. exchanges values: the ports of the exchange order, each one fmi2GetReal (into
 *      the cache of signal values) or one fmi2SetReal (from it), skipping the FMUs
 *      that are not due at t_k;
 *   2. copies the cache into row k of the record;
 *   3. calls fmi2DoStep of every FMU due at t_k, in the system file's order.
 *
 * It returns to Python at the end of the run, at k_end (a progress tick: Python handles
 * signals and calls again), or at the first event Python must turn into the run's
 * error: an FMI call returning more than fmi2Warning, or a non-finite output. The FMI
 * calls, their order and their arguments are those of the reference engine (the
 * Python loop in master.py), so the two engines record bitwise identical values.
 *
 * No allocation, no global state, no Python API: the FMU functions are called through
 * the pointers of the libraries fmpy loaded, and the library is loaded with ctypes. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <string.h>
#include <time.h>

#include "fmi2FunctionTypes.h"

/* Bumped whenever a struct below changes: kernel.py refuses a library built from an
 * older kernel.c (an editable install whose extension was not rebuilt). */
#define NPC_KERNEL_ABI 1

enum npc_port_kind { NPC_GET_OUTPUT = 0, NPC_GET_OTHER = 1, NPC_SET = 2 };
enum npc_event { NPC_TICK = 0, NPC_END = 1, NPC_STATUS = 2, NPC_NONFINITE = 3 };
enum npc_function { NPC_DO_STEP = 0, NPC_GET_REAL = 1, NPC_SET_REAL = 2 };

/* One FMU instance. */
typedef struct {
    fmi2Component component;
    fmi2DoStepTYPE *doStep;
    fmi2GetRealTYPE *getReal;
    fmi2SetRealTYPE *setReal;
    int step; /* due every `step` base steps (multirate) */
} npc_fmu;

/* A fixed set of Real variables of one FMU, read or written with one call. */
typedef struct {
    int fmu;  /* index in npc_loop.fmus */
    int kind; /* enum npc_port_kind: outputs are checked to be finite, other reads not */
    int n;
    const fmi2ValueReference *vr;
    const int *column; /* the cache column of each value */
    fmi2Real *value;   /* n values: the buffer of the call */
} npc_port;

typedef struct {
    int n_fmus;
    npc_fmu *fmus;
    npc_port *ports;
    /* exchange orders (indices into ports): Gauss-Seidel at every point, or Jacobi
     * (every read before any write) at every point after the first */
    int n_gauss_seidel;
    const int *gauss_seidel;
    int n_jacobi;
    const int *jacobi;
    int use_jacobi;
    int n_times; /* communication points, the last one is the stop time */
    const double *times;
    int n_columns;
    double *cache;   /* the current value of every signal */
    double *record;  /* n_times x n_columns, row-major */
    double *seconds; /* NULL, or per FMU the seconds spent in doStep, getReal, setReal */
    unsigned char *due; /* n_fmus, scratch */
    /* state and event, written by npc_run */
    int k;     /* the next communication point to take */
    int rows;  /* rows of the record written */
    int fmu;   /* NPC_STATUS: the FMU and function (enum npc_function) and its status */
    int function;
    int status;
    int port;  /* NPC_NONFINITE: the port and the index of its first non-finite value */
    int index;
} npc_loop;

int npc_kernel_abi(void) { return NPC_KERNEL_ABI; }

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int failed(npc_loop *L, int fmu, int function, fmi2Status status) {
    L->fmu = fmu;
    L->function = function;
    L->status = (int)status;
    return NPC_STATUS;
}

/* One port's call; 0, or the event that ends the call of npc_run. */
static int exchange(npc_loop *L, int p) {
    const npc_port *port = &L->ports[p];
    const npc_fmu *f = &L->fmus[port->fmu];
    double t0 = L->seconds ? now_s() : 0.0;
    int i;
    fmi2Status status;
    if (port->kind == NPC_SET) {
        for (i = 0; i < port->n; i++) port->value[i] = L->cache[port->column[i]];
        status = f->setReal(f->component, port->vr, (size_t)port->n, port->value);
        if (L->seconds) L->seconds[3 * port->fmu + NPC_SET_REAL] += now_s() - t0;
        return status > fmi2Warning ? failed(L, port->fmu, NPC_SET_REAL, status) : 0;
    }
    status = f->getReal(f->component, port->vr, (size_t)port->n, port->value);
    if (L->seconds) L->seconds[3 * port->fmu + NPC_GET_REAL] += now_s() - t0;
    if (status > fmi2Warning) return failed(L, port->fmu, NPC_GET_REAL, status);
    if (port->kind == NPC_GET_OUTPUT)
        for (i = 0; i < port->n; i++)
            if (!isfinite(port->value[i])) {
                L->port = p;
                L->index = i;
                return NPC_NONFINITE;
            }
    for (i = 0; i < port->n; i++) L->cache[port->column[i]] = port->value[i];
    return 0;
}

/* Take the communication points L->k .. k_end - 1 (see the top of the file). */
int npc_run(npc_loop *L, int k_end) {
    const int last = L->n_times - 1;
    if (k_end > L->n_times) k_end = L->n_times;
    for (; L->k < k_end; L->k++) {
        const int k = L->k;
        const int jacobi = L->use_jacobi && k > 0;
        const int *order = jacobi ? L->jacobi : L->gauss_seidel;
        const int n_order = jacobi ? L->n_jacobi : L->n_gauss_seidel;
        int i, event;
        for (i = 0; i < L->n_fmus; i++) /* at the stop time every FMU has arrived */
            L->due[i] = (unsigned char)(k == last || k % L->fmus[i].step == 0);
        for (i = 0; i < n_order; i++)
            if (L->due[L->ports[order[i]].fmu] && (event = exchange(L, order[i])) != 0)
                return event;
        memcpy(L->record + (size_t)k * (size_t)L->n_columns, L->cache,
               sizeof(double) * (size_t)L->n_columns);
        L->rows = k + 1;
        if (k == last) {
            L->k = k + 1;
            return NPC_END;
        }
        for (i = 0; i < L->n_fmus; i++) {
            const npc_fmu *f = &L->fmus[i];
            const int next = k + f->step < last ? k + f->step : last;
            double t0;
            fmi2Status status;
            if (!L->due[i]) continue;
            t0 = L->seconds ? now_s() : 0.0;
            status = f->doStep(f->component, L->times[k], L->times[next] - L->times[k], fmi2True);
            if (L->seconds) L->seconds[3 * i + NPC_DO_STEP] += now_s() - t0;
            if (status > fmi2Warning) return failed(L, i, NPC_DO_STEP, status);
        }
    }
    return L->k == L->n_times ? NPC_END : NPC_TICK;
}
