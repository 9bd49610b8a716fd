/* The model interface of the FMI 2.0 glue (native/src/fmi2.c).
 *
 * The glue owns every rule of the FMI 2.0 standard: the state machine, the statuses,
 * the checks of every value a master sets against the declared variable table, the FMU
 * state records and their serialised form, the freed-instance marker, the logging. Below
 * it, a model implementation only computes; it is called in a legal order with values
 * the glue has already checked. Three implementations fit this interface:
 *
 *   native/src/npc_slave.c          the native twins (the C models of native/models);
 *   fmu_src/export/python_bridge.c  the pythonfmu FMUs: forwards each call to the
 *                                   adapter's Fmi2Slave in an embedded interpreter;
 *   (issue 21) a proxy forwarding each call over shared memory to a child process.
 *
 * Every request is plain data (value references, value arrays, doubles; an FMU state is
 * bytes), so a call can be copied into a fixed-size message without allocation.
 *
 * Failures: a function returns fmi2Error (or fmi2Discard from do_step, fmi2Fatal if the
 * implementation cannot go on) after writing one line into host->message with
 * npc_host_fail; the glue logs it as "<call>: <message>". A refused call must leave the
 * model as it was. fmi2Warning: the call worked, a warning was logged. */
#ifndef NPC_MODEL_H
#define NPC_MODEL_H

#include <stddef.h>

#include "fmi2Functions.h"

/* ----------------------------------------------------------- the declaration */

enum { NPC_REAL, NPC_BOOLEAN, NPC_INTEGER, NPC_STRING };
enum { NPC_PARAMETER, NPC_CALCULATED_PARAMETER, NPC_INPUT, NPC_OUTPUT, NPC_LOCAL,
       NPC_INDEPENDENT };
enum { NPC_CONSTANT, NPC_FIXED, NPC_TUNABLE, NPC_DISCRETE, NPC_CONTINUOUS };

/* One ScalarVariable of the model description, indexed by value reference. The ranges
 * are FMI's min/max (inclusive) plus what the taylor-npc tool annotation adds to them:
 * min_exclusive (the value must be > min) and integer (a Real that holds an integer). */
typedef struct {
    const char *name; /* NULL: no variable has this value reference */
    int type;
    int causality;
    int variability;
    double start;
    int has_min;
    double min;
    int has_max;
    double max;
    int min_exclusive;
    int integer;
} npc_variable;

/* What the glue checks against: generated from the one declaration, the Python adapter's
 * model description (taylor_npc.fmi.declaration), into config.h for a native model and
 * into resources/npc_fmu/declaration.cfg for a Python FMU. */
typedef struct {
    const char *model_name;
    const char *guid; /* "" if unknown: then the GUID is not checked */
    const npc_variable *variables;
    size_t n_variables; /* value references 0 .. n_variables - 1 */
    /* Bounded work per fmi2DoStep: with a sample period (a fixed Real parameter), a step
     * may span at most max_samples_per_step samples. sample_period < 0: no limit. */
    long sample_period;
    double max_samples_per_step;
    void *owner; /* the implementation's: what npc_model_release frees */
} npc_declaration;

/* ---------------------------------------------------------------- the host */

#define NPC_MESSAGE_SIZE 2048

/* The glue's side of one instance, as the implementation sees it. */
typedef struct npc_host npc_host;
struct npc_host {
    char message[NPC_MESSAGE_SIZE]; /* why the last call failed */
    /* Log a message of the model's own (not a failure), e.g. the Python slave's log
     * queue; the glue filters by status and loggingOn. */
    void (*log)(npc_host *host, fmi2Status status, const char *category, const char *text);
    void *glue;
};

/* Write the reason of a failure into host->message; returns fmi2Error. */
#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
fmi2Status npc_host_fail(npc_host *host, const char *format, ...);

/* ------------------------------------------------------ the implementation */

typedef struct npc_model npc_model; /* opaque to the glue */

/* The declaration of the FMU whose resources folder is `resource_uri` (may be NULL for
 * an implementation that needs none). Returns 0, or 1 with host->message set. */
int npc_model_declare(npc_host *host, const char *resource_uri, npc_declaration *decl);
void npc_model_release(npc_declaration *decl);

/* NULL with host->message set if the model cannot be created. */
npc_model *npc_model_instantiate(npc_host *host, const npc_declaration *decl,
                                 const char *instance_name, const char *resource_uri,
                                 int visible, int logging_on);
void npc_model_free(npc_model *m);

fmi2Status npc_model_setup_experiment(npc_model *m, double start_time, int has_stop,
                                      double stop_time, int has_tolerance, double tolerance);
fmi2Status npc_model_enter_initialization(npc_model *m);
/* Configure from the parameters (already checked against their declared ranges) and
 * compute the initial outputs; refused: the model stays in initialisation. */
fmi2Status npc_model_exit_initialization(npc_model *m);
fmi2Status npc_model_terminate(npc_model *m);
/* Back to the state fmi2Instantiate left (start values). */
fmi2Status npc_model_reset(npc_model *m);

/* `values` is an array of fmi2Real, fmi2Boolean, fmi2Integer or fmi2String after `type`.
 * Every value reference is one of `type`; a set one is an input or a parameter the glue
 * allows to be set now. A set parameter the model refuses is undone. */
fmi2Status npc_model_get(npc_model *m, int type, const fmi2ValueReference vr[], size_t nvr,
                         void *values);
fmi2Status npc_model_set(npc_model *m, int type, const fmi2ValueReference vr[], size_t nvr,
                         const void *values);

/* Advance over [t, t + dt]; the glue checked t, dt and the inputs. fmi2Discard: the step
 * did not complete (pythonfmu's do_step returned False). */
fmi2Status npc_model_do_step(npc_model *m, double t, double dt);

/* The model's part of an FMU state as bytes. save: write it into *buffer (capacity
 * *capacity, grown with realloc if too small: the only allocation) and its length
 * into *size. restore: the model as it was when saved; a state that does not fit is
 * refused and the model keeps its current state. */
fmi2Status npc_model_save(npc_model *m, unsigned char **buffer, size_t *capacity,
                          size_t *size);
fmi2Status npc_model_restore(npc_model *m, const unsigned char *bytes, size_t size);

#endif /* NPC_MODEL_H */
