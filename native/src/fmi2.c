/* FMI 2.0 co-simulation entry points, written once for every taylor-npc native FMU.
 *
 * The variables, their value references, causality, variability, start values and
 * min/max come from the generated config.h (the Python twin's declaration); the
 * equations from the model file (models/<Model>.c) through the hooks of npc_fmu.h.
 *
 * State machine (FMI 2.0.4, section 4.2.4): every entry point checks the instance's
 * state and refuses an illegal call with fmi2Error and a logged message naming the call
 * and the state. A bad value (an unknown value reference, an output set, a fixed
 * parameter set after initialisation, a non-finite value, a value outside min/max, a
 * parameter the model rejects, at fmi2SetReal after initialisation) is refused with
 * fmi2Error and a message naming the variable. As in the Python twins' export library
 * (fmu_src/export/npc_fmi2.c), every refusal leaves the instance as it was (no value
 * changed, the same state), so a master may correct the value and call again; a
 * fmi2DoStep whose communication point is not the FMU's time is refused (restore an FMU
 * state to go back). Allocation happens only in fmi2Instantiate, fmi2GetFMUstate and
 * fmi2DeSerializeFMUstate, never in fmi2DoStep. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "npc_fmu.h"

enum {
    MODE_INSTANTIATED = 1 << 0,
    MODE_INITIALIZATION = 1 << 1,
    MODE_STEP_COMPLETE = 1 << 2,
    MODE_STEP_FAILED = 1 << 3,
    MODE_TERMINATED = 1 << 4,
    MODE_ERROR = 1 << 5
};

#define ANY_MODE (MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP_COMPLETE | \
                  MODE_STEP_FAILED | MODE_TERMINATED | MODE_ERROR)
#define READ_MODES (MODE_INITIALIZATION | MODE_STEP_COMPLETE | MODE_STEP_FAILED | \
                    MODE_TERMINATED | MODE_ERROR)
#define WRITE_MODES (MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP_COMPLETE)

static const npc_variable VARIABLES[N_VARIABLES] = NPC_VARIABLE_TABLE;

#define SAMPLE_STATE_MAGIC "taylor-npc native FMU state 1"

typedef struct {
    char magic[32];
    char guid[64];
    size_t size;
} serial_header;

/* ------------------------------------------------------------------ logging */

static const char *mode_name(int mode) {
    switch (mode) {
    case MODE_INSTANTIATED: return "Instantiated";
    case MODE_INITIALIZATION: return "InitializationMode";
    case MODE_STEP_COMPLETE: return "StepComplete";
    case MODE_STEP_FAILED: return "StepFailed";
    case MODE_TERMINATED: return "Terminated";
    case MODE_ERROR: return "Error";
    default: return "unknown";
    }
}

/* The message is the logger's format argument (hosts that cannot format varargs, such
 * as fmpy's Python callback, print it as it is): a '%' in it is doubled. */
static void escape_percent(const char *text, char *out, size_t size) {
    size_t j = 0;
    for (; *text && j + 2 < size; text++) {
        if (*text == '%') out[j++] = '%';
        out[j++] = *text;
    }
    out[j] = '\0';
}

static void log_message(npc_instance *c, fmi2Status status, const char *text) {
    static const char *categories[] = {"logAll", "logStatusWarning", "logStatusDiscard",
                                       "logStatusError", "logStatusFatal", "logAll"};
    char escaped[2 * (NPC_NAME_SIZE + NPC_MESSAGE_SIZE + 160)];
    if (!c->callbacks.logger) return;
    if (status == fmi2OK && !c->logging_on) return;
    escape_percent(text, escaped, sizeof escaped);
    c->callbacks.logger(c->callbacks.componentEnvironment, c->name, status,
                        categories[status <= fmi2Pending ? status : 0], escaped);
}

int npc_fail(npc_instance *c, const char *format, ...) {
    va_list args;
    va_start(args, format);
    vsnprintf(c->message, sizeof c->message, format, args);
    va_end(args);
    return 1;
}

/* Log `where: message` as an error and return fmi2Error; the instance stays as it was. */
static fmi2Status error(npc_instance *c, const char *where) {
    char text[NPC_NAME_SIZE + NPC_MESSAGE_SIZE + 160];
    snprintf(text, sizeof text, "%s: %s: %s", c->name, where, c->message);
    log_message(c, fmi2Error, text);
    return fmi2Error;
}

/* The call is legal in `modes`; otherwise log it naming the call and the state. */
static int allowed(npc_instance *c, const char *call, int modes) {
    if (c->x.mode & modes) return 1;
    npc_fail(c, "illegal call in state %s", mode_name(c->x.mode));
    {
        char text[NPC_NAME_SIZE + NPC_MESSAGE_SIZE + 160];
        snprintf(text, sizeof text, "%s: %s: %s", c->name, call, c->message);
        log_message(c, fmi2Error, text);
    }
    return 0;
}

#define CHECK(call, modes)                                                         \
    do {                                                                           \
        if (!c) return fmi2Error;                                                  \
        if (!allowed(c, call, modes)) return fmi2Error;                            \
    } while (0)

int npc_require_positive(npc_instance *c, const char *name, double value) {
    if (value > 0.0 && isfinite(value)) return 0;
    return npc_fail(c, "%s must be a finite number > 0, got %.17g", name, value);
}

int npc_require_nonnegative(npc_instance *c, const char *name, double value) {
    if (value >= 0.0 && isfinite(value)) return 0;
    return npc_fail(c, "%s must be a finite number >= 0, got %.17g", name, value);
}

int npc_require_finite(npc_instance *c, const char *name, double value) {
    if (isfinite(value)) return 0;
    return npc_fail(c, "%s must be finite, got %.17g", name, value);
}

/* ------------------------------------------------------------- NpcSlave logic */

static void set_start_values(npc_instance *c) {
    int i;
    memset(&c->x, 0, sizeof c->x);
    for (i = 0; i < N_VARIABLES; i++) {
        if (VARIABLES[i].type == NPC_REAL) c->x.r[i] = VARIABLES[i].start;
        else if (VARIABLES[i].type == NPC_INTEGER) c->x.i[i] = (fmi2Integer)VARIABLES[i].start;
        else c->x.b[i] = VARIABLES[i].start != 0.0 ? fmi2True : fmi2False;
    }
    c->x.stale = 1;
    c->x.mode = MODE_INSTANTIATED;
}

/* Configure from the current parameters if one changed (NpcSlave._ensure_configured). */
static int ensure_configured(npc_instance *c) {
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
static int update_outputs(npc_instance *c) {
    if (!(c->x.mode & (MODE_INITIALIZATION | MODE_STEP_COMPLETE))) return 0;
    if (DIRECT_FEEDTHROUGH) {
        if (!c->x.stale) return 0;
        if (ensure_configured(c)) return 1;
        if (model_refresh_outputs(c)) return 1;
        c->x.stale = 0;
        return 0;
    }
    return c->x.started ? 0 : ensure_configured(c);
}

static int check_vr(npc_instance *c, fmi2ValueReference vr, int type) {
    static const char *names[] = {"Real", "Boolean", "Integer"};
    if (vr < N_VARIABLES && VARIABLES[vr].type == type) return 0;
    return npc_fail(c, "valueReference %u is not a%s %s variable of %s", (unsigned)vr,
                    type == NPC_INTEGER ? "n" : "", names[type], MODEL_NAME);
}

/* May `vr` be set to `value` now? (FMI 2.0 table 4.2.4) */
static int check_set(npc_instance *c, fmi2ValueReference vr, double value) {
    const npc_variable *v = &VARIABLES[vr];
    if (v->causality != NPC_PARAMETER && v->causality != NPC_INPUT)
        return npc_fail(c, "%s is not an input or a parameter: it cannot be set", v->name);
    if (v->variability == NPC_FIXED && c->x.mode == MODE_STEP_COMPLETE)
        return npc_fail(c, "%s is a fixed parameter: it cannot be changed after "
                        "initialisation", v->name);
    if (v->variability == NPC_CONSTANT)
        return npc_fail(c, "%s is a constant: it cannot be set", v->name);
    if (v->type == NPC_REAL && !isfinite(value))
        return npc_fail(c, "%s = %.17g is not finite", v->name, value);
    /* The declared min/max are refused where the Python twin refuses them: by the
       model's own checks (at fmi2ExitInitializationMode, or when a tunable parameter is
       set afterwards), with the core's wording, so both twins answer alike. */
    return 0;
}

static void mark_set(npc_instance *c, fmi2ValueReference vr) {
    if (VARIABLES[vr].causality == NPC_INPUT) c->x.stale = 1;
    else c->x.configured = 0;
}

/* After initialisation a parameter set is validated at once (the model configured from
 * it); a value the model refuses is undone with everything it touched. */
static int validate_set(npc_instance *c, const npc_snapshot *before) {
    if (!c->x.started || c->x.configured) return 0;
    if (!ensure_configured(c)) return 0;
    memcpy(&c->x, before, sizeof c->x);
    return 1;
}

/* ------------------------------------------------------------ FMI functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                              fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    npc_instance *c;
    const char *problem = NULL;
    (void)fmuResourceLocation;
    (void)visible;
    if (!instanceName || !instanceName[0]) problem = "fmi2Instantiate: instanceName is empty";
    else if (fmuType != fmi2CoSimulation)
        problem = "fmi2Instantiate: " MODEL_NAME " supports co-simulation only";
    else if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0)
        problem = "fmi2Instantiate: GUID does not match the modelDescription.xml of " MODEL_NAME;
    if (problem) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName ? instanceName : "?",
                              fmi2Error, "logStatusError", problem);
        return NULL;
    }
    c = (npc_instance *)calloc(1, sizeof *c);
    if (!c) return NULL;
    if (functions) c->callbacks = *functions;
    c->logging_on = loggingOn ? 1 : 0;
    strncpy(c->name, instanceName, sizeof c->name - 1);
    set_start_values(c);
    return c;
}

void fmi2FreeInstance(fmi2Component component) {
    free(component);
}

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[]) {
    npc_instance *c = (npc_instance *)component;
    size_t i;
    CHECK("fmi2SetDebugLogging", ANY_MODE);
    for (i = 0; i < nCategories; i++) {
        const char *k = categories[i];
        if (!k || (strcmp(k, "logAll") && strcmp(k, "logStatusWarning") &&
                   strcmp(k, "logStatusDiscard") && strcmp(k, "logStatusError") &&
                   strcmp(k, "logStatusFatal"))) {
            npc_fail(c, "unknown log category %s", k ? k : "(null)");
            return error(c, "fmi2SetDebugLogging");
        }
    }
    c->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    npc_instance *c = (npc_instance *)component;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK("fmi2SetupExperiment", MODE_INSTANTIATED);
    if (npc_require_finite(c, "startTime", startTime)) return error(c, "fmi2SetupExperiment");
    c->x.start_time = startTime;
    c->x.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component component) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2EnterInitializationMode", MODE_INSTANTIATED);
    c->x.mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component component) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2ExitInitializationMode", MODE_INITIALIZATION);
    if (ensure_configured(c)) return error(c, "fmi2ExitInitializationMode");
    model_initial_outputs(c);
    c->x.time = c->x.start_time;
    c->x.started = 1;
    c->x.stale = 1;
    c->x.mode = MODE_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component component) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2Terminate", MODE_STEP_COMPLETE | MODE_STEP_FAILED | MODE_ERROR);
    c->x.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component component) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2Reset", ANY_MODE);
    set_start_values(c);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    npc_instance *c = (npc_instance *)component;
    size_t i;
    CHECK("fmi2GetReal", READ_MODES);
    if (nvr && (!vr || !value)) {
        npc_fail(c, "null value reference or value array");
        return error(c, "fmi2GetReal");
    }
    for (i = 0; i < nvr; i++)
        if (check_vr(c, vr[i], NPC_REAL)) return error(c, "fmi2GetReal");
    for (i = 0; i < nvr; i++)
        if (VARIABLES[vr[i]].causality == NPC_OUTPUT) {
            if (update_outputs(c)) return error(c, "fmi2GetReal (output evaluation)");
            break;
        }
    for (i = 0; i < nvr; i++) value[i] = c->x.r[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    npc_instance *c = (npc_instance *)component;
    size_t i;
    npc_snapshot before;
    CHECK("fmi2SetReal", WRITE_MODES);
    if (nvr && (!vr || !value)) {
        npc_fail(c, "null value reference or value array");
        return error(c, "fmi2SetReal");
    }
    for (i = 0; i < nvr; i++)
        if (check_vr(c, vr[i], NPC_REAL) || check_set(c, vr[i], value[i]))
            return error(c, "fmi2SetReal");
    memcpy(&before, &c->x, sizeof before);
    for (i = 0; i < nvr; i++) {
        c->x.r[vr[i]] = value[i];
        mark_set(c, vr[i]);
    }
    if (validate_set(c, &before)) return error(c, "fmi2SetReal");
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[],
                          size_t nvr, fmi2Boolean value[]) {
    npc_instance *c = (npc_instance *)component;
    size_t i;
    CHECK("fmi2GetBoolean", READ_MODES);
    if (nvr && (!vr || !value)) {
        npc_fail(c, "null value reference or value array");
        return error(c, "fmi2GetBoolean");
    }
    for (i = 0; i < nvr; i++)
        if (check_vr(c, vr[i], NPC_BOOLEAN)) return error(c, "fmi2GetBoolean");
    for (i = 0; i < nvr; i++) value[i] = c->x.b[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component component, const fmi2ValueReference vr[],
                          size_t nvr, const fmi2Boolean value[]) {
    npc_instance *c = (npc_instance *)component;
    size_t i;
    npc_snapshot before;
    CHECK("fmi2SetBoolean", WRITE_MODES);
    if (nvr && (!vr || !value)) {
        npc_fail(c, "null value reference or value array");
        return error(c, "fmi2SetBoolean");
    }
    for (i = 0; i < nvr; i++)
        if (check_vr(c, vr[i], NPC_BOOLEAN) || check_set(c, vr[i], value[i] ? 1.0 : 0.0))
            return error(c, "fmi2SetBoolean");
    memcpy(&before, &c->x, sizeof before);
    for (i = 0; i < nvr; i++) {
        c->x.b[vr[i]] = value[i] ? fmi2True : fmi2False;
        mark_set(c, vr[i]);
    }
    if (validate_set(c, &before)) return error(c, "fmi2SetBoolean");
    return fmi2OK;
}

static fmi2Status no_variables(npc_instance *c, const char *call, size_t nvr) {
    if (nvr == 0) return fmi2OK;
    npc_fail(c, "%s has no variables of this type", MODEL_NAME);
    return error(c, call);
}

fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[],
                          size_t nvr, fmi2Integer value[]) {
    npc_instance *c = (npc_instance *)component;
    size_t i;
    CHECK("fmi2GetInteger", READ_MODES);
    if (nvr && (!vr || !value)) {
        npc_fail(c, "null value reference or value array");
        return error(c, "fmi2GetInteger");
    }
    for (i = 0; i < nvr; i++)
        if (check_vr(c, vr[i], NPC_INTEGER)) return error(c, "fmi2GetInteger");
    for (i = 0; i < nvr; i++)
        if (VARIABLES[vr[i]].causality == NPC_OUTPUT) {
            if (update_outputs(c)) return error(c, "fmi2GetInteger (output evaluation)");
            break;
        }
    for (i = 0; i < nvr; i++) value[i] = c->x.i[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component component, const fmi2ValueReference vr[],
                          size_t nvr, const fmi2Integer value[]) {
    npc_instance *c = (npc_instance *)component;
    size_t i;
    npc_snapshot before;
    CHECK("fmi2SetInteger", WRITE_MODES);
    if (nvr && (!vr || !value)) {
        npc_fail(c, "null value reference or value array");
        return error(c, "fmi2SetInteger");
    }
    for (i = 0; i < nvr; i++)
        if (check_vr(c, vr[i], NPC_INTEGER) || check_set(c, vr[i], (double)value[i]))
            return error(c, "fmi2SetInteger");
    memcpy(&before, &c->x, sizeof before);
    for (i = 0; i < nvr; i++) {
        c->x.i[vr[i]] = value[i];
        mark_set(c, vr[i]);
    }
    if (validate_set(c, &before)) return error(c, "fmi2SetInteger");
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component component, const fmi2ValueReference vr[],
                         size_t nvr, fmi2String value[]) {
    npc_instance *c = (npc_instance *)component;
    (void)vr;
    (void)value;
    CHECK("fmi2GetString", READ_MODES);
    return no_variables(c, "fmi2GetString", nvr);
}

fmi2Status fmi2SetString(fmi2Component component, const fmi2ValueReference vr[],
                         size_t nvr, const fmi2String value[]) {
    npc_instance *c = (npc_instance *)component;
    (void)vr;
    (void)value;
    CHECK("fmi2SetString", WRITE_MODES);
    return no_variables(c, "fmi2SetString", nvr);
}

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    npc_instance *c = (npc_instance *)component;
    int i;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK("fmi2DoStep", MODE_STEP_COMPLETE);
    if (!(communicationStepSize > 0.0 && isfinite(communicationStepSize))) {
        npc_fail(c, "communication step size %.17g must be finite and > 0",
                 communicationStepSize);
        return error(c, "fmi2DoStep");
    }
    if (!isfinite(currentCommunicationPoint)) {
        npc_fail(c, "communication point %.17g is not finite", currentCommunicationPoint);
        return error(c, "fmi2DoStep");
    }
    {
        double tol = 1e-9 * fmax(fabs(c->x.time), communicationStepSize);
        if (!(fabs(currentCommunicationPoint - c->x.time) <= tol)) {
            npc_fail(c, "currentCommunicationPoint %.17g is not the FMU's time %.17g (restore "
                     "an FMU state to go back)", currentCommunicationPoint, c->x.time);
            return error(c, "fmi2DoStep");
        }
    }
    if (ensure_configured(c)) return error(c, "fmi2DoStep (parameters)");
    for (i = 0; i < N_VARIABLES; i++)
        if (VARIABLES[i].causality == NPC_INPUT && VARIABLES[i].type == NPC_REAL &&
            !isfinite(c->x.r[i])) {
            npc_fail(c, "input %s = %.17g is not finite", VARIABLES[i].name, c->x.r[i]);
            return error(c, "fmi2DoStep");
        }
    if (model_advance(c, currentCommunicationPoint, communicationStepSize)) {
        char where[96];
        snprintf(where, sizeof where, "fmi2DoStep at t=%.17g", currentCommunicationPoint);
        return error(c, where);
    }
    c->x.time = currentCommunicationPoint + communicationStepSize;
    c->x.stale = 1;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component component) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2CancelStep", ANY_MODE);
    npc_fail(c, "fmi2DoStep never returns fmi2Pending: there is no step to cancel");
    return error(c, "fmi2CancelStep");
}

fmi2Status fmi2GetStatus(fmi2Component component, const fmi2StatusKind s,
                         fmi2Status *value) {
    npc_instance *c = (npc_instance *)component;
    (void)s;
    (void)value;
    CHECK("fmi2GetStatus", ANY_MODE);
    return fmi2Discard; /* no asynchronous step: nothing to report */
}

fmi2Status fmi2GetRealStatus(fmi2Component component, const fmi2StatusKind s,
                             fmi2Real *value) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2GetRealStatus", ANY_MODE);
    if (s == fmi2LastSuccessfulTime && value) {
        *value = c->x.time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component component, const fmi2StatusKind s,
                                fmi2Integer *value) {
    npc_instance *c = (npc_instance *)component;
    (void)s;
    (void)value;
    CHECK("fmi2GetIntegerStatus", ANY_MODE);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component component, const fmi2StatusKind s,
                                fmi2Boolean *value) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2GetBooleanStatus", ANY_MODE);
    if (s == fmi2Terminated && value) {
        *value = fmi2False; /* the FMU never asks to end the simulation */
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component component, const fmi2StatusKind s,
                               fmi2String *value) {
    npc_instance *c = (npc_instance *)component;
    (void)s;
    (void)value;
    CHECK("fmi2GetStringStatus", ANY_MODE);
    return fmi2Discard;
}

static fmi2Status unsupported(fmi2Component component, const char *call, const char *why) {
    npc_instance *c = (npc_instance *)component;
    if (!c) return fmi2Error;
    npc_fail(c, "not supported: %s", why);
    return error(c, call);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs is false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives",
                       "maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vU[],
                                        size_t nU, const fmi2ValueReference vK[],
                                        size_t nK, const fmi2Real dvK[], fmi2Real dvU[]) {
    (void)vU;
    (void)nU;
    (void)vK;
    (void)nK;
    (void)dvK;
    (void)dvU;
    return unsupported(c, "fmi2GetDirectionalDerivative",
                       "providesDirectionalDerivative is false");
}

/* ---------------------------------------------------------------- FMU state */

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *state) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2GetFMUstate", ANY_MODE);
    if (!state) {
        npc_fail(c, "FMUstate pointer is null");
        return error(c, "fmi2GetFMUstate");
    }
    if (!*state) {
        *state = malloc(sizeof(npc_snapshot));
        if (!*state) {
            npc_fail(c, "out of memory");
            return error(c, "fmi2GetFMUstate");
        }
    }
    memcpy(*state, &c->x, sizeof(npc_snapshot));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate state) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2SetFMUstate", ANY_MODE);
    if (!state) {
        npc_fail(c, "FMUstate is null");
        return error(c, "fmi2SetFMUstate");
    }
    memcpy(&c->x, state, sizeof(npc_snapshot));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *state) {
    npc_instance *c = (npc_instance *)component;
    CHECK("fmi2FreeFMUstate", ANY_MODE);
    if (state) {
        free(*state);
        *state = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate state,
                                      size_t *size) {
    npc_instance *c = (npc_instance *)component;
    (void)state;
    CHECK("fmi2SerializedFMUstateSize", ANY_MODE);
    if (!size) {
        npc_fail(c, "size pointer is null");
        return error(c, "fmi2SerializedFMUstateSize");
    }
    *size = sizeof(serial_header) + sizeof(npc_snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate state,
                                 fmi2Byte bytes[], size_t size) {
    npc_instance *c = (npc_instance *)component;
    serial_header header;
    CHECK("fmi2SerializeFMUstate", ANY_MODE);
    if (!state || !bytes || size < sizeof header + sizeof(npc_snapshot)) {
        npc_fail(c, "null state or buffer, or buffer of %lu bytes < %lu",
                 (unsigned long)size, (unsigned long)(sizeof header + sizeof(npc_snapshot)));
        return error(c, "fmi2SerializeFMUstate");
    }
    memset(&header, 0, sizeof header);
    strncpy(header.magic, SAMPLE_STATE_MAGIC, sizeof header.magic - 1);
    strncpy(header.guid, MODEL_GUID, sizeof header.guid - 1);
    header.size = sizeof(npc_snapshot);
    memcpy(bytes, &header, sizeof header);
    memcpy(bytes + sizeof header, state, sizeof(npc_snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte bytes[],
                                   size_t size, fmi2FMUstate *state) {
    npc_instance *c = (npc_instance *)component;
    serial_header header;
    CHECK("fmi2DeSerializeFMUstate", ANY_MODE);
    if (!bytes || !state || size != sizeof header + sizeof(npc_snapshot)) {
        npc_fail(c, "serialized state of %lu bytes, expected %lu", (unsigned long)size,
                 (unsigned long)(sizeof header + sizeof(npc_snapshot)));
        return error(c, "fmi2DeSerializeFMUstate");
    }
    memcpy(&header, bytes, sizeof header);
    if (strncmp(header.magic, SAMPLE_STATE_MAGIC, sizeof header.magic) != 0 ||
        strncmp(header.guid, MODEL_GUID, sizeof header.guid) != 0 ||
        header.size != sizeof(npc_snapshot)) {
        npc_fail(c, "the serialized state is not one of %s %s", MODEL_NAME, MODEL_GUID);
        return error(c, "fmi2DeSerializeFMUstate");
    }
    if (!*state) {
        *state = malloc(sizeof(npc_snapshot));
        if (!*state) {
            npc_fail(c, "out of memory");
            return error(c, "fmi2DeSerializeFMUstate");
        }
    }
    memcpy(*state, bytes + sizeof header, sizeof(npc_snapshot));
    return fmi2OK;
}
