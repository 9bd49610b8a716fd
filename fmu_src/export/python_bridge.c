/* The Python FMUs' bridge to pythonfmu, in process (python_bridge.h).
 *
 * It reads the FMU's runtime description (resources/npc_fmu/runtime.cfg, written by
 * taylor_npc.fmi.runtime), starts or joins a CPython interpreter, runs
 * resources/npc_fmu/boot.py to import the FMU's Python code and create the Fmi2Slave,
 * and forwards every call to that object. python_model.c puts it under the FMI 2.0 glue
 * (native/src/fmi2.c) in the host's process, where that is possible (npc_py_way); the
 * launcher child_main.c runs it in a process of the FMU's own where it is not.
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
 *  - An interpreter is joined only if the FMU's code can run in it: the same minor
 *    version, the same free-threading and debug flavour (npc_py_way, from what the
 *    process exports, before any call into it), and the same SOABI (boot.py). Otherwise
 *    python_model.c runs the FMU out of process; nothing here is ever called with
 *    another interpreter's object layout.
 *  - Python's errors as FMI statuses. An exception escaping the slave is fmi2Error with
 *    its message ("Type: message" unless it is the adapters' NpcFmuError or the core's
 *    ParameterError, whose messages name the variable); SystemExit and KeyboardInterrupt
 *    are fmi2Fatal. The slave's log queue is forwarded to the host's logger.
 *  - Clean exit. The interpreter is never finalised: several FMUs and the host may share
 *    it, and finalising it from an exit handler or a library destructor runs Python and
 *    extension-module teardown code (casadi, OpenBLAS threads) after parts of the process
 *    are already gone. The process exits with its memory reclaimed by the OS; the
 *    libpython this library loaded is marked RTLD_NODELETE so no code it needs is
 *    unmapped while the process lives. npc_py_free releases the slave's objects.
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

#include <link.h>

#include "python_bridge.h"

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

/* Absolute path: relative entries in runtime.cfg are relative to resources/. */
static void npc_abspath(char *out, size_t n, const char *resources, const char *value)
{
    if (value[0] == '/')
        snprintf(out, n, "%s", value);
    else
        snprintf(out, n, "%s/%s", resources, value);
}

int npc_read_config(const char *resources, npc_config *cfg, char *err, size_t errlen)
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
        else if (strcmp(key, "abiflags") == 0)
            snprintf(cfg->abiflags, sizeof cfg->abiflags, "%s", value);
        else if (strcmp(key, "glibc") == 0)
            snprintf(cfg->glibc, sizeof cfg->glibc, "%s", value);
        else if (strcmp(key, "glibc_from") == 0)
            snprintf(cfg->glibc_from, sizeof cfg->glibc_from, "%s", value);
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

/* ------------------------------------------------------------- which process */
typedef struct {
    const char *own; /* the FMU's libpython file name */
    char found[NPC_PATH_MAX];
} npc_foreign;

static int npc_foreign_object(struct dl_phdr_info *info, size_t size, void *data)
{
    npc_foreign *f = (npc_foreign *)data;
    const char *name = info->dlpi_name ? info->dlpi_name : "";
    const char *base = strrchr(name, '/');
    (void)size;
    base = base ? base + 1 : name;
    if (strncmp(base, "libpython", 9) == 0 && strcmp(base, f->own) != 0) {
        snprintf(f->found, sizeof f->found, "%s", name);
        return 1;
    }
    return 0;
}

npc_way npc_py_way(const npc_config *cfg, char *why, size_t n)
{
    const char *(*version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
    why[0] = '\0';
    if (version != NULL) {
        /* Decided from exported symbols only: an interpreter of another ABI must not be
         * called with this library's view of PyObject. A free-threaded build exports the
         * shared-refcount helpers its inline Py_DECREF calls, a debug build its
         * refcount check; a release build of the default ABI neither. */
        const char *v = version();
        char running[32], shown[128];
        npc_minor(v, running, sizeof running);
        int free_threaded = strstr(v, "free-threading") != NULL ||
                            dlsym(RTLD_DEFAULT, "_Py_DecRefShared") != NULL;
        int debug = dlsym(RTLD_DEFAULT, "_Py_NegativeRefcount") != NULL;
        if (strcmp(running, cfg->python) == 0 &&
            free_threaded == (strchr(cfg->abiflags, 't') != NULL) &&
            debug == (strchr(cfg->abiflags, 'd') != NULL))
            return NPC_WAY_JOIN;
        size_t k = strcspn(v, "(");
        while (k > 0 && v[k - 1] == ' ')
            k--;
        snprintf(shown, sizeof shown, "%.*s", (int)(k < 100 ? k : 100), v);
        snprintf(why, n, "the host process runs Python %s%s%s", shown,
                 free_threaded && !strstr(v, "free-threading") ? ", free-threaded" : "",
                 debug ? ", a debug build" : "");
        return NPC_WAY_CHILD;
    }
    /* A libpython the host loaded with RTLD_LOCAL exports nothing to dlsym; a second
     * interpreter beside it would bind the host's extension modules to this one. */
    npc_foreign f;
    f.own = strrchr(cfg->libpython, '/') ? strrchr(cfg->libpython, '/') + 1 : cfg->libpython;
    f.found[0] = '\0';
    if (dl_iterate_phdr(npc_foreign_object, &f) != 0) {
        snprintf(why, n, "the host process has loaded %s", f.found);
        return NPC_WAY_CHILD;
    }
    return NPC_WAY_START;
}

static int npc_version_number(const char *text, long *major, long *minor)
{
    char *end;
    if (text == NULL || !*text)
        return -1;
    *major = strtol(text, &end, 10);
    if (end == text || *end != '.')
        return -1;
    text = end + 1;
    *minor = strtol(text, &end, 10);
    return end == text ? -1 : 0;
}

int npc_glibc_older(const char *running, const char *floor)
{
    long a, b, c, d;
    if (npc_version_number(running, &a, &b) || npc_version_number(floor, &c, &d))
        return 0;
    return a < c || (a == c && b < d);
}

/* Join the interpreter already in the process, or load and start one. GIL not held.
 * -2: the interpreter in the process cannot be joined (python_model.c then runs the FMU
 * out of process). */
static int npc_interpreter(const npc_config *cfg, int *embedded, char *err, size_t errlen)
{
    *embedded = 0;
    npc_way way = npc_py_way(cfg, err, errlen);
    if (way == NPC_WAY_CHILD)
        return -2;
    if (way == NPC_WAY_JOIN) {
        if (!P.loaded && npc_resolve(RTLD_DEFAULT, err, errlen))
            return -2; /* a Python that lacks part of the C-API this bridge calls */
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

char *npc_read_file(const char *path, char *err, size_t errlen)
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
int npc_resources_of(npc_host *host, const char *uri, char *resources, size_t n)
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
/* ------------------------------------------------------------------ the slave */
struct npc_py {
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
static fmi2Status npc_drain_log(npc_py *m, int keep_error)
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
static PyObject *npc_call(npc_py *m, PyObject *callable, PyObject *args, fmi2Status *status)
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

static fmi2Status npc_call_method(npc_py *m, const char *method, PyObject *args)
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

static PyObject *npc_method(npc_py *m, const char *name)
{
    PyObject *method = P.PyObject_GetAttrString(m->slave, name);
    if (method == NULL && P.PyErr_Occurred())
        P.PyErr_Clear();
    return method;
}

/* Cache the slave's bound methods; GIL held. */
static int npc_bind(npc_py *m)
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

static void npc_unbind(npc_py *m)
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

npc_py *npc_py_instantiate(npc_host *host, const npc_config *cfg, const char *resources,
                           const char *instance_name, int visible, int *wrong_abi)
{
    char err[4096];
    *wrong_abi = 0;
    for (int i = 0; i < cfg->npaths; i++)
        if (access(cfg->paths[i], R_OK) != 0) {
            npc_host_fail(host, "the FMU's Python module folder %s is missing or unreadable "
                          "(%s). %s", cfg->paths[i], strerror(errno),
                          cfg->hint[0] ? cfg->hint : "Extract the whole FMU again.");
            return NULL;
        }
    int embedded = 0, joined = npc_interpreter(cfg, &embedded, err, sizeof err);
    if (joined == -2) {
        *wrong_abi = 1;
        npc_host_fail(host, "%s", err);
        return NULL;
    }
    if (joined) {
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
    npc_py *m = calloc(1, sizeof *m);
    if (m == NULL) {
        free(boot);
        npc_host_fail(host, "out of memory");
        return NULL;
    }
    m->host = host;

    PyGILState_STATE gil = P.PyGILState_Ensure();
    PyObject *globals = P.PyDict_New();
    PyObject *result = NULL, *make = NULL, *args = NULL;
    int ok = 0, reported = 0;
    if (globals && P.PyDict_SetItemString(globals, "__builtins__", P.PyEval_GetBuiltins()) == 0) {
        result = P.PyRun_StringFlags(boot, Py_file_input, globals, globals, NULL);
        make = result ? P.PyDict_GetItemString(globals, "make_slave") : NULL; /* borrowed */
    }
    if (make != NULL && !embedded) {
        /* The host's interpreter: the same minor version and flavour (npc_py_way), but
         * its SOABI decides whether the FMU's extension modules load in it. */
        PyObject *check = P.PyDict_GetItemString(globals, "abi_mismatch"); /* borrowed */
        PyObject *cargs = P.PyTuple_New(1);
        P.PyTuple_SetItem(cargs, 0, P.PyUnicode_FromString(resources));
        PyObject *why = check ? P.PyObject_CallObject(check, cargs) : NULL;
        const char *text = why ? P.PyUnicode_AsUTF8(why) : NULL;
        if (text == NULL) {
            npc_python_error(host);
            reported = 1;
        } else if (text[0]) {
            npc_host_fail(host, "%s", text);
            *wrong_abi = reported = 1;
        }
        if (reported)
            make = NULL;
        if (why) P.Py_DecRef(why);
        P.Py_DecRef(cargs);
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
    } else if (!reported) {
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

const char *npc_py_version(void) { return P.loaded ? P.Py_GetVersion() : ""; }

void npc_py_free(npc_py *m)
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

fmi2Status npc_py_setup_experiment(npc_py *m, double start_time, int has_stop,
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

static fmi2Status npc_simple(npc_py *m, const char *method)
{
    PyGILState_STATE gil = P.PyGILState_Ensure();
    fmi2Status st = npc_call_method(m, method, P.PyTuple_New(0));
    P.PyGILState_Release(gil);
    return st;
}

fmi2Status npc_py_enter_initialization(npc_py *m)
{
    return npc_simple(m, "enter_initialization_mode");
}

fmi2Status npc_py_exit_initialization(npc_py *m)
{
    return npc_simple(m, "exit_initialization_mode");
}

fmi2Status npc_py_terminate(npc_py *m) { return npc_simple(m, "terminate"); }

fmi2Status npc_py_reset(npc_py *m)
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

fmi2Status npc_py_get(npc_py *m, int type, const fmi2ValueReference vr[], size_t nvr,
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

fmi2Status npc_py_set(npc_py *m, int type, const fmi2ValueReference vr[], size_t nvr,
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

fmi2Status npc_py_do_step(npc_py *m, double t, double dt)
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
fmi2Status npc_py_save(npc_py *m, unsigned char **buffer, size_t *capacity,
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

fmi2Status npc_py_restore(npc_py *m, const unsigned char *bytes, size_t size)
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
