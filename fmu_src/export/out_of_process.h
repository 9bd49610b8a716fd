/* The out-of-process mode of the Python FMUs, the host's side (out_of_process.c): a
 * model implementation (native/src/npc_model.h) that forwards every call to a child
 * process running the FMU's own Python (child_main.c), over oop_protocol.h. */
#ifndef NPC_OUT_OF_PROCESS_H
#define NPC_OUT_OF_PROCESS_H

#include <stddef.h>

#include "npc_model.h"
#include "python_bridge.h"

typedef struct npc_child npc_child;

/* Start the child from binaries/linux64/npc_fmu_child and instantiate the slave in it;
 * NULL with host->message set. `why` says why the FMU runs out of process (logged). */
npc_child *npc_child_start(npc_host *host, const npc_config *cfg, const char *resources,
                           const char *instance_name, int visible, const char *why);
/* Free the slave; the child has exited and been reaped when this returns. */
void npc_child_free(npc_child *c);
fmi2Status npc_child_setup_experiment(npc_child *c, double start_time, int has_stop,
                                      double stop_time, int has_tolerance, double tolerance);
fmi2Status npc_child_enter_initialization(npc_child *c);
fmi2Status npc_child_exit_initialization(npc_child *c);
fmi2Status npc_child_terminate(npc_child *c);
fmi2Status npc_child_reset(npc_child *c);
fmi2Status npc_child_get(npc_child *c, int type, const fmi2ValueReference vr[], size_t nvr,
                         void *values);
fmi2Status npc_child_set(npc_child *c, int type, const fmi2ValueReference vr[], size_t nvr,
                         const void *values);
fmi2Status npc_child_do_step(npc_child *c, double t, double dt);
fmi2Status npc_child_save(npc_child *c, unsigned char **buffer, size_t *capacity,
                          size_t *size);
fmi2Status npc_child_restore(npc_child *c, const unsigned char *bytes, size_t size);

#endif /* NPC_OUT_OF_PROCESS_H */
