/* Force-included (gcc -include), after native/platform/glibc_2_17.h, into the Python
 * FMUs' export library and launcher by taylor_npc.fmi.runtime: the export library then
 * needs no symbol version above GLIBC_2.17 and loads on any glibc since 2.17, where
 * fmi2Instantiate compares the machine's glibc with what the FMU's bundled Python needs
 * and says so in one message, instead of failing in the dynamic loader.
 *
 * glibc 2.34 moved the dl* functions from libdl into libc with new symbol versions
 * (GLIBC_2.34); a library linked on a newer glibc asks for those. The directives bind
 * this translation unit's references to the x86-64 base versions (GLIBC_2.2.5), which
 * libdl.so.2 defines on older glibc and libc.so.6 keeps on newer ones (the library is
 * linked with -ldl, so libdl.so.2 is loaded where it is a separate library). */
#ifndef NPC_GLIBC_2_17_DL_H
#define NPC_GLIBC_2_17_DL_H

#if defined(__linux__) && defined(__x86_64__)
__asm__(".symver dlopen, dlopen@GLIBC_2.2.5");
__asm__(".symver dlsym, dlsym@GLIBC_2.2.5");
__asm__(".symver dlerror, dlerror@GLIBC_2.2.5");
__asm__(".symver dladdr, dladdr@GLIBC_2.2.5");
#endif

#endif /* NPC_GLIBC_2_17_DL_H */
