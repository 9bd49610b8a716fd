/* The native twins' model implementation (npc_model.h): the C twin of the Python
 * adapters' NpcSlave (fmu_src/npc_fmu_adapter.py) over a model file's hooks (npc_fmu.h).
 *
 * It keeps every variable's value, configures the model from the parameters when one
 * changed, computes feedthrough outputs lazily when an input changed, and undoes a
 * parameter set after initialisation that the model refuses. It checks no FMI rule:
 * the glue (fmi2.c) calls it in a legal order with values it has checked. No
 * allocation except the instance and a saved state's buffer. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "npc_fmu.h"

static const npc_variable VARIABLES[N_VARIABLES] = NPC_VARIABLE_TABLE;

struct npc_model {
    npc_instance c;
};

enum { PHASE_INSTANTIATED, PHASE_INITIALIZATION, PHASE_RUNNING, PHASE_TERMINATED };

int npc_fail(npc_instance *c, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsnprintf(c->host->message, sizeof c->host->message, format, args);
    va_end(args);
    return 1;
}

int npc_require_positive(npc_instance *c, const char *name, double value)
{
    if (value > 0.0 && isfinite(value)) return 0;
    return npc_fail(c, "%s must be a finite number > 0, got %.17g", name, value);
}

int npc_require_nonnegative(npc_instance *c, const char *name, double value)
{
    if (value >= 0.0 && isfinite(value)) return 0;
    return npc_fail(c, "%s must be a finite number >= 0, got %.17g", name, value);
}

int npc_require_finite(npc_instance *c, const char *name, double value)
{
    if (isfinite(value)) return 0;
    return npc_fail(c, "%s must be finite, got %.17g", name, value);
}

static void set_start_values(npc_instance *c)
{
    memset(&c->x, 0, sizeof c->x);
    for (int i = 0; i < N_VARIABLES; i++) {
        if (VARIABLES[i].type == NPC_REAL) c->x.r[i] = VARIABLES[i].start;
        else if (VARIABLES[i].type == NPC_INTEGER) c->x.i[i] = (fmi2Integer)VARIABLES[i].start;
        else c->x.b[i] = VARIABLES[i].start != 0.0 ? fmi2True : fmi2False;
    }
    c->x.stale = 1;
    c->x.phase = PHASE_INSTANTIATED;
}

/* Configure from the current parameters if one changed (NpcSlave._ensure_configured). */
static int ensure_configured(npc_instance *c)
{
    if (c->x.configured) return 0;
    if (model_configure(c)) return 1;
    c->x.configured = 1;
    c->x.stale = 1;
    if (!c->x.started) {
        model_initial_outputs(c);
        c->x.time = c->x.start_time;
    }
    return 0;
}

/* Outputs a getter may return: with feedthrough, recomputed if an input changed. */
static int update_outputs(npc_instance *c)
{
    if (c->x.phase != PHASE_INITIALIZATION && c->x.phase != PHASE_RUNNING) return 0;
    if (DIRECT_FEEDTHROUGH) {
        if (!c->x.stale) return 0;
        if (ensure_configured(c)) return 1;
        if (model_refresh_outputs(c)) return 1;
        c->x.stale = 0;
        return 0;
    }
    return c->x.started ? 0 : ensure_configured(c);
}

/* ----------------------------------------------------------- npc_model.h */
int npc_model_declare(npc_host *host, const char *resource_uri, npc_declaration *decl)
{
    (void)host;
    (void)resource_uri; /* everything is compiled in */
    decl->model_name = MODEL_NAME;
    decl->guid = MODEL_GUID;
    decl->variables = VARIABLES;
    decl->n_variables = N_VARIABLES;
    decl->sample_period = NPC_SAMPLE_PERIOD;
    decl->max_samples_per_step = NPC_MAX_SAMPLES_PER_STEP;
    return 0;
}

void npc_model_release(npc_declaration *decl) { (void)decl; }

npc_model *npc_model_instantiate(npc_host *host, const npc_declaration *decl,
                                 const char *instance_name, const char *resource_uri,
                                 int visible, int logging_on)
{
    npc_model *m = (npc_model *)calloc(1, sizeof *m);
    (void)decl;
    (void)instance_name;
    (void)resource_uri;
    (void)visible;
    (void)logging_on;
    if (m == NULL) {
        npc_host_fail(host, "out of memory");
        return NULL;
    }
    m->c.host = host;
    set_start_values(&m->c);
    return m;
}

void npc_model_free(npc_model *m) { free(m); }

npc_instance *npc_slave_instance(npc_model *m) { return &m->c; }

fmi2Status npc_model_setup_experiment(npc_model *m, double start_time, int has_stop,
                                      double stop_time, int has_tolerance, double tolerance)
{
    (void)has_stop;
    (void)stop_time;
    (void)has_tolerance;
    (void)tolerance;
    m->c.x.start_time = m->c.x.time = start_time;
    return fmi2OK;
}

fmi2Status npc_model_enter_initialization(npc_model *m)
{
    m->c.x.phase = PHASE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status npc_model_exit_initialization(npc_model *m)
{
    npc_instance *c = &m->c;
    if (ensure_configured(c)) return fmi2Error;
    model_initial_outputs(c);
    c->x.time = c->x.start_time;
    c->x.started = 1;
    c->x.stale = 1;
    c->x.phase = PHASE_RUNNING;
    return fmi2OK;
}

fmi2Status npc_model_terminate(npc_model *m)
{
    m->c.x.phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status npc_model_reset(npc_model *m)
{
    set_start_values(&m->c);
    return fmi2OK;
}

fmi2Status npc_model_get(npc_model *m, int type, const fmi2ValueReference vr[], size_t nvr,
                         void *values)
{
    npc_instance *c = &m->c;
    size_t i;
    if (type == NPC_STRING) return npc_host_fail(c->host, "%s has no String variables", MODEL_NAME);
    for (i = 0; i < nvr; i++)
        if (VARIABLES[vr[i]].causality == NPC_OUTPUT) {
            if (update_outputs(c)) return fmi2Error;
            break;
        }
    for (i = 0; i < nvr; i++) {
        if (type == NPC_REAL) ((fmi2Real *)values)[i] = c->x.r[vr[i]];
        else if (type == NPC_BOOLEAN) ((fmi2Boolean *)values)[i] = c->x.b[vr[i]];
        else ((fmi2Integer *)values)[i] = c->x.i[vr[i]];
    }
    return fmi2OK;
}

fmi2Status npc_model_set(npc_model *m, int type, const fmi2ValueReference vr[], size_t nvr,
                         const void *values)
{
    npc_instance *c = &m->c;
    npc_snapshot before;
    size_t i;
    if (type == NPC_STRING) return npc_host_fail(c->host, "%s has no String variables", MODEL_NAME);
    memcpy(&before, &c->x, sizeof before);
    for (i = 0; i < nvr; i++) {
        if (type == NPC_REAL) c->x.r[vr[i]] = ((const fmi2Real *)values)[i];
        else if (type == NPC_BOOLEAN)
            c->x.b[vr[i]] = ((const fmi2Boolean *)values)[i] ? fmi2True : fmi2False;
        else c->x.i[vr[i]] = ((const fmi2Integer *)values)[i];
        if (VARIABLES[vr[i]].causality == NPC_INPUT) c->x.stale = 1;
        else c->x.configured = 0;
    }
    /* After initialisation a parameter set is used at once (the model configured from
     * it); a value the model refuses is undone with everything it touched. */
    if (c->x.started && !c->x.configured && ensure_configured(c)) {
        memcpy(&c->x, &before, sizeof c->x);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status npc_model_do_step(npc_model *m, double t, double dt)
{
    npc_instance *c = &m->c;
    if (ensure_configured(c)) return fmi2Error;
    if (model_advance(c, t, dt)) return fmi2Error;
    c->x.time = t + dt;
    c->x.stale = 1;
    return fmi2OK;
}

fmi2Status npc_model_save(npc_model *m, unsigned char **buffer, size_t *capacity,
                          size_t *size)
{
    if (*capacity < sizeof(npc_snapshot)) {
        unsigned char *grown = (unsigned char *)realloc(*buffer, sizeof(npc_snapshot));
        if (grown == NULL) return npc_host_fail(m->c.host, "out of memory");
        *buffer = grown;
        *capacity = sizeof(npc_snapshot);
    }
    memcpy(*buffer, &m->c.x, sizeof(npc_snapshot));
    *size = sizeof(npc_snapshot);
    return fmi2OK;
}

fmi2Status npc_model_restore(npc_model *m, const unsigned char *bytes, size_t size)
{
    if (size != sizeof(npc_snapshot))
        return npc_host_fail(m->c.host, "the FMU state holds %lu bytes of model state, "
                             "%s needs %lu", (unsigned long)size, MODEL_NAME,
                             (unsigned long)sizeof(npc_snapshot));
    memcpy(&m->c.x, bytes, sizeof(npc_snapshot));
    return fmi2OK;
}
