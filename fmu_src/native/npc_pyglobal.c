/* Make the embedded interpreter's symbols global when a host dlopens an FMU locally.
 *
 * A non-Python host typically loads an FMU with dlopen(RTLD_LOCAL). libpython then
 * arrives as a dependency in that local scope only, and every extension module the
 * interpreter later dlopens (math, _json, numpy's _multiarray_umath, ...) fails with
 * "undefined symbol: PyFloat_Type", because extension modules on Linux are not linked
 * against libpython and resolve its symbols globally. This library is a dependency of
 * the patched FMU binary; its constructor re-opens the already-loaded libpython with
 * RTLD_GLOBAL | RTLD_NOLOAD, which promotes it to the global scope and loads nothing new.
 * LIBPYTHON (absolute path) is defined by build_fmu.py at compile time.
 */
#include <dlfcn.h>

#ifndef LIBPYTHON
#error "define LIBPYTHON as the absolute path of the libpython shared library"
#endif

__attribute__((constructor)) static void npc_promote_libpython(void)
{
    (void)dlopen(LIBPYTHON, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD);
}
