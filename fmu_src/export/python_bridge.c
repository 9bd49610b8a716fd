/* The Python FMUs' model implementation (native/src/npc_model.h): a bridge to pythonfmu.
 *
 * One binary for every taylor-npc pythonfmu FMU, linked with the FMI 2.0 glue
 * (native/src/fmi2.c, the native twins' too), which enforces every FMI rule. What is
 * here is only what is Python's: it reads the FMU's declaration
 * (resources/npc_fmu/declaration.cfg, the variable table the glue checks against, and
 * the GUID of modelDescription.xml) and its runtime description
 * (resources/npc_fmu/runtime.cfg, both written by taylor_npc.fmi.runtime), starts or
 * joins a CPython interpreter, runs resources/npc_fmu/boot.py to import the FMU's Python
 * code and create the Fmi2Slave, and forwards every call to that object.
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
 *  - Python's errors as FMI statuses. An exception escaping the slave is fmi2Error with
 *    its message ("Type: message" unless it is the adapters' NpcFmuError or the core's
 *    ParameterError, whose messages name the variable); SystemExit and KeyboardInterrupt
 *    are fmi2Fatal. The slave's log queue is forwarded to the host's logger.
 *  - Clean exit. The interpreter is never finalised: several FMUs and the host may share
 *    it, and finalising it from an exit handler or a library destructor runs Python and
 *    extension-module teardown code (casadi, OpenBLAS threads) after parts of the process
 *    are already gone. The process exits with its memory reclaimed by the OS; the
 *    libpython this library loaded is marked RTLD_NODELETE so no code it needs is
 *    unmapped while the process lives. npc_model_free releases the slave's objects.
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

#include "npc_model.h"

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

static int npc_resources_of(npc_host *host, const char *uri, char *resources, size_t n)
{
    if (uri == NULL) {
        npc_host_fail(host, "fmuResourceLocation is NULL: pass the file URI of the extracted "
                      "FMU's resources folder");
        return -1;
    }
    if (npc_uri_to_path(uri, resources, n)) {
        npc_host_fail(host, "fmuResourceLocation %s is not a file URI", uri);
        return -1;
    }
    return 0;
}

/* One "variable=" line: vr type causality variability start hasMin min hasMax max
 * minExclusive integer name. */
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
    npc_host *host;
    PyObject *slave;
    PyObject *log_queue;
    PyObject *m_get[4], *m_set[4]; /* by type: get_real, get_boolean, get_integer, ... */
    PyObject *m_do_step;
    PyObject *strings; /* keeps the strings returned by fmi2GetString alive */
    PyObject *make, *make_args; /* boot.py's make_slave and its arguments, for fmi2Reset */
};

/* The pending Python exception as host->message (GIL held), cleared. fmi2Error for an
 * Exception, fmi2Fatal for a BaseException that is not one (SystemExit,
 * KeyboardInterrupt): the interpreter is then not in a state to go on. */
static fmi2Status npc_python_error(npc_host *host)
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
    int plain = tname == NULL || !strcmp(tname, "NpcFmuError") || !strcmp(tname, "ParameterError");
    npc_host_fail(host, "%s%s%s", plain ? "" : tname, plain ? "" : ": ",
                  text ? text : "(no message)");
    if (str) P.Py_DecRef(str);
    if (name) P.Py_DecRef(name);
    if (type) P.Py_DecRef(type);
    if (value) P.Py_DecRef(value);
    if (tb) P.Py_DecRef(tb);
    return ordinary ? fmi2Error : fmi2Fatal;
}

/* Forward the slave's log queue (pythonfmu LogMsg objects) to the host; GIL held. With
 * `keep_error`, the last error the slave logged becomes the call's failure (host->message,
 * logged once by the glue) instead of being forwarded. Returns the worst status logged
 * (fmi2Fatal counts as fmi2Error: the slave only said so). */
static fmi2Status npc_drain_log(npc_model *m, int keep_error)
{
    fmi2Status worst = fmi2OK;
    if (m->log_queue == NULL)
        return worst;
    Py_ssize_t n = P.PyList_Size(m->log_queue);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = P.PyList_GetItem(m->log_queue, i); /* borrowed */
        PyObject *st = P.PyObject_GetAttrString(item, "status");
        PyObject *cat = P.PyObject_GetAttrString(item, "category");
        PyObject *msg = P.PyObject_GetAttrString(item, "msg");
        long status = st ? P.PyLong_AsLong(st) : fmi2OK;
        const char *category = cat ? P.PyUnicode_AsUTF8(cat) : NULL;
        PyObject *msg_str = msg ? P.PyObject_Str(msg) : NULL;
        const char *text = msg_str ? P.PyUnicode_AsUTF8(msg_str) : NULL;
        if (P.PyErr_Occurred())
            P.PyErr_Clear();
        if (status < fmi2OK || status > fmi2Fatal)
            status = fmi2OK;
        if (status == fmi2Fatal)
            status = fmi2Error;
        if (keep_error && status >= fmi2Discard)
            npc_host_fail(m->host, "%s", text ? text : "");
        else
            m->host->log(m->host, (fmi2Status)status, category ? category : "logAll",
                         text ? text : "");
        if (status > (long)worst)
            worst = (fmi2Status)status;
        if (st) P.Py_DecRef(st);
        if (cat) P.Py_DecRef(cat);
        if (msg) P.Py_DecRef(msg);
        if (msg_str) P.Py_DecRef(msg_str);
    }
    if (n > 0)
        P.PyList_SetSlice(m->log_queue, 0, n, NULL);
    if (P.PyErr_Occurred())
        P.PyErr_Clear();
    return worst;
}

/* Call `callable(*args)` (GIL held; steals `args`). Returns the result (a new reference)
 * or NULL, and the call's status in *status. */
static PyObject *npc_call(npc_model *m, PyObject *callable, PyObject *args, fmi2Status *status)
{
    PyObject *r = args ? P.PyObject_CallObject(callable, args) : NULL;
    *status = r != NULL ? fmi2OK : npc_python_error(m->host);
    fmi2Status logged = npc_drain_log(m, r != NULL);
    if (r != NULL && logged > fmi2OK)
        *status = logged;
    if (args)
        P.Py_DecRef(args);
    return r;
}

static fmi2Status npc_call_method(npc_model *m, const char *method, PyObject *args)
{
    fmi2Status st;
    PyObject *callable = P.PyObject_GetAttrString(m->slave, method);
    if (callable == NULL) {
        if (args)
            P.Py_DecRef(args);
        return npc_python_error(m->host);
    }
    PyObject *r = npc_call(m, callable, args, &st);
    if (r) P.Py_DecRef(r);
    P.Py_DecRef(callable);
    return st;
}

static PyObject *npc_method(npc_model *m, const char *name)
{
    PyObject *method = P.PyObject_GetAttrString(m->slave, name);
    if (method == NULL && P.PyErr_Occurred())
        P.PyErr_Clear();
    return method;
}

/* Cache the slave's bound methods; GIL held. */
static int npc_bind(npc_model *m)
{
    static const char *const get[4] = {"get_real", "get_boolean", "get_integer", "get_string"};
    static const char *const set[4] = {"set_real", "set_boolean", "set_integer", "set_string"};
    m->log_queue = P.PyObject_GetAttrString(m->slave, "log_queue");
    for (int k = 0; k < 4; k++) {
        m->m_get[k] = npc_method(m, get[k]);
        m->m_set[k] = npc_method(m, set[k]);
    }
    m->m_do_step = npc_method(m, "do_step");
    if (P.PyErr_Occurred())
        P.PyErr_Clear();
    return m->log_queue && m->m_get[NPC_REAL] && m->m_set[NPC_REAL] && m->m_do_step;
}

static void npc_unbind(npc_model *m)
{
    PyObject **refs[] = {&m->m_get[0], &m->m_get[1], &m->m_get[2], &m->m_get[3],
                         &m->m_set[0], &m->m_set[1], &m->m_set[2], &m->m_set[3],
                         &m->m_do_step, &m->log_queue, &m->strings, &m->slave};
    for (size_t i = 0; i < sizeof refs / sizeof refs[0]; i++) {
        if (*refs[i] != NULL) {
            P.Py_DecRef(*refs[i]);
            *refs[i] = NULL;
        }
    }
}

npc_model *npc_model_instantiate(npc_host *host, const npc_declaration *decl,
                                 const char *instance_name, const char *resource_uri,
                                 int visible, int logging_on)
{
    char resources[NPC_PATH_MAX], err[4096];
    (void)decl;
    (void)logging_on; /* the glue filters what the slave logs */
    if (npc_resources_of(host, resource_uri, resources, sizeof resources))
        return NULL;
    npc_config cfg;
    if (npc_read_config(resources, &cfg, err, sizeof err)) {
        npc_host_fail(host, "%s", err);
        return NULL;
    }
    for (int i = 0; i < cfg.npaths; i++)
        if (access(cfg.paths[i], R_OK) != 0) {
            npc_host_fail(host, "the FMU's Python module folder %s is missing or unreadable "
                          "(%s). %s", cfg.paths[i], strerror(errno),
                          cfg.hint[0] ? cfg.hint : "Extract the whole FMU again.");
            return NULL;
        }
    int embedded = 0;
    if (npc_interpreter(&cfg, &embedded, err, sizeof err)) {
        npc_host_fail(host, "%s", err);
        return NULL;
    }
    char boot_file[NPC_PATH_MAX];
    snprintf(boot_file, sizeof boot_file, "%s/npc_fmu/boot.py", resources);
    char *boot = npc_read_file(boot_file, err, sizeof err);
    if (boot == NULL) {
        npc_host_fail(host, "%s", err);
        return NULL;
    }
    npc_model *m = calloc(1, sizeof *m);
    if (m == NULL) {
        free(boot);
        npc_host_fail(host, "out of memory");
        return NULL;
    }
    m->host = host;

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
        P.PyTuple_SetItem(args, 0, P.PyUnicode_FromString(instance_name));
        P.PyTuple_SetItem(args, 1, P.PyUnicode_FromString(resources));
        P.PyTuple_SetItem(args, 2, P.PyBool_FromLong(visible));
        P.PyTuple_SetItem(args, 3, P.PyBool_FromLong(embedded));
        P.PyTuple_SetItem(args, 4, P.PyUnicode_FromString(P.Py_GetVersion()));
        m->slave = P.PyObject_CallObject(make, args);
    }
    if (m->slave != NULL) {
        ok = npc_bind(m);
        P.Py_IncRef(make);
        m->make = make;
        m->make_args = args;
        args = NULL;
        if (!ok)
            npc_host_fail(host, "the slave object lacks the Fmi2Slave interface (log_queue, "
                          "get_real, set_real, do_step)");
        else
            npc_drain_log(m, 0);
    } else {
        npc_python_error(host);
    }
    if (args) P.Py_DecRef(args);
    if (result) P.Py_DecRef(result);
    if (globals) P.Py_DecRef(globals);
    if (!ok) {
        npc_unbind(m);
        if (m->make) P.Py_DecRef(m->make);
        if (m->make_args) P.Py_DecRef(m->make_args);
    }
    P.PyGILState_Release(gil);
    free(boot);
    if (!ok) {
        free(m);
        return NULL;
    }
    return m;
}

void npc_model_free(npc_model *m)
{
    PyGILState_STATE gil = P.PyGILState_Ensure();
    npc_unbind(m);
    if (m->make) P.Py_DecRef(m->make);
    if (m->make_args) P.Py_DecRef(m->make_args);
    if (P.PyErr_Occurred())
        P.PyErr_Clear();
    P.PyGILState_Release(gil);
    free(m);
}

static PyObject *npc_optional(int defined, double value)
{
    if (defined)
        return P.PyFloat_FromDouble(value);
    P.Py_IncRef(P.None);
    return P.None;
}

fmi2Status npc_model_setup_experiment(npc_model *m, double start_time, int has_stop,
                                      double stop_time, int has_tolerance, double tolerance)
{
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *args = P.PyTuple_New(3);
    P.PyTuple_SetItem(args, 0, P.PyFloat_FromDouble(start_time));
    P.PyTuple_SetItem(args, 1, npc_optional(has_stop, stop_time));
    P.PyTuple_SetItem(args, 2, npc_optional(has_tolerance, tolerance));
    fmi2Status st = npc_call_method(m, "setup_experiment", args);
    P.PyGILState_Release(gil);
    return st;
}

static fmi2Status npc_simple(npc_model *m, const char *method)
{
    PyGILState_STATE gil = P.PyGILState_Ensure();
    fmi2Status st = npc_call_method(m, method, P.PyTuple_New(0));
    P.PyGILState_Release(gil);
    return st;
}

fmi2Status npc_model_enter_initialization(npc_model *m)
{
    return npc_simple(m, "enter_initialization_mode");
}

fmi2Status npc_model_exit_initialization(npc_model *m)
{
    return npc_simple(m, "exit_initialization_mode");
}

fmi2Status npc_model_terminate(npc_model *m) { return npc_simple(m, "terminate"); }

fmi2Status npc_model_reset(npc_model *m)
{
    /* A new slave from the same code, as fmi2Instantiate made it; the old one is kept if
     * that fails. */
    fmi2Status st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *fresh = P.PyObject_CallObject(m->make, m->make_args);
    if (fresh == NULL) {
        st = npc_python_error(m->host);
    } else {
        npc_drain_log(m, 0);
        npc_unbind(m);
        m->slave = fresh;
        if (!npc_bind(m)) {
            npc_host_fail(m->host, "the new slave lacks the Fmi2Slave interface");
            st = fmi2Fatal;
        } else {
            npc_drain_log(m, 0);
        }
    }
    P.PyGILState_Release(gil);
    return st;
}

static PyObject *npc_vr_list(const fmi2ValueReference vr[], size_t nvr)
{
    PyObject *list = P.PyList_New((Py_ssize_t)nvr);
    for (size_t i = 0; list && i < nvr; i++)
        P.PyList_SetItem(list, (Py_ssize_t)i, P.PyLong_FromUnsignedLong(vr[i]));
    return list;
}

fmi2Status npc_model_get(npc_model *m, int type, const fmi2ValueReference vr[], size_t nvr,
                         void *values)
{
    fmi2Status st = fmi2OK;
    if (m->m_get[type] == NULL)
        return npc_host_fail(m->host, "the slave has no getter of this type");
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *args = P.PyTuple_New(1);
    P.PyTuple_SetItem(args, 0, npc_vr_list(vr, nvr));
    PyObject *r = npc_call(m, m->m_get[type], args, &st);
    if (r != NULL && st <= fmi2Warning) {
        if (P.PyList_Size(r) != (Py_ssize_t)nvr) {
            if (P.PyErr_Occurred())
                P.PyErr_Clear();
            st = npc_host_fail(m->host, "the slave returned %ld values for %lu value "
                               "references", (long)P.PyList_Size(r), (unsigned long)nvr);
        } else {
            if (type == NPC_STRING) {
                if (m->strings) P.Py_DecRef(m->strings);
                P.Py_IncRef(r);
                m->strings = r;
            }
            for (size_t i = 0; i < nvr; i++) {
                PyObject *item = P.PyList_GetItem(r, (Py_ssize_t)i);
                switch (type) {
                case NPC_REAL: ((fmi2Real *)values)[i] = P.PyFloat_AsDouble(item); break;
                case NPC_INTEGER: ((fmi2Integer *)values)[i] = (fmi2Integer)P.PyLong_AsLong(item); break;
                case NPC_BOOLEAN: ((fmi2Boolean *)values)[i] = P.PyObject_IsTrue(item) == 1; break;
                default: ((fmi2String *)values)[i] = P.PyUnicode_AsUTF8(item); break;
                }
            }
            if (P.PyErr_Occurred())
                st = npc_python_error(m->host);
        }
    }
    if (r) P.Py_DecRef(r);
    P.PyGILState_Release(gil);
    return st;
}

fmi2Status npc_model_set(npc_model *m, int type, const fmi2ValueReference vr[], size_t nvr,
                         const void *values)
{
    fmi2Status st = fmi2OK;
    if (m->m_set[type] == NULL)
        return npc_host_fail(m->host, "the slave has no setter of this type");
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *list = P.PyList_New((Py_ssize_t)nvr);
    for (size_t i = 0; list && i < nvr; i++) {
        PyObject *v = NULL;
        switch (type) {
        case NPC_REAL: v = P.PyFloat_FromDouble(((const fmi2Real *)values)[i]); break;
        case NPC_INTEGER: v = P.PyLong_FromLong(((const fmi2Integer *)values)[i]); break;
        case NPC_BOOLEAN: v = P.PyBool_FromLong(((const fmi2Boolean *)values)[i]); break;
        default: {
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
    PyObject *r = npc_call(m, m->m_set[type], args, &st);
    if (r) P.Py_DecRef(r);
    P.PyGILState_Release(gil);
    return st;
}

fmi2Status npc_model_do_step(npc_model *m, double t, double dt)
{
    fmi2Status st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *args = P.PyTuple_New(2);
    P.PyTuple_SetItem(args, 0, P.PyFloat_FromDouble(t));
    P.PyTuple_SetItem(args, 1, P.PyFloat_FromDouble(dt));
    PyObject *r = npc_call(m, m->m_do_step, args, &st);
    if (r != NULL) {
        if (P.PyObject_IsTrue(r) != 1 && st <= fmi2Warning) { /* pythonfmu's "discard" */
            npc_host_fail(m->host, "the slave's do_step returned False: the step did not "
                          "complete");
            st = fmi2Discard;
        }
        P.Py_DecRef(r);
    }
    P.PyGILState_Release(gil);
    return st;
}

/* The slave's state as bytes: _fmu_state_to_bytes(_get_fmu_state()) (pythonfmu's JSON). */
fmi2Status npc_model_save(npc_model *m, unsigned char **buffer, size_t *capacity,
                          size_t *size)
{
    fmi2Status st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *get = P.PyObject_GetAttrString(m->slave, "_get_fmu_state");
    PyObject *to_bytes = get ? P.PyObject_GetAttrString(m->slave, "_fmu_state_to_bytes") : NULL;
    PyObject *state = to_bytes ? npc_call(m, get, P.PyTuple_New(0), &st) : NULL;
    PyObject *bytes = NULL;
    if (to_bytes == NULL) {
        st = npc_python_error(m->host);
    } else if (state != NULL && st <= fmi2Warning) {
        PyObject *args = P.PyTuple_New(1);
        P.PyTuple_SetItem(args, 0, state);
        state = NULL;
        bytes = npc_call(m, to_bytes, args, &st);
    }
    char *data;
    Py_ssize_t n;
    if (bytes != NULL && st <= fmi2Warning) {
        if (P.PyBytes_AsStringAndSize(bytes, &data, &n) != 0) {
            st = npc_python_error(m->host);
        } else {
            if (*capacity < (size_t)n || *buffer == NULL) {
                unsigned char *grown = realloc(*buffer, n ? (size_t)n : 1);
                if (grown == NULL)
                    st = npc_host_fail(m->host, "out of memory");
                else {
                    *buffer = grown;
                    *capacity = (size_t)n;
                }
            }
            if (st <= fmi2Warning) {
                memcpy(*buffer, data, (size_t)n);
                *size = (size_t)n;
            }
        }
    }
    if (state) P.Py_DecRef(state);
    if (bytes) P.Py_DecRef(bytes);
    if (get) P.Py_DecRef(get);
    if (to_bytes) P.Py_DecRef(to_bytes);
    P.PyGILState_Release(gil);
    return st;
}

fmi2Status npc_model_restore(npc_model *m, const unsigned char *bytes, size_t size)
{
    fmi2Status st = fmi2OK;
    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *from_bytes = P.PyObject_GetAttrString(m->slave, "_fmu_state_from_bytes");
    PyObject *args = P.PyTuple_New(1);
    P.PyTuple_SetItem(args, 0, P.PyBytes_FromStringAndSize((const char *)bytes,
                                                           (Py_ssize_t)size));
    PyObject *state = from_bytes ? npc_call(m, from_bytes, args, &st) : NULL;
    if (from_bytes == NULL) {
        P.Py_DecRef(args);
        st = npc_python_error(m->host);
    } else if (state != NULL && st <= fmi2Warning) {
        PyObject *set_args = P.PyTuple_New(1);
        P.PyTuple_SetItem(set_args, 0, state);
        state = NULL;
        st = npc_call_method(m, "_set_fmu_state", set_args);
    }
    if (state) P.Py_DecRef(state);
    if (from_bytes) P.Py_DecRef(from_bytes);
    P.PyGILState_Release(gil);
    return st;
}
