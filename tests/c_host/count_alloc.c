/* LD_PRELOAD library: counts malloc/calloc/realloc calls of the whole process and prints
 * "ALLOC_CALLS <n>" to stderr at exit. Two runs of a host that differ only in the number
 * of fmi2DoStep calls allocate the same number of times iff doStep never allocates. */
#include <stddef.h>
#include <stdio.h>

extern void *__libc_malloc(size_t size);
extern void *__libc_calloc(size_t n, size_t size);
extern void *__libc_realloc(void *p, size_t size);
extern void __libc_free(void *p);

static unsigned long calls;

void *malloc(size_t size) {
    calls++;
    return __libc_malloc(size);
}

void *calloc(size_t n, size_t size) {
    calls++;
    return __libc_calloc(n, size);
}

void *realloc(void *p, size_t size) {
    calls++;
    return __libc_realloc(p, size);
}

void free(void *p) { __libc_free(p); }

__attribute__((destructor)) static void report(void) {
    fprintf(stderr, "ALLOC_CALLS %lu\n", calls);
}
