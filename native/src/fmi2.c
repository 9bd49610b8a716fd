/* The FMI 2.0 co-simulation glue of every taylor-npc FMU, native and Python: written once.
 *
 * Every rule of the FMI 2.0 standard the product enforces lives in this file; a model
 * implementation (npc_model.h: native/src/npc_slave.c for the C twins,
 * fmu_src/export/python_bridge.c for the pythonfmu FMUs) only computes, and is called in
 * a legal order with values checked against the declaration.
 *
 * Instances (FMI 2.0 section 2.1.5). An instance is a small record with a magic number;
 * fmi2FreeInstance frees everything it holds but keeps the record, marked freed, on a
 * list of the library's (never reused), so that a second fmi2FreeInstance or a call
 * after it is recognised and ignored with a line on stderr instead of touching freed
 * memory. A NULL instance likewise.
 *
 * State machine (section 4.2.4). Each entry point is allowed in a set of states (the
 * M_* masks); any other call returns fmi2Error with one message naming the call and the
 * state. After fmi2Fatal only fmi2FreeInstance is possible. A refused call never changes
 * the state: a master may correct what it did and call again.
 *
 * Values (sections 2.1.7, 2.2.7). A value reference must be a variable of the called type;
 * a set one an input or a parameter, not a constant, not a fixed parameter after
 * initialisation. A parameter must be finite, inside its declared min/max (min exclusive
 * and integer-valued where the declaration's tool annotation says so): checked at
 * fmi2ExitInitializationMode for the values set until then, and at the fmi2Set* that
 * changes a tunable parameter afterwards. A non-finite input is accepted when set and
 * refused by the fmi2DoStep that would use it. Every refusal leaves every value as it was.
 *
 * Steps (section 4.2.2). fmi2DoStep needs a finite step size > 0, a communication point
 * equal to the FMU's time (a relative 1e-9 absorbs a master's t += h), and, for a sampled
 * model, a step of at most maxSamplesPerStep sample periods: bounded work per call.
 *
 * FMU state (section 2.1.8). A state is the glue's part (time, FMI state, the inputs
 * held non-finite) and the model's bytes; serialised with a header naming the format
 * and the GUID, so a state of another FMU or build is refused.
 *
 * Logging (section 2.1.5). Errors and warnings always, other messages with loggingOn;
 * passed as the logger's format string with '%' doubled (hosts such as fmpy print it
 * without formatting); to stderr when the host gives no logger.
 *
 * Allocation: fmi2Instantiate, fmi2GetFMUstate and fmi2DeSerializeFMUstate only. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "npc_model.h"

#define NPC_MAGIC_LIVE 0x4e50434cu  /* "NPCL" */
#define NPC_MAGIC_FREED 0x4e504346u /* "NPCF" */
#define NPC_STATE_MAGIC 0x4e504353u /* "NPCS" */
#define NPC_STATE_FORMAT 2u
#define NPC_GUID_SIZE 64

/* ------------------------------------------------------------------ states */
typedef enum {
    ST_INSTANTIATED,
    ST_INIT_MODE,
    ST_STEP_COMPLETE,
    ST_STEP_FAILED,
    ST_TERMINATED,
    ST_ERROR,
    ST_FATAL
} npc_state;

static const char *const STATE_NAMES[] = {
    "instantiated", "initializationMode", "stepComplete", "stepFailed",
    "terminated", "error", "fatal"};

/* Allowed states per call, as bit masks (FMI 2.0, section 4.2.4, co-simulation). */
#define S(s) (1u << (s))
#define M_ANY (S(ST_INSTANTIATED) | S(ST_INIT_MODE) | S(ST_STEP_COMPLETE) | \
               S(ST_STEP_FAILED) | S(ST_TERMINATED) | S(ST_ERROR))
#define M_GET (S(ST_INIT_MODE) | S(ST_STEP_COMPLETE) | S(ST_STEP_FAILED) | \
               S(ST_TERMINATED) | S(ST_ERROR))
#define M_SET (S(ST_INSTANTIATED) | S(ST_INIT_MODE) | S(ST_STEP_COMPLETE))
#define M_STATUS (S(ST_STEP_COMPLETE) | S(ST_STEP_FAILED) | S(ST_TERMINATED))
#define M_TERMINATE (S(ST_STEP_COMPLETE) | S(ST_STEP_FAILED))
#define M_NONE 0u /* fmi2CancelStep: fmi2DoStep never returns fmi2Pending */

/* ---------------------------------------------------------------- instances */
typedef struct {
    npc_state state;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    int logging_on;
    double time;       /* the FMU's communication point */
    double start_time;
    double max_step;   /* max_samples_per_step sample periods; INFINITY: no limit */
    npc_declaration decl;
    npc_host host;
    double *held;      /* per variable: the non-finite value an input holds, else 0 */
    size_t n_held;
    fmi2ValueReference *vr_buffer; /* n_variables each: the parameter checks */
    double *real_buffer;
    fmi2Integer *int_buffer;
    npc_model *model;
} npc_live;

typedef struct npc_instance_record npc_instance_record;
struct npc_instance_record {
    uint32_t magic;
    char *name;
    npc_instance_record *next_freed; /* the freed records stay reachable here */
    npc_live *live;                  /* NULL once freed */
};

static npc_instance_record *freed_records;

#if defined(__GNUC__)
/* The library is being unloaded (dlclose): no pointer into it can be called any more, so
 * the freed records can go too. */
__attribute__((destructor)) static void release_freed_records(void)
{
    while (freed_records != NULL) {
        npc_instance_record *next = freed_records->next_freed;
        free(freed_records->name);
        free(freed_records);
        freed_records = next;
    }
}
#endif

typedef struct {
    uint32_t magic;
    npc_state fmi_state;
    double time, start_time, max_step;
    double *held;
    size_t n_held, n_variables;
    unsigned char *bytes;
    size_t size, capacity;
} npc_fmu_state;

/* ------------------------------------------------------------------ logging */
static void emit(fmi2CallbackLogger logger, fmi2ComponentEnvironment env, const char *name,
                 fmi2Status status, const char *category, const char *text)
{
    if (logger != NULL) {
        /* The message is the logger's format string: many hosts (fmpy) cannot read
         * variadic arguments, and a printf-style host must not see a bare '%'. */
        char escaped[2 * NPC_MESSAGE_SIZE + 256];
        size_t j = 0;
        for (size_t i = 0; text[i] && j + 2 < sizeof escaped; i++) {
            if (text[i] == '%')
                escaped[j++] = '%';
            escaped[j++] = text[i];
        }
        escaped[j] = '\0';
        logger(env, name, status, category, escaped);
    } else {
        fprintf(stderr, "%s [%s]: %s\n", name ? name : "taylor-npc FMU", category, text);
        fflush(stderr);
    }
}

static const char *category_of(fmi2Status status)
{
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

#if defined(__GNUC__)
__attribute__((format(printf, 3, 4)))
#endif
static void glue_log(npc_instance_record *c, fmi2Status status, const char *format, ...)
{
    char text[NPC_MESSAGE_SIZE + 256];
    va_list ap;
    va_start(ap, format);
    vsnprintf(text, sizeof text, format, ap);
    va_end(ap);
    if (status == fmi2OK && !c->live->logging_on)
        return;
    emit(c->live->logger, c->live->env, c->name, status, category_of(status), text);
}

/* A message of the model's own (npc_host.log). */
static void host_log(npc_host *host, fmi2Status status, const char *category, const char *text)
{
    npc_instance_record *c = (npc_instance_record *)host->glue;
    if (status == fmi2OK && !c->live->logging_on)
        return;
    emit(c->live->logger, c->live->env, c->name, status, category ? category : "logAll",
         text);
}

fmi2Status npc_host_fail(npc_host *host, const char *format, ...)
{
    va_list ap;
    va_start(ap, format);
    vsnprintf(host->message, sizeof host->message, format, ap);
    va_end(ap);
    return fmi2Error;
}

/* `call: <the model's message>` logged with the model's status; fmi2Fatal is final. */
static fmi2Status model_status(npc_instance_record *c, const char *call, fmi2Status status)
{
    if (status == fmi2OK)
        return status;
    if (status == fmi2Warning)
        return status; /* the model logged its warning itself */
    if (status == fmi2Fatal)
        c->live->state = ST_FATAL;
    glue_log(c, status, "%s: %s", call, c->live->host.message);
    return status;
}

/* The shortest text that reads back as `value`, positional between 1e-4 and 1e16 as
 * Python's repr writes it (0.001, 2000, 1e-12, 1e+20). */
static const char *number(double value, char *out, size_t n)
{
    int digits = 1, exponent;
    if (isnan(value) || isinf(value)) {
        snprintf(out, n, isnan(value) ? "nan" : value > 0 ? "inf" : "-inf");
        return out;
    }
    for (; digits < 17; digits++) {
        snprintf(out, n, "%.*e", digits - 1, value);
        if (strtod(out, NULL) == value)
            break;
    }
    snprintf(out, n, "%.*e", digits - 1, value);
    exponent = atoi(strchr(out, 'e') + 1);
    if (value != 0.0 && (exponent < -4 || exponent >= 16))
        snprintf(out, n, "%.*g", digits, value);
    else
        snprintf(out, n, "%.*f", digits - 1 - exponent > 0 ? digits - 1 - exponent : 0, value);
    return out;
}

/* ------------------------------------------------------- entry: NULL, freed, state */
static npc_instance_record *enter(fmi2Component component, const char *call, unsigned allowed,
                                  fmi2Status *out)
{
    npc_instance_record *c = (npc_instance_record *)component;
    *out = fmi2Error;
    if (c == NULL) {
        fprintf(stderr, "taylor-npc FMU: %s called with a NULL instance: ignored\n", call);
        return NULL;
    }
    if (c->magic == NPC_MAGIC_FREED) {
        fprintf(stderr, "%s: %s called after fmi2FreeInstance: ignored\n", c->name, call);
        return NULL;
    }
    if (c->magic != NPC_MAGIC_LIVE) {
        fprintf(stderr, "taylor-npc FMU: %s called with a pointer that is not an instance "
                        "of this FMU: ignored\n", call);
        return NULL;
    }
    if (c->live->state == ST_FATAL) {
        glue_log(c, fmi2Fatal, "%s: the instance is in state fatal after an earlier "
                 "fmi2Fatal; only fmi2FreeInstance is possible", call);
        *out = fmi2Fatal;
        return NULL;
    }
    if (!(allowed & S(c->live->state))) {
        glue_log(c, fmi2Error, "%s is not allowed in state %s", call,
                 STATE_NAMES[c->live->state]);
        return NULL;
    }
    *out = fmi2OK;
    return c;
}

#define ENTER(call, allowed)                                   \
    fmi2Status st_;                                            \
    npc_instance_record *c = enter(component, call, allowed, &st_); \
    if (c == NULL)                                             \
        return st_;                                            \
    npc_live *L = c->live

#if defined(__GNUC__)
__attribute__((format(printf, 3, 4)))
#endif
static fmi2Status refuse(npc_instance_record *c, const char *call, const char *format, ...)
{
    char text[NPC_MESSAGE_SIZE];
    va_list ap;
    va_start(ap, format);
    vsnprintf(text, sizeof text, format, ap);
    va_end(ap);
    glue_log(c, fmi2Error, "%s: %s", call, text);
    return fmi2Error;
}

/* --------------------------------------------------------------- value checks */
static const char *const TYPE_NAMES[] = {"Real", "Boolean", "Integer", "String"};
static const char *const CAUSALITY_NAMES[] = {"parameter", "calculated parameter", "input",
                                              "output", "local variable",
                                              "independent variable"};

static const char *article(const char *word)
{
    return strchr("AEIOUaeiou", word[0]) ? "an" : "a";
}

static const npc_variable *variable(const npc_live *L, fmi2ValueReference vr)
{
    if (vr >= L->decl.n_variables || L->decl.variables[vr].name == NULL)
        return NULL;
    return &L->decl.variables[vr];
}

/* Is `vr` a variable of `type` (and, to set, settable now)? 0, or the refusal logged. */
static int check_reference(npc_instance_record *c, const char *call, fmi2ValueReference vr,
                           int type, int to_set)
{
    const npc_live *L = c->live;
    const npc_variable *v = variable(L, vr);
    const char *wanted = TYPE_NAMES[type];
    if (v == NULL) {
        refuse(c, call, "valueReference %u is not a variable of %s", (unsigned)vr,
               L->decl.model_name);
        return 1;
    }
    if (v->type != type) {
        refuse(c, call, "%s (valueReference %u) is not %s %s variable: it is %s %s %s%s%s",
               v->name, (unsigned)vr, article(wanted), wanted, article(TYPE_NAMES[v->type]),
               TYPE_NAMES[v->type], CAUSALITY_NAMES[v->causality],
               to_set ? ", not a settable " : "", to_set ? wanted : "");
        return 1;
    }
    if (!to_set)
        return 0;
    if (v->causality != NPC_PARAMETER && v->causality != NPC_INPUT) {
        refuse(c, call, "%s (valueReference %u) is not a settable %s variable: it is %s %s",
               v->name, (unsigned)vr, wanted, article(CAUSALITY_NAMES[v->causality]),
               CAUSALITY_NAMES[v->causality]);
        return 1;
    }
    if (v->variability == NPC_CONSTANT) {
        refuse(c, call, "%s is a constant: it cannot be set", v->name);
        return 1;
    }
    if (v->variability == NPC_FIXED && L->state != ST_INSTANTIATED && L->state != ST_INIT_MODE) {
        refuse(c, call, "%s is a fixed parameter: it cannot be changed after initialisation",
               v->name);
        return 1;
    }
    return 0;
}

/* The bound of a declared range as the core words it: "> 0", ">= 0 and <= 100000". */
static void bound_text(const npc_variable *v, char *out, size_t n)
{
    int k = 0;
    out[0] = '\0';
    if (v->has_min)
        k = snprintf(out, n, "%s %g", v->min_exclusive ? ">" : ">=", v->min);
    if (v->has_max && k >= 0 && (size_t)k < n)
        snprintf(out + k, n - (size_t)k, "%s<= %g", v->has_min ? " and " : "", v->max);
}

/* Is `value` a value parameter `v` may hold? 0, or 1 with the reason in `why`. The
 * wording is the core's (taylor_npc.control.errors), so that a refusal reads the same
 * whether the declaration or the core found it. */
static int check_value(const npc_variable *v, double value, char *why, size_t n)
{
    char bound[96], got[32];
    int ranged = v->has_min || v->has_max;
    int below = v->has_min && !(v->min_exclusive ? value > v->min : value >= v->min);
    int above = v->has_max && !(value <= v->max);
    int fraction = (v->integer || v->type == NPC_INTEGER) && isfinite(value) &&
                   value != floor(value);
    if (isfinite(value) && !below && !above && !fraction)
        return 0;
    bound_text(v, bound, sizeof bound);
    number(value, got, sizeof got);
    if (v->integer || v->type == NPC_INTEGER)
        snprintf(why, n, "%s must be an integer%s%s, got %s", v->name, ranged ? " " : "",
                 bound, got);
    else if (ranged)
        snprintf(why, n, "%s must be a finite number %s, got %s", v->name, bound, got);
    else
        snprintf(why, n, "%s must be finite, got %s", v->name, got);
    return 1;
}

static int checked_parameter(const npc_variable *v)
{
    return v->name != NULL && v->causality == NPC_PARAMETER &&
           v->variability != NPC_CONSTANT && (v->type == NPC_REAL || v->type == NPC_INTEGER);
}

/* Every parameter's current value against its declaration (fmi2ExitInitializationMode);
 * sets the step limit from the sample period. 0, or the refusal logged. */
static int check_parameters(npc_instance_record *c, const char *call)
{
    npc_live *L = c->live;
    static const int types[] = {NPC_REAL, NPC_INTEGER};
    for (size_t t = 0; t < sizeof types / sizeof types[0]; t++) {
        int type = types[t];
        size_t n = 0;
        for (size_t i = 0; i < L->decl.n_variables; i++)
            if (checked_parameter(&L->decl.variables[i]) && L->decl.variables[i].type == type)
                L->vr_buffer[n++] = (fmi2ValueReference)i;
        if (n == 0)
            continue;
        void *values = type == NPC_REAL ? (void *)L->real_buffer : (void *)L->int_buffer;
        if (model_status(c, call, npc_model_get(L->model, type, L->vr_buffer, n, values)) >
            fmi2Warning)
            return 1;
        for (size_t k = 0; k < n; k++) {
            const npc_variable *v = &L->decl.variables[L->vr_buffer[k]];
            double value = type == NPC_REAL ? L->real_buffer[k] : (double)L->int_buffer[k];
            char why[NPC_MESSAGE_SIZE];
            if (check_value(v, value, why, sizeof why)) {
                refuse(c, call, "%s", why);
                return 1;
            }
            if ((long)L->vr_buffer[k] == L->decl.sample_period)
                L->max_step = L->decl.max_samples_per_step * value;
        }
    }
    return 0;
}

/* The inputs among vr[] now hold these values: remember the non-finite ones. */
static void hold_inputs(npc_live *L, const fmi2ValueReference vr[], size_t nvr,
                        const fmi2Real value[])
{
    for (size_t i = 0; i < nvr; i++) {
        if (L->decl.variables[vr[i]].causality != NPC_INPUT)
            continue;
        double *held = &L->held[vr[i]];
        if (!isfinite(value[i])) {
            if (*held == 0.0)
                L->n_held++;
            *held = value[i];
        } else if (*held != 0.0) {
            *held = 0.0;
            L->n_held--;
        }
    }
}

/* ------------------------------------------------------------- FMI: instances */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void release_live(npc_live *L)
{
    if (L->model)
        npc_model_free(L->model);
    npc_model_release(&L->decl);
    free(L->held);
    free(L->vr_buffer);
    free(L->real_buffer);
    free(L->int_buffer);
    free(L);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    fmi2CallbackLogger logger = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env = functions ? functions->componentEnvironment : NULL;
    const char *shown = instanceName && instanceName[0] ? instanceName : "taylor-npc FMU";
#define FAIL(...)                                                                  \
    do {                                                                           \
        char text_[NPC_MESSAGE_SIZE + 64];                                         \
        snprintf(text_, sizeof text_, "fmi2Instantiate: " __VA_ARGS__);            \
        emit(logger, env, shown, fmi2Error, "logStatusError", text_);              \
        goto fail;                                                                 \
    } while (0)
    npc_instance_record *c = NULL;
    npc_live *L = NULL;
    if (instanceName == NULL || instanceName[0] == '\0')
        FAIL("instanceName is empty");
    if (fmuType != fmi2CoSimulation)
        FAIL("this FMU supports co-simulation only (fmuType %d requested)", (int)fmuType);
    c = (npc_instance_record *)calloc(1, sizeof *c);
    L = (npc_live *)calloc(1, sizeof *L);
    if (c == NULL || L == NULL || (c->name = (char *)malloc(strlen(instanceName) + 1)) == NULL)
        FAIL("out of memory");
    strcpy(c->name, instanceName);
    c->magic = NPC_MAGIC_LIVE;
    c->live = L;
    L->logger = logger;
    L->env = env;
    L->logging_on = loggingOn ? 1 : 0;
    L->host.log = host_log;
    L->host.glue = c;
    L->max_step = INFINITY;
    L->state = ST_INSTANTIATED;
    if (npc_model_declare(&L->host, fmuResourceLocation, &L->decl))
        FAIL("%s", L->host.message);
    if (L->decl.guid[0] && (fmuGUID == NULL || strcmp(L->decl.guid, fmuGUID) != 0))
        FAIL("GUID %s does not match the FMU's modelDescription.xml (%s)",
             fmuGUID ? fmuGUID : "(NULL)", L->decl.guid);
    {
        size_t n = L->decl.n_variables ? L->decl.n_variables : 1;
        L->held = (double *)calloc(n, sizeof *L->held);
        L->vr_buffer = (fmi2ValueReference *)calloc(n, sizeof *L->vr_buffer);
        L->real_buffer = (double *)calloc(n, sizeof *L->real_buffer);
        L->int_buffer = (fmi2Integer *)calloc(n, sizeof *L->int_buffer);
        if (!L->held || !L->vr_buffer || !L->real_buffer || !L->int_buffer)
            FAIL("out of memory");
    }
    L->model = npc_model_instantiate(&L->host, &L->decl, instanceName, fmuResourceLocation,
                                     visible ? 1 : 0, L->logging_on);
    if (L->model == NULL)
        FAIL("%s", L->host.message);
    return c;
fail:
    if (L)
        release_live(L);
    if (c) {
        free(c->name);
        free(c);
    }
    return NULL;
#undef FAIL
}

void fmi2FreeInstance(fmi2Component component)
{
    npc_instance_record *c = (npc_instance_record *)component;
    if (c == NULL)
        return;
    if (c->magic == NPC_MAGIC_FREED) {
        fprintf(stderr, "%s: fmi2FreeInstance called twice: ignored\n", c->name);
        return;
    }
    if (c->magic != NPC_MAGIC_LIVE) {
        fprintf(stderr, "taylor-npc FMU: fmi2FreeInstance called with a pointer that is not "
                        "an instance of this FMU: ignored\n");
        return;
    }
    release_live(c->live);
    c->live = NULL;
    c->magic = NPC_MAGIC_FREED;
    c->next_freed = freed_records;
    freed_records = c;
}

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[])
{
    static const char *const known[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                        "logStatusError", "logStatusFatal", "logStatusPending"};
    ENTER("fmi2SetDebugLogging", M_ANY);
    if (nCategories > 0 && categories == NULL)
        return refuse(c, "fmi2SetDebugLogging", "categories is NULL with nCategories %lu",
                      (unsigned long)nCategories);
    for (size_t i = 0; i < nCategories; i++) {
        size_t k = 0;
        while (k < sizeof known / sizeof known[0] &&
               (categories[i] == NULL || strcmp(categories[i], known[k]) != 0))
            k++;
        if (k == sizeof known / sizeof known[0])
            return refuse(c, "fmi2SetDebugLogging", "unknown log category %s",
                          categories[i] ? categories[i] : "(NULL)");
    }
    L->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    char a[32], b[32];
    ENTER("fmi2SetupExperiment", S(ST_INSTANTIATED));
    if (!isfinite(startTime))
        return refuse(c, "fmi2SetupExperiment", "startTime %s is not finite",
                      number(startTime, a, sizeof a));
    if (stopTimeDefined && !(stopTime >= startTime))
        return refuse(c, "fmi2SetupExperiment", "stopTime %s is before startTime %s",
                      number(stopTime, a, sizeof a), number(startTime, b, sizeof b));
    fmi2Status st = model_status(c, "fmi2SetupExperiment",
                                 npc_model_setup_experiment(L->model, startTime,
                                                            stopTimeDefined ? 1 : 0, stopTime,
                                                            toleranceDefined ? 1 : 0,
                                                            tolerance));
    if (st <= fmi2Warning)
        L->start_time = L->time = startTime;
    return st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component component)
{
    ENTER("fmi2EnterInitializationMode", S(ST_INSTANTIATED));
    fmi2Status st = model_status(c, "fmi2EnterInitializationMode",
                                 npc_model_enter_initialization(L->model));
    if (st <= fmi2Warning)
        L->state = ST_INIT_MODE;
    return st;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component component)
{
    ENTER("fmi2ExitInitializationMode", S(ST_INIT_MODE));
    double max_step = L->max_step;
    if (check_parameters(c, "fmi2ExitInitializationMode")) {
        L->max_step = max_step;
        return c->live->state == ST_FATAL ? fmi2Fatal : fmi2Error;
    }
    fmi2Status st = model_status(c, "fmi2ExitInitializationMode",
                                 npc_model_exit_initialization(L->model));
    if (st <= fmi2Warning)
        L->state = ST_STEP_COMPLETE;
    else
        L->max_step = max_step;
    return st;
}

fmi2Status fmi2Terminate(fmi2Component component)
{
    ENTER("fmi2Terminate", M_TERMINATE);
    fmi2Status st = model_status(c, "fmi2Terminate", npc_model_terminate(L->model));
    if (st <= fmi2Warning)
        L->state = ST_TERMINATED;
    return st;
}

fmi2Status fmi2Reset(fmi2Component component)
{
    ENTER("fmi2Reset", M_ANY);
    fmi2Status st = model_status(c, "fmi2Reset", npc_model_reset(L->model));
    if (st <= fmi2Warning) {
        L->state = ST_INSTANTIATED;
        L->time = L->start_time = 0.0;
        L->max_step = INFINITY;
        memset(L->held, 0, L->decl.n_variables * sizeof *L->held);
        L->n_held = 0;
    }
    return st;
}

/* -------------------------------------------------------------- FMI: variables */
static fmi2Status get_values(fmi2Component component, const char *call, int type,
                             const fmi2ValueReference vr[], size_t nvr, void *values)
{
    ENTER(call, M_GET);
    if (nvr == 0)
        return fmi2OK;
    if (vr == NULL || values == NULL)
        return refuse(c, call, "vr or value is NULL");
    for (size_t i = 0; i < nvr; i++)
        if (check_reference(c, call, vr[i], type, 0))
            return fmi2Error;
    return model_status(c, call, npc_model_get(L->model, type, vr, nvr, values));
}

static fmi2Status set_values(fmi2Component component, const char *call, int type,
                             const fmi2ValueReference vr[], size_t nvr, const void *values)
{
    ENTER(call, M_SET);
    if (nvr == 0)
        return fmi2OK;
    if (vr == NULL || values == NULL)
        return refuse(c, call, "vr or value is NULL");
    for (size_t i = 0; i < nvr; i++) {
        if (check_reference(c, call, vr[i], type, 1))
            return fmi2Error;
        const npc_variable *v = &L->decl.variables[vr[i]];
        /* After initialisation a parameter set is used at once: check it now. Before,
         * the master may set parameters in any order; fmi2ExitInitializationMode checks. */
        if (L->state == ST_STEP_COMPLETE && checked_parameter(v)) {
            char why[NPC_MESSAGE_SIZE];
            double value = type == NPC_REAL ? ((const fmi2Real *)values)[i]
                                            : (double)((const fmi2Integer *)values)[i];
            if (check_value(v, value, why, sizeof why))
                return refuse(c, call, "%s", why);
        }
    }
    fmi2Status st = model_status(c, call, npc_model_set(L->model, type, vr, nvr, values));
    if (st <= fmi2Warning && type == NPC_REAL)
        hold_inputs(L, vr, nvr, (const fmi2Real *)values);
    return st;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{ return get_values(c, "fmi2GetReal", NPC_REAL, vr, nvr, value); }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{ return get_values(c, "fmi2GetInteger", NPC_INTEGER, vr, nvr, value); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{ return get_values(c, "fmi2GetBoolean", NPC_BOOLEAN, vr, nvr, value); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{ return get_values(c, "fmi2GetString", NPC_STRING, vr, nvr, (void *)value); }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{ return set_values(c, "fmi2SetReal", NPC_REAL, vr, nvr, value); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{ return set_values(c, "fmi2SetInteger", NPC_INTEGER, vr, nvr, value); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{ return set_values(c, "fmi2SetBoolean", NPC_BOOLEAN, vr, nvr, value); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{ return set_values(c, "fmi2SetString", NPC_STRING, vr, nvr, (const void *)value); }

/* ---------------------------------------------------------- FMI: co-simulation */
fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    char a[32], b[32], d[32], e[32];
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER("fmi2DoStep", S(ST_STEP_COMPLETE));
    double t = currentCommunicationPoint, dt = communicationStepSize;
    if (!(dt > 0.0) || !isfinite(dt))
        return refuse(c, "fmi2DoStep", "communicationStepSize %s must be finite and > 0",
                      number(dt, a, sizeof a));
    /* The master's clock must be the FMU's: the time is where the last step ended. The
     * tolerance absorbs a master's t += h rounding, never a real jump in time. */
    if (!(fabs(t - L->time) <= 1e-9 * fmax(fabs(L->time), dt)))
        return refuse(c, "fmi2DoStep", "currentCommunicationPoint %s is not the FMU's time "
                      "%s: the FMU steps only from its current time %s (restore an FMU "
                      "state to go back)", number(t, a, sizeof a),
                      number(L->time, b, sizeof b), b);
    if (dt > L->max_step) {
        const npc_variable *Ts = &L->decl.variables[L->decl.sample_period];
        double period = L->max_step / L->decl.max_samples_per_step;
        return refuse(c, "fmi2DoStep", "communicationStepSize %s is %s samples of %s = %s, "
                      "more than the %g one step may take (maxSamplesPerStep in the model "
                      "description): step by at most %s at a time", number(dt, a, sizeof a),
                      number(dt / period, b, sizeof b), Ts->name,
                      number(period, d, sizeof d), L->decl.max_samples_per_step,
                      number(L->max_step, e, sizeof e));
    }
    if (L->n_held > 0)
        for (size_t i = 0; i < L->decl.n_variables; i++)
            if (L->held[i] != 0.0)
                return refuse(c, "fmi2DoStep", "input %s = %s is not finite",
                              L->decl.variables[i].name, number(L->held[i], a, sizeof a));
    fmi2Status st = npc_model_do_step(L->model, t, dt);
    if (st > fmi2Warning) {
        char where[64];
        snprintf(where, sizeof where, "fmi2DoStep at t = %s", number(t, a, sizeof a));
        model_status(c, where, st);
    }
    if (st <= fmi2Warning)
        L->time = t + dt;
    else if (st == fmi2Discard)
        L->state = ST_STEP_FAILED;
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component component)
{
    ENTER("fmi2CancelStep", M_NONE);
    (void)L;
    return fmi2Error;
}

static fmi2Status unsupported(fmi2Component component, const char *call, unsigned allowed,
                              const char *why)
{
    ENTER(call, allowed);
    (void)L;
    return refuse(c, call, "%s", why);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", M_SET,
                       "this FMU cannot interpolate inputs (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", M_GET,
                       "this FMU provides no output derivatives (maxOutputDerivativeOrder=0)");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vU[],
                                        size_t nU, const fmi2ValueReference vK[], size_t nK,
                                        const fmi2Real dvK[], fmi2Real dvU[])
{
    (void)vU; (void)nU; (void)vK; (void)nK; (void)dvK; (void)dvU;
    return unsupported(c, "fmi2GetDirectionalDerivative", M_GET,
                       "not provided (providesDirectionalDerivative=false)");
}

/* Status kinds this FMU cannot report return fmi2Discard (FMI 2.0, section 4.2.3). */
static fmi2Status no_status(npc_instance_record *c, const char *call, int kind)
{
    glue_log(c, fmi2Discard, "%s: status kind %d is not provided", call, kind);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component component, const fmi2StatusKind s, fmi2Status *value)
{
    ENTER("fmi2GetStatus", M_STATUS);
    if (value == NULL)
        return refuse(c, "fmi2GetStatus", "value is NULL");
    if (s == fmi2DoStepStatus) {
        *value = L->state == ST_STEP_FAILED ? fmi2Discard : fmi2OK;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetStatus", (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component component, const fmi2StatusKind s, fmi2Real *value)
{
    ENTER("fmi2GetRealStatus", M_STATUS);
    if (value == NULL)
        return refuse(c, "fmi2GetRealStatus", "value is NULL");
    if (s == fmi2LastSuccessfulTime) {
        *value = L->time;
        return fmi2OK;
    }
    return no_status(c, "fmi2GetRealStatus", (int)s);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component component, const fmi2StatusKind s,
                                fmi2Integer *value)
{
    ENTER("fmi2GetIntegerStatus", M_STATUS);
    if (value == NULL)
        return refuse(c, "fmi2GetIntegerStatus", "value is NULL");
    (void)L;
    return no_status(c, "fmi2GetIntegerStatus", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component component, const fmi2StatusKind s,
                                fmi2Boolean *value)
{
    ENTER("fmi2GetBooleanStatus", M_STATUS);
    if (value == NULL)
        return refuse(c, "fmi2GetBooleanStatus", "value is NULL");
    (void)L;
    if (s == fmi2Terminated) {
        *value = fmi2False; /* the FMU never asks the master to stop */
        return fmi2OK;
    }
    return no_status(c, "fmi2GetBooleanStatus", (int)s);
}

fmi2Status fmi2GetStringStatus(fmi2Component component, const fmi2StatusKind s,
                               fmi2String *value)
{
    ENTER("fmi2GetStringStatus", M_STATUS);
    if (value == NULL)
        return refuse(c, "fmi2GetStringStatus", "value is NULL");
    (void)L;
    return no_status(c, "fmi2GetStringStatus", (int)s);
}

/* ---------------------------------------------------------------- FMU state */
static npc_fmu_state *valid_state(npc_instance_record *c, const char *call, fmi2FMUstate s)
{
    npc_fmu_state *state = (npc_fmu_state *)s;
    if (state == NULL || state->magic != NPC_STATE_MAGIC ||
        state->n_variables != c->live->decl.n_variables) {
        refuse(c, call, "FMUstate is not a state of this FMU");
        return NULL;
    }
    return state;
}

static npc_fmu_state *new_state(size_t n_variables)
{
    npc_fmu_state *state = (npc_fmu_state *)calloc(1, sizeof *state);
    if (state == NULL)
        return NULL;
    state->held = (double *)calloc(n_variables ? n_variables : 1, sizeof *state->held);
    if (state->held == NULL) {
        free(state);
        return NULL;
    }
    state->magic = NPC_STATE_MAGIC;
    state->n_variables = n_variables;
    return state;
}

static void free_state(npc_fmu_state *state)
{
    state->magic = 0;
    free(state->held);
    free(state->bytes);
    free(state);
}

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    ENTER("fmi2GetFMUstate", M_ANY);
    if (FMUstate == NULL)
        return refuse(c, "fmi2GetFMUstate", "FMUstate is NULL");
    npc_fmu_state *state = NULL;
    int fresh = *FMUstate == NULL;
    if (!fresh && (state = valid_state(c, "fmi2GetFMUstate", *FMUstate)) == NULL)
        return fmi2Error;
    if (fresh && (state = new_state(L->decl.n_variables)) == NULL)
        return refuse(c, "fmi2GetFMUstate", "out of memory");
    fmi2Status st = model_status(c, "fmi2GetFMUstate",
                                 npc_model_save(L->model, &state->bytes, &state->capacity,
                                                &state->size));
    if (st > fmi2Warning) {
        if (fresh)
            free_state(state);
        return st;
    }
    state->fmi_state = L->state;
    state->time = L->time;
    state->start_time = L->start_time;
    state->max_step = L->max_step;
    memcpy(state->held, L->held, L->decl.n_variables * sizeof *L->held);
    state->n_held = L->n_held;
    *FMUstate = state;
    return st;
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate FMUstate)
{
    ENTER("fmi2SetFMUstate", M_ANY);
    npc_fmu_state *state = valid_state(c, "fmi2SetFMUstate", FMUstate);
    if (state == NULL)
        return fmi2Error;
    fmi2Status st = model_status(c, "fmi2SetFMUstate",
                                 npc_model_restore(L->model, state->bytes, state->size));
    if (st <= fmi2Warning) {
        L->state = state->fmi_state;
        L->time = state->time;
        L->start_time = state->start_time;
        L->max_step = state->max_step;
        memcpy(L->held, state->held, L->decl.n_variables * sizeof *L->held);
        L->n_held = state->n_held;
    }
    return st;
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    ENTER("fmi2FreeFMUstate", M_ANY);
    (void)L;
    if (FMUstate == NULL || *FMUstate == NULL)
        return fmi2OK;
    npc_fmu_state *state = valid_state(c, "fmi2FreeFMUstate", *FMUstate);
    if (state == NULL)
        return fmi2Error;
    free_state(state);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Serialised: u32 magic "NPCS" | u32 format | char guid[64] | u32 FMI state |
 * u32 number of variables | f64 time, start time, step limit | f64 held[n] |
 * u64 model bytes | the model's bytes. */
#define HEADER_SIZE (4 + 4 + NPC_GUID_SIZE + 4 + 4 + 3 * 8)

static size_t serialized_size(const npc_fmu_state *state)
{
    return HEADER_SIZE + state->n_variables * 8 + 8 + state->size;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate FMUstate,
                                      size_t *size)
{
    ENTER("fmi2SerializedFMUstateSize", M_ANY);
    (void)L;
    npc_fmu_state *state = valid_state(c, "fmi2SerializedFMUstateSize", FMUstate);
    if (state == NULL)
        return fmi2Error;
    if (size == NULL)
        return refuse(c, "fmi2SerializedFMUstateSize", "size is NULL");
    *size = serialized_size(state);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    ENTER("fmi2SerializeFMUstate", M_ANY);
    npc_fmu_state *state = valid_state(c, "fmi2SerializeFMUstate", FMUstate);
    if (state == NULL)
        return fmi2Error;
    if (serializedState == NULL || size < serialized_size(state))
        return refuse(c, "fmi2SerializeFMUstate", "buffer of %lu bytes, %lu needed",
                      (unsigned long)(serializedState ? size : 0),
                      (unsigned long)serialized_size(state));
    uint32_t head[2] = {NPC_STATE_MAGIC, NPC_STATE_FORMAT};
    uint32_t tail[2] = {(uint32_t)state->fmi_state, (uint32_t)state->n_variables};
    double times[3] = {state->time, state->start_time, state->max_step};
    uint64_t n = state->size;
    char guid[NPC_GUID_SIZE] = {0};
    strncpy(guid, L->decl.guid, sizeof guid - 1);
    char *p = serializedState;
    memcpy(p, head, 8), p += 8;
    memcpy(p, guid, sizeof guid), p += sizeof guid;
    memcpy(p, tail, 8), p += 8;
    memcpy(p, times, 24), p += 24;
    memcpy(p, state->held, state->n_variables * 8), p += state->n_variables * 8;
    memcpy(p, &n, 8), p += 8;
    if (n)
        memcpy(p, state->bytes, state->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    ENTER("fmi2DeSerializeFMUstate", M_ANY);
    uint32_t head[2] = {0, 0}, tail[2] = {0, 0};
    uint64_t n = 0;
    char guid[NPC_GUID_SIZE] = {0}, mine[NPC_GUID_SIZE] = {0};
    size_t nvar = L->decl.n_variables;
    const char *p = serializedState;
    strncpy(mine, L->decl.guid, sizeof mine - 1);
    if (p != NULL && size >= HEADER_SIZE + nvar * 8 + 8) {
        memcpy(head, p, 8);
        memcpy(guid, p + 8, sizeof guid);
        memcpy(tail, p + 8 + NPC_GUID_SIZE, 8);
        memcpy(&n, p + HEADER_SIZE + nvar * 8, 8);
    }
    if (FMUstate == NULL || head[0] != NPC_STATE_MAGIC || head[1] != NPC_STATE_FORMAT ||
        memcmp(guid, mine, sizeof guid) != 0 || tail[0] > ST_ERROR || tail[1] != nvar ||
        n != size - (HEADER_SIZE + nvar * 8 + 8))
        return refuse(c, "fmi2DeSerializeFMUstate", "the %lu bytes are not a state serialized "
                      "by this FMU (a serialized state of %s %s, format %u, of its size)",
                      (unsigned long)size, L->decl.model_name, L->decl.guid, NPC_STATE_FORMAT);
    npc_fmu_state *state = *FMUstate ? valid_state(c, "fmi2DeSerializeFMUstate", *FMUstate)
                                     : new_state(nvar);
    if (state == NULL)
        return *FMUstate ? fmi2Error : refuse(c, "fmi2DeSerializeFMUstate", "out of memory");
    if (state->capacity < n) {
        unsigned char *bytes = (unsigned char *)realloc(state->bytes, n ? n : 1);
        if (bytes == NULL) {
            if (!*FMUstate)
                free_state(state);
            return refuse(c, "fmi2DeSerializeFMUstate", "out of memory");
        }
        state->bytes = bytes;
        state->capacity = n;
    }
    double times[3];
    memcpy(times, p + 8 + NPC_GUID_SIZE + 8, 24);
    state->fmi_state = (npc_state)tail[0];
    state->time = times[0];
    state->start_time = times[1];
    state->max_step = times[2];
    memcpy(state->held, p + HEADER_SIZE, nvar * 8);
    state->n_held = 0;
    for (size_t i = 0; i < nvar; i++)
        state->n_held += state->held[i] != 0.0;
    state->size = (size_t)n;
    if (n)
        memcpy(state->bytes, p + HEADER_SIZE + nvar * 8 + 8, (size_t)n);
    *FMUstate = state;
    return fmi2OK;
}
