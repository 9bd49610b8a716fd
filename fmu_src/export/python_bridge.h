/* The Python FMUs' in-process bridge (python_bridge.c), as its two users see it:
 *
 *   python_model.c  the model interface of the export library (native/src/npc_model.h):
 *                   in process through these functions, or out of process through
 *                   out_of_process.c when the host's interpreter cannot be joined;
 *   child_main.c    the launcher of the out-of-process mode: these same functions, in a
 *                   process of the FMU's own, behind the protocol of oop_protocol.h.
 *
 * Every function has the meaning of its npc_model_* namesake in npc_model.h. */
#ifndef NPC_PYTHON_BRIDGE_H
#define NPC_PYTHON_BRIDGE_H

#include <stddef.h>

#include "npc_model.h"

#define NPC_MAX_PATHS 16
#define NPC_PATH_MAX 4096

/* resources/npc_fmu/runtime.cfg, written by taylor_npc.fmi.runtime. */
typedef struct {
    char python[32];      /* "3.11" */
    char abiflags[16];    /* sys.abiflags of the build Python: "", "t", "d", ... */
    char mode[16];        /* "bundled" or "light" */
    char libpython[NPC_PATH_MAX];
    char home[NPC_PATH_MAX];
    char paths[NPC_MAX_PATHS][NPC_PATH_MAX];
    int npaths;
    char hint[512];       /* what to do when libpython cannot be loaded */
    char preload[NPC_MAX_PATHS][NPC_PATH_MAX]; /* libraries the bundled modules need */
    int npreload;
    char glibc[16];       /* the oldest glibc the bundled binaries run on ("" unknown) */
    char glibc_from[256]; /* the bundled file that needs it */
} npc_config;

int npc_read_config(const char *resources, npc_config *cfg, char *err, size_t errlen);

/* The folder of a file URI (fmuResourceLocation); -1 with host->message set. */
int npc_resources_of(npc_host *host, const char *uri, char *resources, size_t n);

/* A whole file, NUL-terminated (malloc'ed), or NULL with the reason in err. */
char *npc_read_file(const char *path, char *err, size_t errlen);

/* How this process can run the FMU's Python. */
typedef enum {
    NPC_WAY_JOIN,  /* an interpreter of the FMU's ABI is in the process: use it */
    NPC_WAY_START, /* no interpreter: load the FMU's libpython and start it here */
    NPC_WAY_CHILD  /* an interpreter the FMU's code cannot run in: a child process */
} npc_way;

/* The way, and in `why` (for NPC_WAY_CHILD) what the host runs: "the host process runs
 * Python 3.12.1 (main, ...)". Loads nothing. */
npc_way npc_py_way(const npc_config *cfg, char *why, size_t n);

/* Every glibc the process could have, compared as numbers: 1 if `running` is older than
 * `floor` ("2.9" < "2.17" < "2.35"), 0 otherwise (also if either is unreadable). */
int npc_glibc_older(const char *running, const char *floor);

typedef struct npc_py npc_py;

/* NULL with host->message set. *wrong_abi = 1 (and NULL): the host's interpreter has
 * the FMU's minor version but not its ABI (boot.py's check); nothing was created. */
npc_py *npc_py_instantiate(npc_host *host, const npc_config *cfg, const char *resources,
                           const char *instance_name, int visible, int *wrong_abi);
void npc_py_free(npc_py *m);
/* Py_GetVersion() of the interpreter the slave runs in. */
const char *npc_py_version(void);
fmi2Status npc_py_setup_experiment(npc_py *m, double start_time, int has_stop,
                                   double stop_time, int has_tolerance, double tolerance);
fmi2Status npc_py_enter_initialization(npc_py *m);
fmi2Status npc_py_exit_initialization(npc_py *m);
fmi2Status npc_py_terminate(npc_py *m);
fmi2Status npc_py_reset(npc_py *m);
fmi2Status npc_py_get(npc_py *m, int type, const fmi2ValueReference vr[], size_t nvr,
                      void *values);
fmi2Status npc_py_set(npc_py *m, int type, const fmi2ValueReference vr[], size_t nvr,
                      const void *values);
fmi2Status npc_py_do_step(npc_py *m, double t, double dt);
fmi2Status npc_py_save(npc_py *m, unsigned char **buffer, size_t *capacity, size_t *size);
fmi2Status npc_py_restore(npc_py *m, const unsigned char *bytes, size_t size);

#endif /* NPC_PYTHON_BRIDGE_H */
