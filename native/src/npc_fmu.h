/* What a native model file sees (native/models/<Model>.c): its variables and four hooks.
 *
 * The variables live in arrays indexed by value reference, filled from the generated
 * config.h (from the Python twin's declaration): `R(c, h)` is the Real h, `B(c, observer)`
 * the Boolean observer, `I(c, n)` an Integer or Enumeration. A model file defines its
 * ModelState (in <Model>.h, included by config.h) and the hooks below. Everything FMI is
 * elsewhere: the rules in the glue (native/src/fmi2.c), the bookkeeping of the Python
 * adapters' NpcSlave (when to configure, lazy outputs, undoing a refused parameter) in
 * native/src/npc_slave.c.
 *
 * Hook semantics (those of the Python adapters' NpcSlave, fmu_src/npc_fmu_adapter.py):
 *   model_configure        derive everything from the parameters; fail naming one.
 *   model_initial_outputs  reset the state and set the outputs at the start time.
 *   model_refresh_outputs  (direct feedthrough) outputs from the inputs now set.
 *   model_advance          advance over [t, t + dt]; on failure leave the state as it was.
 * None of them allocates. The parameters they see are inside their declared ranges (the
 * glue checks them); a model checks only what the declaration cannot say. */
#ifndef NPC_FMU_H
#define NPC_FMU_H

#include "npc_model.h"
#include "npc_status.h"

#include "config.h" /* generated: identifier, GUID, value references, ModelState */

/* Everything an FMU state of a native model holds: plain data, copied with one memcpy. */
typedef struct {
    double r[N_VARIABLES];
    fmi2Boolean b[N_VARIABLES];
    fmi2Integer i[N_VARIABLES]; /* Integer and Enumeration variables */
    ModelState s;
    double start_time;
    double time;    /* the current communication point */
    int configured; /* the model was configured from the current parameters */
    int stale;      /* an input or the state changed since the outputs were computed */
    int started;    /* the initial outputs were computed (end of initialisation) */
    int phase;      /* instantiated, initialising, running or terminated */
} npc_snapshot;

struct npc_instance {
    npc_snapshot x;
    npc_host *host; /* the glue's: where npc_fail writes */
};

#define R(c, var) ((c)->x.r[vr_##var])
#define B(c, var) ((c)->x.b[vr_##var])
#define I(c, var) ((c)->x.i[vr_##var])
#define STATE(c) (&(c)->x.s)

/* The model file's instance behind an npc_model of npc_slave.c (for a harness that drives
 * a model through npc_model.h and then calls the model file's own functions). */
npc_instance *npc_slave_instance(npc_model *m);

int model_configure(npc_instance *c);
void model_initial_outputs(npc_instance *c);
int model_refresh_outputs(npc_instance *c);
int model_advance(npc_instance *c, double t, double dt);

/* Checks that name the FMU variable, with the core's (taylor_npc.control.errors) wording. */
int npc_require_positive(npc_instance *c, const char *name, double value);
int npc_require_nonnegative(npc_instance *c, const char *name, double value);
int npc_require_finite(npc_instance *c, const char *name, double value);

#endif /* NPC_FMU_H */
