/* The model interface (native/src/npc_model.h) of the Python FMUs' export library.
 *
 * The glue (native/src/fmi2.c) calls these functions; they read the FMU's declaration
 * (resources/npc_fmu/declaration.cfg, the variable table the glue checks against, and
 * the GUID of modelDescription.xml) and run the FMU's Fmi2Slave one of two ways:
 *
 *  - in process (python_bridge.c), on the host's interpreter where the FMU's code can
 *    run in it, or on the FMU's own libpython where the process has no interpreter;
 *  - out of process (out_of_process.c), where the host runs an interpreter the FMU's
 *    code cannot join: another minor version, a free-threaded or debug build, another
 *    SOABI, or another libpython loaded privately. A child process started from the
 *    FMU's own launcher runs the FMU's bundled Python and the same bridge; every call is
 *    forwarded to it. TAYLOR_NPC_FMU_PROCESS=child asks for that mode in any host.
 *
 * Before it loads any libpython (its own here, or in the child), fmi2Instantiate checks
 * the machine's glibc against the oldest one the FMU's bundled binaries run on (glibc=
 * in runtime.cfg, measured at build time): an older glibc is one logged message and
 * NULL, never a loader error. A host whose interpreter is joined needs no such check:
 * the FMU then loads none of its bundled binaries beyond what the host already runs.
 */
#define _GNU_SOURCE
#include <gnu/libc-version.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "npc_model.h"
#include "out_of_process.h"
#include "python_bridge.h"

/* ------------------------------------------------------------- the declaration */
static char *npc_strdup(const char *s)
{
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d)
        memcpy(d, s, n);
    return d;
}

/* The guid="..." attribute of modelDescription.xml beside resources/ (empty if none). */
static void npc_model_guid(const char *resources, char *out, size_t n)
{
    char file[NPC_PATH_MAX], err[16];
    out[0] = '\0';
    snprintf(file, sizeof file, "%s/../modelDescription.xml", resources);
    char *text = npc_read_file(file, err, sizeof err);
    if (text == NULL)
        return;
    const char *g = strstr(text, " guid=\"");
    if (g != NULL) {
        g += 7;
        size_t i = 0;
        while (g[i] && g[i] != '"' && i + 1 < n) {
            out[i] = g[i];
            i++;
        }
        out[i] = '\0';
    }
    free(text);
}


/* ------------------------------------------------------------- the declaration */
/* resources/npc_fmu/declaration.cfg, written by taylor_npc.fmi.declaration.cfg_text. */
typedef struct {
    npc_variable *variables;
    char *names; /* every name, NUL-terminated, one after the other */
    char *model_name;
    char *guid;
} npc_table;

static void npc_table_free(npc_table *t)
{
    if (t == NULL)
        return;
    free(t->variables);
    free(t->names);
    free(t->model_name);
    free(t->guid);
    free(t);
}

static int npc_parse_variable(const char *text, npc_table *t, size_t n, size_t *names)
{
    npc_variable v;
    long vr;
    int used = 0;
    memset(&v, 0, sizeof v);
    if (sscanf(text, "%ld %d %d %d %lf %d %lf %d %lf %d %d %n", &vr, &v.type, &v.causality,
               &v.variability, &v.start, &v.has_min, &v.min, &v.has_max, &v.max,
               &v.min_exclusive, &v.integer, &used) != 11 ||
        vr < 0 || (size_t)vr >= n || text[used] == '\0' || v.type < NPC_REAL ||
        v.type > NPC_STRING || v.causality < NPC_PARAMETER || v.causality > NPC_INDEPENDENT ||
        v.variability < NPC_CONSTANT || v.variability > NPC_CONTINUOUS)
        return -1;
    char *name = t->names + *names;
    strcpy(name, text + used);
    *names += strlen(name) + 1;
    v.name = name;
    t->variables[vr] = v;
    return 0;
}

int npc_model_declare(npc_host *host, const char *resource_uri, npc_declaration *decl)
{
    char resources[NPC_PATH_MAX], file[NPC_PATH_MAX], guid[128], err[NPC_PATH_MAX + 256];
    memset(decl, 0, sizeof *decl);
    decl->sample_period = -1;
    if (npc_resources_of(host, resource_uri, resources, sizeof resources))
        return 1;
    snprintf(file, sizeof file, "%s/npc_fmu/declaration.cfg", resources);
    char *text = npc_read_file(file, err, sizeof err);
    if (text == NULL) {
        npc_host_fail(host, "%s", err);
        return 1;
    }
    size_t n = 0, names = 0;
    for (const char *line = text; line; line = strchr(line, '\n'), line = line ? line + 1 : NULL)
        if (strncmp(line, "variables=", 10) == 0)
            n = strtoul(line + 10, NULL, 10);
    npc_table *t = calloc(1, sizeof *t);
    int bad = t == NULL || n == 0 || n > 1000000 ||
              (t->variables = calloc(n, sizeof *t->variables)) == NULL ||
              (t->names = malloc(strlen(text) + 1)) == NULL;
    for (char *line = text; !bad && line;) {
        char *end = strchr(line, '\n');
        if (end)
            *end = '\0';
        if (strncmp(line, "model=", 6) == 0 && t->model_name == NULL)
            bad = (t->model_name = npc_strdup(line + 6)) == NULL;
        else if (strncmp(line, "samplePeriod=", 13) == 0)
            decl->sample_period = strtol(line + 13, NULL, 10);
        else if (strncmp(line, "maxSamplesPerStep=", 18) == 0)
            decl->max_samples_per_step = strtod(line + 18, NULL);
        else if (strncmp(line, "variable=", 9) == 0)
            bad = npc_parse_variable(line + 9, t, n, &names) != 0;
        line = end ? end + 1 : NULL;
    }
    free(text);
    if (bad || t->model_name == NULL || decl->sample_period >= (long)n ||
        (decl->sample_period >= 0 && t->variables[decl->sample_period].type != NPC_REAL)) {
        npc_table_free(t);
        npc_host_fail(host, "%s is damaged: rebuild the FMU", file);
        return 1;
    }
    npc_model_guid(resources, guid, sizeof guid);
    t->guid = npc_strdup(guid);
    decl->model_name = t->model_name;
    decl->guid = t->guid ? t->guid : "";
    decl->variables = t->variables;
    decl->n_variables = n;
    decl->owner = t;
    return 0;
}

void npc_model_release(npc_declaration *decl)
{
    npc_table_free((npc_table *)decl->owner);
    decl->owner = NULL;
    decl->variables = NULL;
    decl->n_variables = 0;
}

/* ------------------------------------------------------------------ the slave */
struct npc_model {
    npc_py *py;       /* in process */
    npc_child *child; /* or out of process */
};

/* The environment variable that asks for the out-of-process mode. */
#define NPC_PROCESS_VARIABLE "TAYLOR_NPC_FMU_PROCESS"

npc_model *npc_model_instantiate(npc_host *host, const npc_declaration *decl,
                                 const char *instance_name, const char *resource_uri,
                                 int visible, int logging_on)
{
    char resources[NPC_PATH_MAX], err[4096], why[512];
    (void)decl;
    (void)logging_on; /* the glue filters what the slave logs */
    if (npc_resources_of(host, resource_uri, resources, sizeof resources))
        return NULL;
    npc_config cfg;
    if (npc_read_config(resources, &cfg, err, sizeof err)) {
        npc_host_fail(host, "%s", err);
        return NULL;
    }
    const char *asked = getenv(NPC_PROCESS_VARIABLE);
    if (asked != NULL && asked[0] && strcmp(asked, "auto") != 0 && strcmp(asked, "child") != 0) {
        npc_host_fail(host, "%s=%s: expected auto (the default: in the host's process where "
                      "its Python can run the FMU) or child (always in a child process)",
                      NPC_PROCESS_VARIABLE, asked);
        return NULL;
    }
    npc_way way = npc_py_way(&cfg, why, sizeof why);
    if (asked != NULL && strcmp(asked, "child") == 0 && way != NPC_WAY_CHILD) {
        way = NPC_WAY_CHILD;
        snprintf(why, sizeof why, "%s=child", NPC_PROCESS_VARIABLE);
    }
    /* Before a libpython of the FMU's is loaded, here or in a child. */
    if (way != NPC_WAY_JOIN && npc_glibc_older(gnu_get_libc_version(), cfg.glibc)) {
        npc_host_fail(host, "this FMU's bundled Python needs glibc %s or newer (%s was built "
                      "against it) and this machine has glibc %s: run it on a Linux with "
                      "glibc %s or newer, or use its native twin (glibc 2.17 or newer; "
                      "docs/fmus.md, \"FMUs on another machine\")", cfg.glibc,
                      cfg.glibc_from[0] ? cfg.glibc_from : "its libpython",
                      gnu_get_libc_version(), cfg.glibc);
        return NULL;
    }
    npc_model *m = calloc(1, sizeof *m);
    if (m == NULL) {
        npc_host_fail(host, "out of memory");
        return NULL;
    }
    if (way != NPC_WAY_CHILD) {
        int wrong_abi = 0;
        m->py = npc_py_instantiate(host, &cfg, resources, instance_name, visible, &wrong_abi);
        if (m->py != NULL)
            return m;
        if (!wrong_abi) {
            free(m);
            return NULL;
        }
        snprintf(why, sizeof why, "%s", host->message);
        if (npc_glibc_older(gnu_get_libc_version(), cfg.glibc)) {
            npc_host_fail(host, "%s; its own Python needs glibc %s or newer and this "
                          "machine has glibc %s", why, cfg.glibc, gnu_get_libc_version());
            free(m);
            return NULL;
        }
    }
    m->child = npc_child_start(host, &cfg, resources, instance_name, visible, why);
    if (m->child == NULL) {
        free(m);
        return NULL;
    }
    return m;
}

void npc_model_free(npc_model *m)
{
    if (m->child)
        npc_child_free(m->child);
    else
        npc_py_free(m->py);
    free(m);
}

/* Each call goes where the slave is. */
#define NPC_FORWARD(call, ...) \
    return m->child ? npc_child_##call(m->child, __VA_ARGS__) : npc_py_##call(m->py, __VA_ARGS__)

fmi2Status npc_model_setup_experiment(npc_model *m, double start_time, int has_stop,
                                      double stop_time, int has_tolerance, double tolerance)
{
    NPC_FORWARD(setup_experiment, start_time, has_stop, stop_time, has_tolerance, tolerance);
}

fmi2Status npc_model_enter_initialization(npc_model *m)
{
    return m->child ? npc_child_enter_initialization(m->child)
                    : npc_py_enter_initialization(m->py);
}

fmi2Status npc_model_exit_initialization(npc_model *m)
{
    return m->child ? npc_child_exit_initialization(m->child)
                    : npc_py_exit_initialization(m->py);
}

fmi2Status npc_model_terminate(npc_model *m)
{
    return m->child ? npc_child_terminate(m->child) : npc_py_terminate(m->py);
}

fmi2Status npc_model_reset(npc_model *m)
{
    return m->child ? npc_child_reset(m->child) : npc_py_reset(m->py);
}

fmi2Status npc_model_get(npc_model *m, int type, const fmi2ValueReference vr[], size_t nvr,
                         void *values)
{
    NPC_FORWARD(get, type, vr, nvr, values);
}

fmi2Status npc_model_set(npc_model *m, int type, const fmi2ValueReference vr[], size_t nvr,
                         const void *values)
{
    NPC_FORWARD(set, type, vr, nvr, values);
}

fmi2Status npc_model_do_step(npc_model *m, double t, double dt)
{
    NPC_FORWARD(do_step, t, dt);
}

fmi2Status npc_model_save(npc_model *m, unsigned char **buffer, size_t *capacity,
                          size_t *size)
{
    NPC_FORWARD(save, buffer, capacity, size);
}

fmi2Status npc_model_restore(npc_model *m, const unsigned char *bytes, size_t size)
{
    NPC_FORWARD(restore, bytes, size);
}
