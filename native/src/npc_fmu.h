/* What a model file sees of the FMI 2.0 glue (native/src/fmi2.c).
 *
 * The variables live in arrays indexed by value reference, filled from the generated
 * config.h (from the Python twin's declaration): `R(c, h)` is the Real h, `B(c, observer)`
 * the Boolean observer. A model file defines its ModelState (in <Model>.h, included by
 * config.h) and the four hooks below (`I(c, n)` reads an Integer or Enumeration); the glue owns the FMI state machine, the
 * statuses, the checks of every set value, the FMU state and the logging.
 *
 * Hook semantics (those of the Python adapters' NpcSlave, fmu_src/npc_fmu_adapter.py):
 *   model_configure        derive everything from the parameters; fail naming one.
 *   model_initial_outputs  reset the state and set the outputs at the start time.
 *   model_refresh_outputs  (direct feedthrough) outputs from the inputs now set.
 *   model_advance          advance over [t, t + dt]; on failure leave the state as it was.
 * None of them allocates. */
#ifndef NPC_FMU_H
#define NPC_FMU_H

#include "fmi2Functions.h"
#include "npc_status.h"

enum { NPC_REAL, NPC_BOOLEAN, NPC_INTEGER };
enum { NPC_PARAMETER, NPC_CALCULATED_PARAMETER, NPC_INPUT, NPC_OUTPUT, NPC_LOCAL,
       NPC_INDEPENDENT };
enum { NPC_CONSTANT, NPC_FIXED, NPC_TUNABLE, NPC_DISCRETE, NPC_CONTINUOUS };

typedef struct {
    const char *name;
    int type;
    int causality;
    int variability;
    double start;
    int has_min;
    double min;
    int has_max;
    double max;
} npc_variable;

#include "config.h" /* generated: identifier, GUID, value references, ModelState */

/* Everything fmi2GetFMUstate saves: plain data, copied with one memcpy. */
typedef struct {
    double r[N_VARIABLES];
    fmi2Boolean b[N_VARIABLES];
    fmi2Integer i[N_VARIABLES]; /* Integer and Enumeration variables */
    ModelState s;
    double start_time;
    double time; /* the current communication point */
    int configured; /* the model was configured from the current parameters */
    int stale;      /* an input or the state changed since the outputs were computed */
    int started;    /* the initial outputs were computed (end of initialisation) */
    int mode;       /* FMI 2.0 state of the instance */
} npc_snapshot;

#define NPC_NAME_SIZE 128
#define NPC_MESSAGE_SIZE 512

struct npc_instance {
    npc_snapshot x;
    fmi2CallbackFunctions callbacks;
    int logging_on;
    char name[NPC_NAME_SIZE];
    char message[NPC_MESSAGE_SIZE];
};

#define R(c, var) ((c)->x.r[vr_##var])
#define B(c, var) ((c)->x.b[vr_##var])
#define I(c, var) ((c)->x.i[vr_##var])
#define STATE(c) (&(c)->x.s)

int model_configure(npc_instance *c);
void model_initial_outputs(npc_instance *c);
int model_refresh_outputs(npc_instance *c);
int model_advance(npc_instance *c, double t, double dt);

/* Checks that name the FMU variable, with the core's (taylor_npc.control.errors) wording. */
int npc_require_positive(npc_instance *c, const char *name, double value);
int npc_require_nonnegative(npc_instance *c, const char *name, double value);
int npc_require_finite(npc_instance *c, const char *name, double value);

#endif /* NPC_FMU_H */
