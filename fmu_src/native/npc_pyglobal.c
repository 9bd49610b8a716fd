/* Host-side fixes for pythonfmu 0.7.0 binaries loaded by a process that is not Python.
 *
 * 1. Global libpython. A non-Python host typically loads an FMU with
 *    dlopen(RTLD_LOCAL). libpython then arrives as a dependency in that local scope
 *    only, and every extension module the interpreter later dlopens (math, _json,
 *    numpy's _multiarray_umath, ...) fails with "undefined symbol: PyFloat_Type",
 *    because extension modules on Linux are not linked against libpython and resolve
 *    its symbols globally. This library is a dependency of the patched FMU binary; its
 *    constructor re-opens the already-loaded libpython with RTLD_GLOBAL | RTLD_NOLOAD,
 *    which promotes it to the global scope and loads nothing new.
 *
 * 2. Clean exit. pythonfmu keeps its interpreter in a static std::shared_ptr and
 *    also resets it from an __attribute__((destructor)) function,
 *    finalizePythonInterpreter(). If the host exits without dlclose()-ing the FMU,
 *    exit() first runs the shared_ptr's destructor (Py_Finalize, control block freed)
 *    and then the destructor function, which releases the freed control block again.
 *    With scipy loaded that use-after-free corrupts the heap and the host aborts
 *    ("free(): corrupted unsorted chunks", in libgfortran's exit code). Each adapter
 *    instance calls npc_register_fmu() with its binary; that registers an atexit
 *    handler *after* pythonfmu's static destructor was registered, so at exit the
 *    handler runs first and calls finalizePythonInterpreter() itself, exactly what a
 *    dlclose() would have done; the later destructors then see a null pointer. A
 *    binary the host already unloaded is skipped (dlopen RTLD_NOLOAD fails). This
 *    library is linked with -z nodelete so its handler never outlives its code.
 *
 * LIBPYTHON (absolute path) is defined by build_fmu.py at compile time.
 */
#include <dlfcn.h>
#include <stdlib.h>
#include <string.h>

#ifndef LIBPYTHON
#error "define LIBPYTHON as the absolute path of the libpython shared library"
#endif

#define NPC_MAX_FMUS 64

static char *npc_binaries[NPC_MAX_FMUS];
static int npc_finalized[NPC_MAX_FMUS];
static int npc_count;

__attribute__((constructor)) static void npc_promote_libpython(void)
{
    (void)dlopen(LIBPYTHON, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD);
}

static void npc_finalize_at_exit(void)
{
    for (int i = npc_count - 1; i >= 0; i--) {
        if (npc_finalized[i])
            continue;
        npc_finalized[i] = 1;
        void *handle = dlopen(npc_binaries[i], RTLD_LAZY | RTLD_NOLOAD);
        if (handle == NULL)
            continue; /* unloaded by the host: its own destructors already ran */
        void (*finalize)(void) = (void (*)(void))dlsym(handle, "finalizePythonInterpreter");
        if (finalize != NULL)
            finalize();
        dlclose(handle);
    }
}

/* Register an FMU binary for finalisation at exit; 0 on success (idempotent). */
int npc_register_fmu(const char *binary)
{
    for (int i = 0; i < npc_count; i++)
        if (strcmp(npc_binaries[i], binary) == 0)
            return 0;
    if (npc_count == NPC_MAX_FMUS)
        return -1;
    char *copy = strdup(binary);
    if (copy == NULL)
        return -1;
    if (atexit(npc_finalize_at_exit) != 0) {
        free(copy);
        return -1;
    }
    npc_binaries[npc_count++] = copy;
    return 0;
}
