/* taylor-npc FMI 2.0 co-simulation export library for pythonfmu's Fmi2Slave API.
 *
 * One binary for every taylor-npc FMU: it reads the FMU's runtime description
 * (resources/npc_fmu/runtime.cfg, written by taylor_npc.fmi.runtime), starts or joins a
 * CPython interpreter, runs resources/npc_fmu/boot.py to import the FMU's Python code and
 * create the Fmi2Slave, and forwards every FMI call to that object.
 *
 * What it guarantees (README, "FMUs on another machine"):
 *  - Isolation from the host's environment. An interpreter it starts is configured with
 *    PyConfig in isolated mode: explicit home and module search path from the FMU's
 *    resources, no site, no environment variables, no user site, no cwd on sys.path, no
 *    signal handlers. Nothing is taken from PATH, PYTHONHOME, PYTHONPATH or the cwd.
 *  - No link-time dependency on libpython. Every Python C-API function is looked up with
 *    dlsym, from the interpreter already in the process (a Python host, or another of our
 *    FMUs) or from the libpython this FMU names (its own copy in binaries/, or the build
 *    machine's for a light FMU), loaded by absolute path with RTLD_GLOBAL. A missing
 *    library or symbol is one logged message and fmi2Instantiate returns NULL, never a
 *    symbol-lookup error of the dynamic loader.
 *  - The FMI 2.0 state machine (section 4.2.4) is enforced here: a call outside its
 *    states returns fmi2Error with a message naming the call and the state.
 *  - Clean exit. The interpreter is never finalised: several FMUs and the host may share
 *    it, and finalising it from an exit handler or a library destructor runs Python and
 *    extension-module teardown code (casadi, OpenBLAS threads) after parts of the process
 *    are already gone. The process exits with its memory reclaimed by the OS; the
 *    libpython this library loaded is marked RTLD_NODELETE so no code it needs is
 *    unmapped while the process lives. fmi2FreeInstance releases the instance's Python
 *    objects; the instance's small C record is kept (marked freed) so that a second
 *    fmi2FreeInstance or a call after free is recognised and refused instead of touching
 *    freed memory.
 */
#define _GNU_SOURCE
#define PY_SSIZE_T_CLEAN
#include <Python.h> /* types and struct layouts only: every function is called via dlsym */

#include <dlfcn.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define NPC_MAGIC_LIVE 0x4e50434cu  /* "NPCL" */
#define NPC_MAGIC_FREED 0x4e504346u /* "NPCF" */
#define NPC_STATE_MAGIC 0x4e504353u /* "NPCS" */
#define NPC_MAX_PATHS 16
#define NPC_PATH_MAX 4096

/* ------------------------------------------------------------------ C-API by dlsym */
typedef struct {
    int loaded;
    int (*Py_IsInitialized)(void);
    const char *(*Py_GetVersion)(void);
    void (*PyPreConfig_InitIsolatedConfig)(PyPreConfig *);
    PyStatus (*Py_PreInitialize)(const PyPreConfig *);
    void (*PyConfig_InitIsolatedConfig)(PyConfig *);
    PyStatus (*PyConfig_SetBytesString)(PyConfig *, wchar_t **, const char *);
    PyStatus (*PyWideStringList_Append)(PyWideStringList *, const wchar_t *);
    wchar_t *(*Py_DecodeLocale)(const char *, size_t *);
    void (*PyMem_RawFree)(void *);
    PyStatus (*Py_InitializeFromConfig)(const PyConfig *);
    void (*PyConfig_Clear)(PyConfig *);
    int (*PyStatus_Exception)(PyStatus);
    PyThreadState *(*PyEval_SaveThread)(void);
    PyGILState_STATE (*PyGILState_Ensure)(void);
    void (*PyGILState_Release)(PyGILState_STATE);
    PyObject *(*PyRun_StringFlags)(const char *, int, PyObject *, PyObject *, PyCompilerFlags *);
    PyObject *(*PyDict_New)(void);
    int (*PyDict_SetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*PyDict_GetItemString)(PyObject *, const char *);
    PyObject *(*PyEval_GetBuiltins)(void);
    PyObject *(*PyObject_GetAttrString)(PyObject *, const char *);
    PyObject *(*PyObject_CallObject)(PyObject *, PyObject *);
    PyObject *(*PyTuple_New)(Py_ssize_t);
    int (*PyTuple_SetItem)(PyObject *, Py_ssize_t, PyObject *);
    PyObject *(*PyList_New)(Py_ssize_t);
    int (*PyList_SetItem)(PyObject *, Py_ssize_t, PyObject *);
    PyObject *(*PyList_GetItem)(PyObject *, Py_ssize_t);
    Py_ssize_t (*PyList_Size)(PyObject *);
    int (*PyList_SetSlice)(PyObject *, Py_ssize_t, Py_ssize_t, PyObject *);
    PyObject *(*PyFloat_FromDouble)(double);
    double (*PyFloat_AsDouble)(PyObject *);
    PyObject *(*PyLong_FromUnsignedLong)(unsigned long);
    PyObject *(*PyLong_FromLong)(long);
    long (*PyLong_AsLong)(PyObject *);
    PyObject *(*PyBool_FromLong)(long);
    int (*PyObject_IsTrue)(PyObject *);
    PyObject *(*PyUnicode_FromString)(const char *);
    const char *(*PyUnicode_AsUTF8)(PyObject *);
    PyObject *(*PyBytes_FromStringAndSize)(const char *, Py_ssize_t);
    int (*PyBytes_AsStringAndSize)(PyObject *, char **, Py_ssize_t *);
    PyObject *(*PyErr_Occurred)(void);
    void (*PyErr_Fetch)(PyObject **, PyObject **, PyObject **);
    void (*PyErr_NormalizeException)(PyObject **, PyObject **, PyObject **);
    void (*PyErr_Clear)(void);
    int (*PyErr_GivenExceptionMatches)(PyObject *, PyObject *);
    PyObject *(*PyObject_Str)(PyObject *);
    void (*Py_IncRef)(PyObject *);
    void (*Py_DecRef)(PyObject *);
    PyObject *None;
    PyObject *Exception; /* PyExc_Exception */
} npc_api;

static npc_api P;

static int npc_resolve(void *handle, char *err, size_t errlen)
{
#define NPC_SYM(name)                                                                   \
    do {                                                                                \
        *(void **)(&P.name) = dlsym(handle, #name);                                     \
        if (P.name == NULL) {                                                           \
            snprintf(err, errlen, "the Python library has no symbol %s", #name);        \
            return -1;                                                                  \
        }                                                                               \
    } while (0)
    NPC_SYM(Py_IsInitialized);
    NPC_SYM(Py_GetVersion);
    NPC_SYM(PyPreConfig_InitIsolatedConfig);
    NPC_SYM(Py_PreInitialize);
    NPC_SYM(PyConfig_InitIsolatedConfig);
    NPC_SYM(PyConfig_SetBytesString);
    NPC_SYM(PyWideStringList_Append);
    NPC_SYM(Py_DecodeLocale);
    NPC_SYM(PyMem_RawFree);
    NPC_SYM(Py_InitializeFromConfig);
    NPC_SYM(PyConfig_Clear);
    NPC_SYM(PyStatus_Exception);
    NPC_SYM(PyEval_SaveThread);
    NPC_SYM(PyGILState_Ensure);
    NPC_SYM(PyGILState_Release);
    NPC_SYM(PyRun_StringFlags);
    NPC_SYM(PyDict_New);
    NPC_SYM(PyDict_SetItemString);
    NPC_SYM(PyDict_GetItemString);
    NPC_SYM(PyEval_GetBuiltins);
    NPC_SYM(PyObject_GetAttrString);
    NPC_SYM(PyObject_CallObject);
    NPC_SYM(PyTuple_New);
    NPC_SYM(PyTuple_SetItem);
    NPC_SYM(PyList_New);
    NPC_SYM(PyList_SetItem);
    NPC_SYM(PyList_GetItem);
    NPC_SYM(PyList_Size);
    NPC_SYM(PyList_SetSlice);
    NPC_SYM(PyFloat_FromDouble);
    NPC_SYM(PyFloat_AsDouble);
    NPC_SYM(PyLong_FromUnsignedLong);
    NPC_SYM(PyLong_FromLong);
    NPC_SYM(PyLong_AsLong);
    NPC_SYM(PyBool_FromLong);
    NPC_SYM(PyObject_IsTrue);
    NPC_SYM(PyUnicode_FromString);
    NPC_SYM(PyUnicode_AsUTF8);
    NPC_SYM(PyBytes_FromStringAndSize);
    NPC_SYM(PyBytes_AsStringAndSize);
    NPC_SYM(PyErr_Occurred);
    NPC_SYM(PyErr_Fetch);
    NPC_SYM(PyErr_NormalizeException);
    NPC_SYM(PyErr_Clear);
    NPC_SYM(PyErr_GivenExceptionMatches);
    NPC_SYM(PyObject_Str);
    NPC_SYM(Py_IncRef);
    NPC_SYM(Py_DecRef);
#undef NPC_SYM
    P.None = (PyObject *)dlsym(handle, "_Py_NoneStruct");
    PyObject **exc = (PyObject **)dlsym(handle, "PyExc_Exception");
    if (P.None == NULL || exc == NULL) {
        snprintf(err, errlen, "the Python library has no symbol %s",
                 P.None == NULL ? "_Py_NoneStruct" : "PyExc_Exception");
        return -1;
    }
    P.Exception = *exc;
    P.loaded = 1;
    return 0;
}

/* --------------------------------------------------------------------- instances */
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
#define B(s) (1u << (s))
#define M_ANY_BUT_FATAL (B(ST_INSTANTIATED) | B(ST_INIT_MODE) | B(ST_STEP_COMPLETE) | \
                         B(ST_STEP_FAILED) | B(ST_TERMINATED) | B(ST_ERROR))
#define M_GET (B(ST_INIT_MODE) | B(ST_STEP_COMPLETE) | B(ST_STEP_FAILED) | \
               B(ST_TERMINATED) | B(ST_ERROR))
#define M_SET (B(ST_INSTANTIATED) | B(ST_INIT_MODE) | B(ST_STEP_COMPLETE))
#define M_STATE_IO M_ANY_BUT_FATAL
#define M_STATUS (B(ST_STEP_COMPLETE) | B(ST_STEP_FAILED) | B(ST_TERMINATED))

typedef struct {
    uint32_t magic;
    npc_state state;
    char *name;
    char *resources; /* file system path of resources/ */
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    int logging_on;
    double time;
    double start_time;
    PyObject *slave;
    PyObject *log_queue;
    PyObject *m_get_real, *m_set_real, *m_get_boolean, *m_set_boolean;
    PyObject *m_get_integer, *m_set_integer, *m_get_string, *m_set_string;
    PyObject *m_do_step;
    PyObject *strings; /* keeps the strings returned by fmi2GetString alive */
    PyObject *make, *make_args; /* boot.py's make_slave and its arguments, for fmi2Reset */
} npc_instance;

typedef struct {
    uint32_t magic;
    PyObject *state; /* the slave's _get_fmu_state() */
    double time;
    double start_time;
    npc_state fmi_state;
} npc_fmu_state;

static void npc_vlog(npc_instance *c, fmi2Status status, const char *category,
                     const char *fmt, va_list ap)
{
    char msg[2048];
    vsnprintf(msg, sizeof msg, fmt, ap);
    if (c != NULL && c->magic == NPC_MAGIC_LIVE && c->logger != NULL) {
        /* The message is the logger's format string: many hosts (fmpy) cannot read
         * variadic arguments, and a printf-style host must not see a bare '%'. */
        char escaped[4096];
        size_t j = 0;
        for (size_t i = 0; msg[i] && j + 2 < sizeof escaped; i++) {
            if (msg[i] == '%')
                escaped[j++] = '%';
            escaped[j++] = msg[i];
        }
        escaped[j] = '\0';
        c->logger(c->env, c->name, status, category, escaped);
    } else {
        fprintf(stderr, "%s [%s]: %s\n", c != NULL && c->name ? c->name : "taylor-npc FMU",
                category, msg);
        fflush(stderr);
    }
}

__attribute__((format(printf, 4, 5)))
static void npc_log(npc_instance *c, fmi2Status status, const char *category,
                    const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    npc_vlog(c, status, category, fmt, ap);
    va_end(ap);
}

/* Log the pending Python exception (GIL held) with `what` in front; clear it. Returns
 * fmi2Error for an Exception, fmi2Fatal for a BaseException that is not one
 * (SystemExit, KeyboardInterrupt): the interpreter is then not in a state to go on. */
static fmi2Status npc_python_error(npc_instance *c, const char *what)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    P.PyErr_Fetch(&type, &value, &tb);
    P.PyErr_NormalizeException(&type, &value, &tb);
    const char *text = NULL, *tname = NULL;
    PyObject *str = value ? P.PyObject_Str(value) : NULL;
    if (str)
        text = P.PyUnicode_AsUTF8(str);
    PyObject *name = type ? P.PyObject_GetAttrString(type, "__name__") : NULL;
    if (name)
        tname = P.PyUnicode_AsUTF8(name);
    if (P.PyErr_Occurred())
        P.PyErr_Clear();
    int ordinary = type != NULL && P.PyErr_GivenExceptionMatches(type, P.Exception);
    fmi2Status status = ordinary ? fmi2Error : fmi2Fatal;
    npc_log(c, status, ordinary ? "logStatusError" : "logStatusFatal", "%s: %s%s%s", what,
            (tname && strcmp(tname, "NpcFmuError") && strcmp(tname, "ParameterError"))
                ? tname : "",
            (tname && strcmp(tname, "NpcFmuError") && strcmp(tname, "ParameterError"))
                ? ": " : "",
            text ? text : "(no message)");
    if (str) P.Py_DecRef(str);
    if (name) P.Py_DecRef(name);
    if (type) P.Py_DecRef(type);
    if (value) P.Py_DecRef(value);
    if (tb) P.Py_DecRef(tb);
    if (status == fmi2Fatal && c != NULL)
        c->state = ST_FATAL;
    return status;
}

/* Forward the slave's log queue (pythonfmu LogMsg objects) to the logger; GIL held. */
static fmi2Status npc_drain_log(npc_instance *c)
{
    fmi2Status worst = fmi2OK;
    if (c->log_queue == NULL)
        return worst;
    Py_ssize_t n = P.PyList_Size(c->log_queue);
    if (n <= 0)
        return worst;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *m = P.PyList_GetItem(c->log_queue, i); /* borrowed */
        PyObject *st = P.PyObject_GetAttrString(m, "status");
        PyObject *cat = P.PyObject_GetAttrString(m, "category");
        PyObject *msg = P.PyObject_GetAttrString(m, "msg");
        long status = st ? P.PyLong_AsLong(st) : fmi2OK;
        const char *category = cat ? P.PyUnicode_AsUTF8(cat) : NULL;
        PyObject *msg_str = msg ? P.PyObject_Str(msg) : NULL;
        const char *text = msg_str ? P.PyUnicode_AsUTF8(msg_str) : NULL;
        if (P.PyErr_Occurred())
            P.PyErr_Clear();
        if (status < fmi2OK || status > fmi2Pending)
            status = fmi2OK;
        if (c->logging_on || status >= fmi2Warning)
            npc_log(c, (fmi2Status)status, category ? category : "logAll", "%s",
                    text ? text : "");
        if (status >= fmi2Warning && status > (long)worst && status != fmi2Pending)
            worst = (fmi2Status)status;
        if (st) P.Py_DecRef(st);
        if (cat) P.Py_DecRef(cat);
        if (msg) P.Py_DecRef(msg);
        if (msg_str) P.Py_DecRef(msg_str);
    }
    P.PyList_SetSlice(c->log_queue, 0, n, NULL);
    if (P.PyErr_Occurred())
        P.PyErr_Clear();
    return worst;
}

/* Common entry check: instance valid and the call allowed in its state. */
static int npc_enter(npc_instance *c, const char *call, unsigned allowed, fmi2Status *out)
{
    if (c == NULL) {
        fprintf(stderr, "taylor-npc FMU: %s called with a NULL instance: ignored\n", call);
        *out = fmi2Error;
        return 0;
    }
    if (c->magic == NPC_MAGIC_FREED) {
        fprintf(stderr, "%s: %s called after fmi2FreeInstance: ignored\n",
                c->name ? c->name : "taylor-npc FMU", call);
        *out = fmi2Error;
        return 0;
    }
    if (c->magic != NPC_MAGIC_LIVE) {
        fprintf(stderr, "taylor-npc FMU: %s called with a pointer that is not an instance "
                        "of this FMU: ignored\n", call);
        *out = fmi2Error;
        return 0;
    }
    if (c->state == ST_FATAL) {
        npc_log(c, fmi2Fatal, "logStatusFatal",
                "%s: the instance is in state fatal after an earlier fmi2Fatal; only "
                "fmi2FreeInstance is possible", call);
        *out = fmi2Fatal;
        return 0;
    }
    if (!(allowed & B(c->state))) {
        npc_log(c, fmi2Error, "logStatusError", "%s is not allowed in state %s", call,
                STATE_NAMES[c->state]);
        *out = fmi2Error;
        return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------- runtime config */
typedef struct {
    char python[32];      /* "3.11" */
    char mode[16];        /* "bundled" or "light" */
    char libpython[NPC_PATH_MAX];
    char home[NPC_PATH_MAX];
    char paths[NPC_MAX_PATHS][NPC_PATH_MAX];
    int npaths;
    char hint[512];       /* what to do when libpython cannot be loaded */
    char preload[NPC_MAX_PATHS][NPC_PATH_MAX]; /* libraries the bundled modules need */
    int npreload;
} npc_config;

/* Absolute path: relative entries in runtime.cfg are relative to resources/. */
static void npc_abspath(char *out, size_t n, const char *resources, const char *value)
{
    if (value[0] == '/')
        snprintf(out, n, "%s", value);
    else
        snprintf(out, n, "%s/%s", resources, value);
}

static int npc_read_config(const char *resources, npc_config *cfg, char *err, size_t errlen)
{
    char file[NPC_PATH_MAX];
    snprintf(file, sizeof file, "%s/npc_fmu/runtime.cfg", resources);
    FILE *f = fopen(file, "r");
    if (f == NULL) {
        snprintf(err, errlen, "cannot read %s (%s): the FMU's resources are missing or "
                 "unreadable; extract the whole FMU again, readable by this user", file,
                 strerror(errno));
        return -1;
    }
    memset(cfg, 0, sizeof *cfg);
    char line[NPC_PATH_MAX + 64];
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = '\0';
        char *eq = strchr(line, '=');
        if (line[0] == '#' || eq == NULL)
            continue;
        *eq = '\0';
        const char *key = line, *value = eq + 1;
        if (strcmp(key, "python") == 0)
            snprintf(cfg->python, sizeof cfg->python, "%s", value);
        else if (strcmp(key, "mode") == 0)
            snprintf(cfg->mode, sizeof cfg->mode, "%s", value);
        else if (strcmp(key, "libpython") == 0)
            npc_abspath(cfg->libpython, sizeof cfg->libpython, resources, value);
        else if (strcmp(key, "home") == 0)
            npc_abspath(cfg->home, sizeof cfg->home, resources, value);
        else if (strcmp(key, "path") == 0 && cfg->npaths < NPC_MAX_PATHS)
            npc_abspath(cfg->paths[cfg->npaths++], NPC_PATH_MAX, resources, value);
        else if (strcmp(key, "preload") == 0 && cfg->npreload < NPC_MAX_PATHS)
            npc_abspath(cfg->preload[cfg->npreload++], NPC_PATH_MAX, resources, value);
        else if (strcmp(key, "hint") == 0)
            snprintf(cfg->hint, sizeof cfg->hint, "%s", value);
    }
    fclose(f);
    if (!cfg->python[0] || !cfg->libpython[0] || !cfg->home[0]) {
        snprintf(err, errlen, "%s lacks python, libpython or home: the FMU is damaged; "
                 "rebuild it", file);
        return -1;
    }
    return 0;
}

/* "3.11" from "3.11.7 (main, ...)". */
static void npc_minor(const char *version, char *out, size_t n)
{
    size_t i = 0;
    int dots = 0;
    while (version[i] && i + 1 < n) {
        if (version[i] == '.' && ++dots == 2)
            break;
        if (version[i] == ' ')
            break;
        out[i] = version[i];
        i++;
    }
    out[i] = '\0';
}

/* ------------------------------------------------------------------ interpreter */
static int npc_config_status(PyStatus st, const char *what, char *err, size_t errlen)
{
    if (P.PyStatus_Exception(st)) {
        snprintf(err, errlen, "%s failed: %s%s%s", what, st.func ? st.func : "",
                 st.func ? ": " : "", st.err_msg ? st.err_msg : "unknown error");
        return -1;
    }
    return 0;
}

static int npc_start_interpreter(const npc_config *cfg, char *err, size_t errlen)
{
    PyPreConfig pre;
    P.PyPreConfig_InitIsolatedConfig(&pre);
    pre.utf8_mode = 1;        /* file names and text do not depend on the host's locale */
    pre.configure_locale = 0; /* leave the host's LC_CTYPE alone */
    if (npc_config_status(P.Py_PreInitialize(&pre), "Py_PreInitialize", err, errlen))
        return -1;

    PyConfig config;
    P.PyConfig_InitIsolatedConfig(&config);
    config.isolated = 1;
    config.use_environment = 0;
    config.site_import = 0;
    config.user_site_directory = 0;
    config.safe_path = 1;
    config.install_signal_handlers = 0; /* signals belong to the host */
    config.write_bytecode = 0;          /* never write into the extracted FMU */
    config.pathconfig_warnings = 0;
    config.parse_argv = 0;
    config.configure_c_stdio = 0;
    config.buffered_stdio = 0;
    char program[NPC_PATH_MAX];
    snprintf(program, sizeof program, "%s/bin/python%s", cfg->home, cfg->python);
    int bad = npc_config_status(P.PyConfig_SetBytesString(&config, &config.home, cfg->home),
                                "PyConfig home", err, errlen)
              || npc_config_status(P.PyConfig_SetBytesString(&config, &config.program_name,
                                                             program), "PyConfig program_name",
                                   err, errlen)
              || npc_config_status(P.PyConfig_SetBytesString(&config, &config.executable,
                                                             program), "PyConfig executable",
                                   err, errlen);
    const char *prefixes_ok = "PyConfig prefix";
    if (!bad)
        bad = npc_config_status(P.PyConfig_SetBytesString(&config, &config.prefix, cfg->home),
                                prefixes_ok, err, errlen)
              || npc_config_status(P.PyConfig_SetBytesString(&config, &config.exec_prefix,
                                                             cfg->home), prefixes_ok, err, errlen)
              || npc_config_status(P.PyConfig_SetBytesString(&config, &config.base_prefix,
                                                             cfg->home), prefixes_ok, err, errlen)
              || npc_config_status(P.PyConfig_SetBytesString(&config, &config.base_exec_prefix,
                                                             cfg->home), prefixes_ok, err, errlen);
    config.module_search_paths_set = 1;
    for (int i = 0; !bad && i < cfg->npaths; i++) {
        wchar_t *w = P.Py_DecodeLocale(cfg->paths[i], NULL);
        if (w == NULL) {
            snprintf(err, errlen, "cannot decode the path %s", cfg->paths[i]);
            bad = 1;
            break;
        }
        bad = npc_config_status(P.PyWideStringList_Append(&config.module_search_paths, w),
                                "PyConfig module_search_paths", err, errlen);
        P.PyMem_RawFree(w);
    }
    if (!bad)
        bad = npc_config_status(P.Py_InitializeFromConfig(&config), "Py_InitializeFromConfig",
                                err, errlen);
    P.PyConfig_Clear(&config);
    if (bad)
        return -1;
    (void)P.PyEval_SaveThread(); /* release the GIL; every call takes it with PyGILState */
    return 0;
}

/* Join the interpreter already in the process, or load and start one. GIL not held. */
static int npc_interpreter(const npc_config *cfg, int *embedded, char *err, size_t errlen)
{
    *embedded = 0;
    void *existing = dlsym(RTLD_DEFAULT, "Py_GetVersion");
    if (existing != NULL) {
        char running[32];
        npc_minor(((const char *(*)(void))existing)(), running, sizeof running);
        if (strcmp(running, cfg->python) != 0) {
            snprintf(err, errlen, "this FMU was built for Python %s but the host process "
                     "already runs Python %s (%s); use it in a host with Python %s, or "
                     "rebuild the FMU with Python %s", cfg->python, running,
                     ((const char *(*)(void))existing)(), cfg->python, running);
            return -1;
        }
        if (!P.loaded && npc_resolve(RTLD_DEFAULT, err, errlen))
            return -1;
        if (P.Py_IsInitialized())
            return 0; /* a Python host, or another taylor-npc FMU started it */
        *embedded = 1; /* libpython is in the process but nobody started it */
        return npc_start_interpreter(cfg, err, errlen);
    }
    /* The same libpython (by soname) already loaded with RTLD_LOCAL by someone else:
     * use that copy (promoted to the global scope), never a second interpreter. */
    const char *soname = strrchr(cfg->libpython, '/');
    soname = soname ? soname + 1 : cfg->libpython;
    void *lib = dlopen(soname, RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE | RTLD_NOLOAD);
    if (lib == NULL)
        lib = dlopen(cfg->libpython, RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE);
    if (lib == NULL) {
        const char *why = dlerror();
        snprintf(err, errlen, "cannot load the Python %s library %s (%s). %s", cfg->python,
                 cfg->libpython, why ? why : "unknown error",
                 cfg->hint[0] ? cfg->hint : "The FMU is incomplete: extract it again.");
        return -1;
    }
    if (npc_resolve(lib, err, errlen))
        return -1;
    /* Libraries the bundled extension modules need beyond glibc (libffi for _ctypes,
     * ...): the FMU's copy, unless one of that soname is loaded already; a later
     * dlopen of the extension module then finds it by soname. */
    for (int i = 0; i < cfg->npreload; i++) {
        const char *name = strrchr(cfg->preload[i], '/');
        name = name ? name + 1 : cfg->preload[i];
        if (dlopen(name, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD) == NULL &&
            dlopen(cfg->preload[i], RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE) == NULL) {
            const char *why = dlerror();
            snprintf(err, errlen, "cannot load %s (%s). %s", cfg->preload[i],
                     why ? why : "unknown error",
                     cfg->hint[0] ? cfg->hint : "Extract the whole FMU again.");
            return -1;
        }
    }
    *embedded = 1;
    if (P.Py_IsInitialized())
        return 0;
    return npc_start_interpreter(cfg, err, errlen);
}

/* ------------------------------------------------------------------- utilities */
static char *npc_strdup(const char *s)
{
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d)
        memcpy(d, s, n);
    return d;
}

static int npc_hex(char ch)
{
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* File system path from a file URI (file:///p, file:/p, file://localhost/p), decoded. */
static int npc_uri_to_path(const char *uri, char *out, size_t n)
{
    const char *p = uri;
    if (strncmp(p, "file://localhost/", 17) == 0)
        p += 16;
    else if (strncmp(p, "file:///", 8) == 0)
        p += 7;
    else if (strncmp(p, "file:/", 6) == 0)
        p += 5;
    else if (p[0] != '/')
        return -1;
    size_t j = 0;
    for (; *p && j + 1 < n; p++) {
        if (*p == '%' && npc_hex(p[1]) >= 0 && npc_hex(p[2]) >= 0) {
            out[j++] = (char)(npc_hex(p[1]) * 16 + npc_hex(p[2]));
            p += 2;
        } else {
            out[j++] = *p;
        }
    }
    while (j > 1 && out[j - 1] == '/')
        j--;
    out[j] = '\0';
    return 0;
}

static char *npc_read_file(const char *path, char *err, size_t errlen)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        snprintf(err, errlen, "cannot read %s (%s): the FMU's resources are missing or "
                 "unreadable; extract the whole FMU again, readable by this user", path,
                 strerror(errno));
        return NULL;
    }
    fseek(f, 0, SEEK_END);
    long size = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *text = size >= 0 ? malloc((size_t)size + 1) : NULL;
    if (text == NULL || fread(text, 1, (size_t)size, f) != (size_t)size) {
        snprintf(err, errlen, "cannot read %s", path);
        free(text);
        fclose(f);
        return NULL;
    }
    text[size] = '\0';
    fclose(f);
    return text;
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

static PyObject *npc_method(npc_instance *c, const char *name)
{
    PyObject *m = P.PyObject_GetAttrString(c->slave, name);
    if (m == NULL && P.PyErr_Occurred())
        P.PyErr_Clear();
    return m;
}

/* Cache the slave's bound methods; GIL held. */
static int npc_bind(npc_instance *c)
{
    c->log_queue = P.PyObject_GetAttrString(c->slave, "log_queue");
    c->m_get_real = npc_method(c, "get_real");
    c->m_set_real = npc_method(c, "set_real");
    c->m_get_boolean = npc_method(c, "get_boolean");
    c->m_set_boolean = npc_method(c, "set_boolean");
    c->m_get_integer = npc_method(c, "get_integer");
    c->m_set_integer = npc_method(c, "set_integer");
    c->m_get_string = npc_method(c, "get_string");
    c->m_set_string = npc_method(c, "set_string");
    c->m_do_step = npc_method(c, "do_step");
    if (P.PyErr_Occurred())
        P.PyErr_Clear();
    return c->log_queue && c->m_get_real && c->m_set_real && c->m_do_step;
}

static void npc_release(npc_instance *c)
{
    PyObject **refs[] = {&c->m_get_real, &c->m_set_real, &c->m_get_boolean, &c->m_set_boolean,
                         &c->m_get_integer, &c->m_set_integer, &c->m_get_string,
                         &c->m_set_string, &c->m_do_step, &c->log_queue, &c->strings,
                         &c->slave, &c->make, &c->make_args};
    for (size_t i = 0; i < sizeof refs / sizeof refs[0]; i++) {
        if (*refs[i] != NULL) {
            P.Py_DecRef(*refs[i]);
            *refs[i] = NULL;
        }
    }
}

/* ------------------------------------------------------------- FMI: instances */
FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                          fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char err[4096];
    npc_instance tmp; /* for messages before the instance exists */
    memset(&tmp, 0, sizeof tmp);
    tmp.magic = NPC_MAGIC_LIVE;
    tmp.name = (char *)(instanceName ? instanceName : "taylor-npc FMU");
    if (functions != NULL) {
        tmp.logger = functions->logger;
        tmp.env = functions->componentEnvironment;
    }
#define FAIL(...)                                                                 \
    do {                                                                          \
        npc_log(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: " __VA_ARGS__); \
        return NULL;                                                              \
    } while (0)
    if (instanceName == NULL || instanceName[0] == '\0')
        FAIL("instanceName is empty");
    if (fmuType != fmi2CoSimulation)
        FAIL("this FMU supports co-simulation only (fmuType %d requested)", (int)fmuType);
    if (fmuResourceLocation == NULL)
        FAIL("fmuResourceLocation is NULL: pass the file URI of the extracted FMU's "
             "resources folder");
    char resources[NPC_PATH_MAX];
    if (npc_uri_to_path(fmuResourceLocation, resources, sizeof resources))
        FAIL("fmuResourceLocation %s is not a file URI", fmuResourceLocation);
    char guid[128];
    npc_model_guid(resources, guid, sizeof guid);
    if (guid[0] && (fmuGUID == NULL || strcmp(guid, fmuGUID) != 0))
        FAIL("GUID %s does not match the FMU's modelDescription.xml (%s)",
             fmuGUID ? fmuGUID : "(NULL)", guid);
    npc_config cfg;
    if (npc_read_config(resources, &cfg, err, sizeof err))
        FAIL("%s", err);
    for (int i = 0; i < cfg.npaths; i++)
        if (access(cfg.paths[i], R_OK) != 0)
            FAIL("the FMU's Python module folder %s is missing or unreadable (%s). %s",
                 cfg.paths[i], strerror(errno),
                 cfg.hint[0] ? cfg.hint : "Extract the whole FMU again.");
    int embedded = 0;
    if (npc_interpreter(&cfg, &embedded, err, sizeof err))
        FAIL("%s", err);
    char boot_file[NPC_PATH_MAX];
    snprintf(boot_file, sizeof boot_file, "%s/npc_fmu/boot.py", resources);
    char *boot = npc_read_file(boot_file, err, sizeof err);
    if (boot == NULL)
        FAIL("%s", err);

    npc_instance *c = calloc(1, sizeof *c);
    if (c == NULL) {
        free(boot);
        FAIL("out of memory");
    }
    c->magic = NPC_MAGIC_LIVE;
    c->state = ST_INSTANTIATED;
    c->name = npc_strdup(instanceName);
    c->resources = npc_strdup(resources);
    c->logger = tmp.logger;
    c->env = tmp.env;
    c->logging_on = loggingOn ? 1 : 0;

    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *globals = P.PyDict_New();
    PyObject *result = NULL, *make = NULL, *args = NULL;
    int ok = 0;
    if (globals && P.PyDict_SetItemString(globals, "__builtins__", P.PyEval_GetBuiltins()) == 0) {
        result = P.PyRun_StringFlags(boot, Py_file_input, globals, globals, NULL);
        make = result ? P.PyDict_GetItemString(globals, "make_slave") : NULL; /* borrowed */
    }
    if (make != NULL) {
        args = P.PyTuple_New(5);
        P.PyTuple_SetItem(args, 0, P.PyUnicode_FromString(instanceName));
        P.PyTuple_SetItem(args, 1, P.PyUnicode_FromString(resources));
        P.PyTuple_SetItem(args, 2, P.PyBool_FromLong(visible));
        P.PyTuple_SetItem(args, 3, P.PyBool_FromLong(embedded));
        P.PyTuple_SetItem(args, 4, P.PyUnicode_FromString(P.Py_GetVersion()));
        c->slave = P.PyObject_CallObject(make, args);
    }
    if (c->slave != NULL) {
        ok = npc_bind(c);
        P.Py_IncRef(make);
        c->make = make;
        c->make_args = args;
        args = NULL;
        if (!ok)
            npc_log(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: the slave object "
                    "lacks the Fmi2Slave interface (log_queue, get_real, set_real, do_step)");
        else
            npc_drain_log(c);
    } else {
        npc_python_error(&tmp, "fmi2Instantiate");
    }
    if (args) P.Py_DecRef(args);
    if (result) P.Py_DecRef(result);
    if (globals) P.Py_DecRef(globals);
    if (!ok)
        npc_release(c);
    P.PyGILState_Release(gil);
    free(boot);
    if (!ok) {
        free(c->name);
        free(c->resources);
        free(c);
        return NULL;
    }
    return c;
#undef FAIL
}

FMI2_Export void fmi2FreeInstance(fmi2Component comp)
{
    npc_instance *c = (npc_instance *)comp;
    if (c == NULL)
        return;
    if (c->magic == NPC_MAGIC_FREED) {
        fprintf(stderr, "%s: fmi2FreeInstance called twice: ignored\n",
                c->name ? c->name : "taylor-npc FMU");
        return;
    }
    if (c->magic != NPC_MAGIC_LIVE)
        return;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    npc_release(c);
    if (P.PyErr_Occurred())
        P.PyErr_Clear();
    P.PyGILState_Release(gil);
    c->magic = NPC_MAGIC_FREED;
    c->logger = NULL; /* the host's environment may be gone from now on */
    free(c->resources);
    c->resources = NULL;
}

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn,
                                           size_t nCategories, const fmi2String categories[])
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    (void)nCategories;
    (void)categories;
    if (!npc_enter(c, "fmi2SetDebugLogging", M_ANY_BUT_FATAL, &st))
        return st;
    c->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* Call a slave method without arguments' conversion helpers; GIL held by the caller.
 * Returns the result (new reference) or NULL with the error logged into *status. */
static PyObject *npc_call(npc_instance *c, PyObject *callable, PyObject *args,
                          const char *what, fmi2Status *status)
{
    PyObject *r = P.PyObject_CallObject(callable, args);
    if (r == NULL)
        *status = npc_python_error(c, what);
    fmi2Status logged = npc_drain_log(c);
    if (logged > *status && *status != fmi2Fatal)
        *status = logged == fmi2Fatal ? fmi2Error : logged;
    return r;
}

static fmi2Status npc_call_method(npc_instance *c, const char *method, PyObject *args,
                                  const char *what)
{
    fmi2Status st = fmi2OK;
    PyObject *m = P.PyObject_GetAttrString(c->slave, method);
    if (m == NULL) {
        st = npc_python_error(c, what);
        return st;
    }
    PyObject *r = npc_call(c, m, args, what, &st);
    if (r) P.Py_DecRef(r);
    P.Py_DecRef(m);
    return st;
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                                           fmi2Real tolerance, fmi2Real startTime,
                                           fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2SetupExperiment", B(ST_INSTANTIATED), &st))
        return st;
    if (!isfinite(startTime)) {
        npc_log(c, fmi2Error, "logStatusError", "fmi2SetupExperiment: startTime %g is not "
                "finite", startTime);
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        npc_log(c, fmi2Error, "logStatusError", "fmi2SetupExperiment: stopTime %g is before "
                "startTime %g", stopTime, startTime);
        return fmi2Error;
    }
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *args = P.PyTuple_New(3);
    P.PyTuple_SetItem(args, 0, P.PyFloat_FromDouble(startTime));
    if (stopTimeDefined)
        P.PyTuple_SetItem(args, 1, P.PyFloat_FromDouble(stopTime));
    else {
        P.Py_IncRef(P.None);
        P.PyTuple_SetItem(args, 1, P.None);
    }
    if (toleranceDefined)
        P.PyTuple_SetItem(args, 2, P.PyFloat_FromDouble(tolerance));
    else {
        P.Py_IncRef(P.None);
        P.PyTuple_SetItem(args, 2, P.None);
    }
    st = npc_call_method(c, "setup_experiment", args, "fmi2SetupExperiment");
    P.Py_DecRef(args);
    P.PyGILState_Release(gil);
    if (st <= fmi2Warning) {
        c->start_time = startTime;
        c->time = startTime;
    }
    return st;
}

static fmi2Status npc_simple(npc_instance *c, const char *call, unsigned allowed,
                             const char *method, npc_state next)
{
    fmi2Status st;
    if (!npc_enter(c, call, allowed, &st))
        return st;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *args = P.PyTuple_New(0);
    st = npc_call_method(c, method, args, call);
    P.Py_DecRef(args);
    P.PyGILState_Release(gil);
    if (st <= fmi2Warning)
        c->state = next;
    return st;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    return npc_simple((npc_instance *)comp, "fmi2EnterInitializationMode", B(ST_INSTANTIATED),
                      "enter_initialization_mode", ST_INIT_MODE);
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    return npc_simple((npc_instance *)comp, "fmi2ExitInitializationMode", B(ST_INIT_MODE),
                      "exit_initialization_mode", ST_STEP_COMPLETE);
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component comp)
{
    return npc_simple((npc_instance *)comp, "fmi2Terminate",
                      B(ST_STEP_COMPLETE) | B(ST_STEP_FAILED), "terminate", ST_TERMINATED);
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component comp)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2Reset", M_ANY_BUT_FATAL, &st))
        return st;
    /* A new slave from the same code, as fmi2Instantiate made it; the old one is kept
     * if that fails. */
    st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *fresh = P.PyObject_CallObject(c->make, c->make_args);
    if (fresh == NULL) {
        st = npc_python_error(c, "fmi2Reset");
    } else {
        npc_drain_log(c);
        PyObject *make = c->make, *make_args = c->make_args;
        c->make = c->make_args = NULL;
        npc_release(c);
        c->slave = fresh;
        c->make = make;
        c->make_args = make_args;
        if (!npc_bind(c)) {
            npc_log(c, fmi2Fatal, "logStatusFatal", "fmi2Reset: the new slave lacks the "
                    "Fmi2Slave interface");
            c->state = ST_FATAL;
            st = fmi2Fatal;
        } else {
            npc_drain_log(c);
        }
    }
    P.PyGILState_Release(gil);
    if (st <= fmi2Warning) {
        c->state = ST_INSTANTIATED;
        c->time = c->start_time = 0.0;
    }
    return st;
}

/* -------------------------------------------------------------- FMI: variables */
typedef enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING } npc_type;

static PyObject *npc_vr_list(const fmi2ValueReference vr[], size_t nvr)
{
    PyObject *list = P.PyList_New((Py_ssize_t)nvr);
    for (size_t i = 0; list && i < nvr; i++)
        P.PyList_SetItem(list, (Py_ssize_t)i, P.PyLong_FromUnsignedLong(vr[i]));
    return list;
}

static fmi2Status npc_get(npc_instance *c, const char *call, npc_type type,
                          const fmi2ValueReference vr[], size_t nvr, void *values)
{
    fmi2Status st;
    if (!npc_enter(c, call, M_GET, &st))
        return st;
    if (nvr == 0)
        return fmi2OK;
    if (vr == NULL || values == NULL) {
        npc_log(c, fmi2Error, "logStatusError", "%s: vr or value is NULL", call);
        return fmi2Error;
    }
    PyObject *method = type == T_REAL ? c->m_get_real : type == T_INTEGER ? c->m_get_integer
                       : type == T_BOOLEAN ? c->m_get_boolean : c->m_get_string;
    st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *args = P.PyTuple_New(1);
    P.PyTuple_SetItem(args, 0, npc_vr_list(vr, nvr));
    PyObject *r = method ? npc_call(c, method, args, call, &st) : NULL;
    if (r != NULL && st <= fmi2Warning) {
        if (P.PyList_Size(r) != (Py_ssize_t)nvr) {
            if (P.PyErr_Occurred())
                P.PyErr_Clear();
            npc_log(c, fmi2Error, "logStatusError", "%s: the slave returned %zd values for "
                    "%zu value references", call, P.PyList_Size(r), nvr);
            st = fmi2Error;
        } else {
            if (type == T_STRING) {
                if (c->strings) P.Py_DecRef(c->strings);
                P.Py_IncRef(r);
                c->strings = r;
            }
            for (size_t i = 0; i < nvr; i++) {
                PyObject *item = P.PyList_GetItem(r, (Py_ssize_t)i);
                switch (type) {
                case T_REAL: ((fmi2Real *)values)[i] = P.PyFloat_AsDouble(item); break;
                case T_INTEGER: ((fmi2Integer *)values)[i] = (fmi2Integer)P.PyLong_AsLong(item); break;
                case T_BOOLEAN: ((fmi2Boolean *)values)[i] = P.PyObject_IsTrue(item) == 1; break;
                case T_STRING: ((fmi2String *)values)[i] = P.PyUnicode_AsUTF8(item); break;
                }
            }
            if (P.PyErr_Occurred())
                st = npc_python_error(c, call);
        }
    }
    if (r) P.Py_DecRef(r);
    P.Py_DecRef(args);
    P.PyGILState_Release(gil);
    return st;
}

static fmi2Status npc_set(npc_instance *c, const char *call, npc_type type,
                          const fmi2ValueReference vr[], size_t nvr, const void *values)
{
    fmi2Status st;
    if (!npc_enter(c, call, M_SET, &st))
        return st;
    if (nvr == 0)
        return fmi2OK;
    if (vr == NULL || values == NULL) {
        npc_log(c, fmi2Error, "logStatusError", "%s: vr or value is NULL", call);
        return fmi2Error;
    }
    PyObject *method = type == T_REAL ? c->m_set_real : type == T_INTEGER ? c->m_set_integer
                       : type == T_BOOLEAN ? c->m_set_boolean : c->m_set_string;
    st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *list = P.PyList_New((Py_ssize_t)nvr);
    for (size_t i = 0; list && i < nvr; i++) {
        PyObject *v = NULL;
        switch (type) {
        case T_REAL: v = P.PyFloat_FromDouble(((const fmi2Real *)values)[i]); break;
        case T_INTEGER: v = P.PyLong_FromLong(((const fmi2Integer *)values)[i]); break;
        case T_BOOLEAN: v = P.PyBool_FromLong(((const fmi2Boolean *)values)[i]); break;
        case T_STRING: {
            const char *s = ((const fmi2String *)values)[i];
            v = P.PyUnicode_FromString(s ? s : "");
            break;
        }
        }
        P.PyList_SetItem(list, (Py_ssize_t)i, v);
    }
    PyObject *args = P.PyTuple_New(2);
    P.PyTuple_SetItem(args, 0, npc_vr_list(vr, nvr));
    P.PyTuple_SetItem(args, 1, list);
    PyObject *r = method ? npc_call(c, method, args, call, &st) : NULL;
    if (r) P.Py_DecRef(r);
    P.Py_DecRef(args);
    P.PyGILState_Release(gil);
    return st;
}

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   fmi2Real value[])
{ return npc_get((npc_instance *)c, "fmi2GetReal", T_REAL, vr, nvr, value); }
FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Integer value[])
{ return npc_get((npc_instance *)c, "fmi2GetInteger", T_INTEGER, vr, nvr, value); }
FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Boolean value[])
{ return npc_get((npc_instance *)c, "fmi2GetBoolean", T_BOOLEAN, vr, nvr, value); }
FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     fmi2String value[])
{ return npc_get((npc_instance *)c, "fmi2GetString", T_STRING, vr, nvr, (void *)value); }
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[])
{ return npc_set((npc_instance *)c, "fmi2SetReal", T_REAL, vr, nvr, value); }
FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[])
{ return npc_set((npc_instance *)c, "fmi2SetInteger", T_INTEGER, vr, nvr, value); }
FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Boolean value[])
{ return npc_set((npc_instance *)c, "fmi2SetBoolean", T_BOOLEAN, vr, nvr, value); }
FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2String value[])
{ return npc_set((npc_instance *)c, "fmi2SetString", T_STRING, vr, nvr, (const void *)value); }

/* ------------------------------------------------------------- FMI: FMU state */
static npc_fmu_state *npc_valid_state(npc_instance *c, const char *call, fmi2FMUstate s)
{
    npc_fmu_state *state = (npc_fmu_state *)s;
    if (state == NULL || state->magic != NPC_STATE_MAGIC) {
        npc_log(c, fmi2Error, "logStatusError", "%s: FMUstate is not a state of this FMU", call);
        return NULL;
    }
    return state;
}

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2GetFMUstate", M_STATE_IO, &st))
        return st;
    if (FMUstate == NULL) {
        npc_log(c, fmi2Error, "logStatusError", "fmi2GetFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *m = P.PyObject_GetAttrString(c->slave, "_get_fmu_state");
    PyObject *args = P.PyTuple_New(0);
    PyObject *r = m ? npc_call(c, m, args, "fmi2GetFMUstate", &st) : NULL;
    if (m == NULL)
        st = npc_python_error(c, "fmi2GetFMUstate");
    if (r != NULL && st <= fmi2Warning) {
        npc_fmu_state *state = *FMUstate ? npc_valid_state(c, "fmi2GetFMUstate", *FMUstate) : NULL;
        if (*FMUstate != NULL && state == NULL) {
            st = fmi2Error;
        } else {
            if (state == NULL)
                state = calloc(1, sizeof *state);
            if (state == NULL) {
                st = fmi2Error;
            } else {
                if (state->state) P.Py_DecRef(state->state);
                state->magic = NPC_STATE_MAGIC;
                state->state = r;
                r = NULL;
                state->time = c->time;
                state->start_time = c->start_time;
                state->fmi_state = c->state;
                *FMUstate = state;
            }
        }
    }
    if (r) P.Py_DecRef(r);
    if (m) P.Py_DecRef(m);
    P.Py_DecRef(args);
    P.PyGILState_Release(gil);
    return st;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2SetFMUstate", M_STATE_IO, &st))
        return st;
    npc_fmu_state *state = npc_valid_state(c, "fmi2SetFMUstate", FMUstate);
    if (state == NULL)
        return fmi2Error;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *args = P.PyTuple_New(1);
    P.Py_IncRef(state->state);
    P.PyTuple_SetItem(args, 0, state->state);
    st = npc_call_method(c, "_set_fmu_state", args, "fmi2SetFMUstate");
    P.Py_DecRef(args);
    P.PyGILState_Release(gil);
    if (st <= fmi2Warning) {
        c->time = state->time;
        c->start_time = state->start_time;
        c->state = state->fmi_state;
    }
    return st;
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2FreeFMUstate", M_STATE_IO, &st))
        return st;
    if (FMUstate == NULL || *FMUstate == NULL)
        return fmi2OK;
    npc_fmu_state *state = npc_valid_state(c, "fmi2FreeFMUstate", *FMUstate);
    if (state == NULL)
        return fmi2Error;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    if (state->state) P.Py_DecRef(state->state);
    P.PyGILState_Release(gil);
    state->magic = 0;
    free(state);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Serialized: "NPCS" | u32 format | f64 time | f64 start | u32 state | json bytes. */
#define NPC_SER_HEADER (4 + 4 + 8 + 8 + 4)

static PyObject *npc_state_bytes(npc_instance *c, npc_fmu_state *state, fmi2Status *st,
                                 const char *call)
{
    PyObject *m = P.PyObject_GetAttrString(c->slave, "_fmu_state_to_bytes");
    if (m == NULL) {
        *st = npc_python_error(c, call);
        return NULL;
    }
    PyObject *args = P.PyTuple_New(1);
    P.Py_IncRef(state->state);
    P.PyTuple_SetItem(args, 0, state->state);
    PyObject *r = npc_call(c, m, args, call, st);
    P.Py_DecRef(args);
    P.Py_DecRef(m);
    return r;
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate,
                                                  size_t *size)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2SerializedFMUstateSize", M_STATE_IO, &st))
        return st;
    npc_fmu_state *state = npc_valid_state(c, "fmi2SerializedFMUstateSize", FMUstate);
    if (state == NULL || size == NULL)
        return fmi2Error;
    st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *b = npc_state_bytes(c, state, &st, "fmi2SerializedFMUstateSize");
    char *data;
    Py_ssize_t n;
    if (b && P.PyBytes_AsStringAndSize(b, &data, &n) == 0)
        *size = NPC_SER_HEADER + (size_t)n;
    else if (b)
        st = npc_python_error(c, "fmi2SerializedFMUstateSize");
    if (b) P.Py_DecRef(b);
    P.PyGILState_Release(gil);
    return st;
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate,
                                             fmi2Byte serializedState[], size_t size)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2SerializeFMUstate", M_STATE_IO, &st))
        return st;
    npc_fmu_state *state = npc_valid_state(c, "fmi2SerializeFMUstate", FMUstate);
    if (state == NULL || serializedState == NULL)
        return fmi2Error;
    st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *b = npc_state_bytes(c, state, &st, "fmi2SerializeFMUstate");
    char *data;
    Py_ssize_t n;
    if (b && P.PyBytes_AsStringAndSize(b, &data, &n) == 0) {
        if (size < NPC_SER_HEADER + (size_t)n) {
            npc_log(c, fmi2Error, "logStatusError", "fmi2SerializeFMUstate: buffer of %zu "
                    "bytes, %zu needed", size, NPC_SER_HEADER + (size_t)n);
            st = fmi2Error;
        } else {
            uint32_t magic = NPC_STATE_MAGIC, format = 1, fs = (uint32_t)state->fmi_state;
            char *p = serializedState;
            memcpy(p, &magic, 4);
            memcpy(p + 4, &format, 4);
            memcpy(p + 8, &state->time, 8);
            memcpy(p + 16, &state->start_time, 8);
            memcpy(p + 24, &fs, 4);
            memcpy(p + NPC_SER_HEADER, data, (size_t)n);
        }
    } else if (b) {
        st = npc_python_error(c, "fmi2SerializeFMUstate");
    }
    if (b) P.Py_DecRef(b);
    P.PyGILState_Release(gil);
    return st;
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[],
                                               size_t size, fmi2FMUstate *FMUstate)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2DeSerializeFMUstate", M_STATE_IO, &st))
        return st;
    uint32_t magic = 0, format = 0, fs = 0;
    if (serializedState != NULL && size >= NPC_SER_HEADER) {
        memcpy(&magic, serializedState, 4);
        memcpy(&format, serializedState + 4, 4);
        memcpy(&fs, serializedState + 24, 4);
    }
    if (FMUstate == NULL || magic != NPC_STATE_MAGIC || format != 1 || fs > ST_ERROR) {
        npc_log(c, fmi2Error, "logStatusError", "fmi2DeSerializeFMUstate: the %zu bytes are "
                "not a state serialized by this FMU", size);
        return fmi2Error;
    }
    st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *m = P.PyObject_GetAttrString(c->slave, "_fmu_state_from_bytes");
    PyObject *args = P.PyTuple_New(1);
    P.PyTuple_SetItem(args, 0, P.PyBytes_FromStringAndSize(serializedState + NPC_SER_HEADER,
                                                           (Py_ssize_t)(size - NPC_SER_HEADER)));
    PyObject *r = m ? npc_call(c, m, args, "fmi2DeSerializeFMUstate", &st) : NULL;
    if (m == NULL)
        st = npc_python_error(c, "fmi2DeSerializeFMUstate");
    if (r != NULL && st <= fmi2Warning) {
        npc_fmu_state *state = calloc(1, sizeof *state);
        if (state == NULL) {
            P.Py_DecRef(r);
            st = fmi2Error;
        } else {
            state->magic = NPC_STATE_MAGIC;
            state->state = r;
            memcpy(&state->time, serializedState + 8, 8);
            memcpy(&state->start_time, serializedState + 16, 8);
            state->fmi_state = (npc_state)fs;
            *FMUstate = state;
        }
    } else if (r) {
        P.Py_DecRef(r);
    }
    if (m) P.Py_DecRef(m);
    P.Py_DecRef(args);
    P.PyGILState_Release(gil);
    return st;
}

/* ---------------------------------------------------------- FMI: co-simulation */
FMI2_Export fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize,
                                  fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!npc_enter(c, "fmi2DoStep", B(ST_STEP_COMPLETE), &st))
        return st;
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize)) {
        npc_log(c, fmi2Error, "logStatusError", "fmi2DoStep: communicationStepSize %g must "
                "be finite and > 0", communicationStepSize);
        return fmi2Error;
    }
    /* The master's clock must be the FMU's: t_FMU is where the last step ended. The
     * tolerance absorbs a master's t += h rounding, never a real jump in time. */
    double tol = 1e-9 * fmax(fabs(c->time), communicationStepSize);
    if (!(fabs(currentCommunicationPoint - c->time) <= tol)) {
        npc_log(c, fmi2Error, "logStatusError", "fmi2DoStep: currentCommunicationPoint %.17g "
                "is not the FMU's current time %.17g (the FMU cannot step from another "
                "time; restore an FMU state to go back)", currentCommunicationPoint, c->time);
        return fmi2Error;
    }
    st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *args = P.PyTuple_New(2);
    P.PyTuple_SetItem(args, 0, P.PyFloat_FromDouble(currentCommunicationPoint));
    P.PyTuple_SetItem(args, 1, P.PyFloat_FromDouble(communicationStepSize));
    PyObject *r = npc_call(c, c->m_do_step, args, "fmi2DoStep", &st);
    int done = 0;
    if (r != NULL) {
        done = P.PyObject_IsTrue(r) == 1;
        P.Py_DecRef(r);
    }
    P.Py_DecRef(args);
    P.PyGILState_Release(gil);
    if (c->state == ST_FATAL)
        return fmi2Fatal;
    if (r != NULL && !done && st <= fmi2Warning)
        st = fmi2Discard; /* pythonfmu: do_step returned False */
    if (st <= fmi2Warning) {
        c->time = currentCommunicationPoint + communicationStepSize;
    } else if (st == fmi2Discard) {
        c->state = ST_STEP_FAILED;
    }
    return st;
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component comp)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2CancelStep", 0u, &st)) /* doStep never returns fmi2Pending */
        return st;
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp,
                                                   const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[],
                                                   const fmi2Real value[])
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!npc_enter(c, "fmi2SetRealInputDerivatives", M_SET, &st))
        return st;
    npc_log(c, fmi2Error, "logStatusError", "fmi2SetRealInputDerivatives: this FMU cannot "
            "interpolate inputs (canInterpolateInputs=false)");
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp,
                                                    const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[])
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    (void)vr; (void)nvr; (void)order; (void)value;
    if (!npc_enter(c, "fmi2GetRealOutputDerivatives", M_GET, &st))
        return st;
    npc_log(c, fmi2Error, "logStatusError", "fmi2GetRealOutputDerivatives: this FMU provides "
            "no output derivatives (maxOutputDerivativeOrder=0)");
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp,
                                                    const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown,
                                                    const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[],
                                                    fmi2Real dvUnknown[])
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    if (!npc_enter(c, "fmi2GetDirectionalDerivative", M_GET, &st))
        return st;
    npc_log(c, fmi2Error, "logStatusError", "fmi2GetDirectionalDerivative: not provided "
            "(providesDirectionalDerivative=false)");
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s,
                                     fmi2Status *value)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2GetStatus", M_STATUS, &st))
        return st;
    if (s == fmi2DoStepStatus && value != NULL) {
        *value = c->state == ST_STEP_FAILED ? fmi2Discard : fmi2OK;
        return fmi2OK;
    }
    npc_log(c, fmi2Error, "logStatusError", "fmi2GetStatus: status kind %d is not provided",
            (int)s);
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s,
                                         fmi2Real *value)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2GetRealStatus", M_STATUS, &st))
        return st;
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = c->time;
        return fmi2OK;
    }
    npc_log(c, fmi2Error, "logStatusError", "fmi2GetRealStatus: status kind %d is not "
            "provided", (int)s);
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s,
                                            fmi2Integer *value)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    (void)value;
    if (!npc_enter(c, "fmi2GetIntegerStatus", M_STATUS, &st))
        return st;
    npc_log(c, fmi2Error, "logStatusError", "fmi2GetIntegerStatus: status kind %d is not "
            "provided", (int)s);
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s,
                                            fmi2Boolean *value)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    if (!npc_enter(c, "fmi2GetBooleanStatus", M_STATUS, &st))
        return st;
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False; /* the FMU never asks the master to stop */
        return fmi2OK;
    }
    npc_log(c, fmi2Error, "logStatusError", "fmi2GetBooleanStatus: status kind %d is not "
            "provided", (int)s);
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s,
                                           fmi2String *value)
{
    npc_instance *c = (npc_instance *)comp;
    fmi2Status st;
    (void)value;
    if (!npc_enter(c, "fmi2GetStringStatus", M_STATUS, &st))
        return st;
    npc_log(c, fmi2Error, "logStatusError", "fmi2GetStringStatus: status kind %d is not "
            "provided", (int)s);
    return fmi2Error;
}
