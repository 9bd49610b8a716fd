/* Force-included (gcc -include) into every translation unit of the linux64 binaries by
 * taylor_npc.fmi.native, so that they run with glibc 2.17 or newer (manylinux2014).
 *
 * glibc 2.29 gave exp, log2 and pow new symbol versions (GLIBC_2.29: the same functions
 * without the SVID error-handling wrapper), and a binary linked on a newer glibc asks for
 * those. The directives below bind the references of this translation unit to the
 * x86-64 base versions (GLIBC_2.2.5), which every glibc since 2.2.5 keeps. Their results
 * are those of the new versions for every finite result (the wrapper only adds errno
 * and matherr handling on overflow, underflow and domain errors, where the FMU has
 * already failed with a message).
 *
 * tests/fmi/test_native_build.py reads `objdump -T` of every linux64 binary and fails,
 * naming the symbol, if one needs a version above GLIBC_2.17: a new libm function with a
 * recent version is added here. The FMU's sources/ do not include this file: a user
 * building them links against the glibc at hand. */
#ifndef NPC_GLIBC_2_17_H
#define NPC_GLIBC_2_17_H

#if defined(__linux__) && defined(__x86_64__)
__asm__(".symver exp, exp@GLIBC_2.2.5");
__asm__(".symver log2, log2@GLIBC_2.2.5");
__asm__(".symver pow, pow@GLIBC_2.2.5");
#endif

#endif /* NPC_GLIBC_2_17_H */
