/* The out-of-process mode of the Python FMUs, the host's side (out_of_process.h).
 *
 * fmi2Instantiate starts the FMU's launcher, binaries/linux64/npc_fmu_child, through the
 * process's own dynamic loader (so the file needs no execute bit: hosts such as fmpy
 * extract FMUs without one), with posix_spawn (safe in a multi-threaded host, and it
 * copies no page table of a large one). The child gets a socket pair's end as fd 3 and
 * the shared block as fd 4 (oop_protocol.h) and nothing else of the host's, and runs the
 * FMU's own Python with the in-process bridge. Each model call here writes its request
 * into the block, wakes the child and waits for its answer, forwarding the slave's log
 * records to the host's logger in their order.
 *
 * Lifetime. The child never outlives its instance: npc_child_free (fmi2FreeInstance)
 * has it free the slave and exit, and reaps it before returning. If the host dies, the
 * child sees end-of-file on the socket (when idle) or its parent-death signal (while in
 * a call) and exits. If the child dies, the call in progress and every later one return
 * fmi2Fatal with one message saying how it died; the host goes on.
 *
 * A fork of the host does not take the instance along: a call from another process than
 * the one that instantiated it is refused (the child serves one caller). */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/auxv.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include "oop_protocol.h"
#include "out_of_process.h"

extern char **environ;

struct npc_child {
    npc_host *host;
    pid_t pid;   /* the child */
    pid_t owner; /* the process that started it */
    int sock;    /* our end of the socket pair */
    int block_fd;
    npc_oop_header *block;
    size_t mapped;
    int gone; /* the child died: every call is fmi2Fatal */
    char python[160];
};

static const char *const OP_NAMES[] = {
    "", "fmi2Instantiate", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "a get", "a set",
    "fmi2DoStep", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeInstance"};

/* A descriptor at 10 or above, close-on-exec: posix_spawn's dup2 onto 3 and 4 can then
 * never overwrite a source it still needs. */
static int npc_high_fd(int fd)
{
    if (fd < 0 || fd >= 10)
        return fd;
    int high = fcntl(fd, F_DUPFD_CLOEXEC, 10);
    close(fd);
    return high;
}

/* An anonymous shared memory file: memfd (Linux 3.17), else an unlinked file in
 * /dev/shm. */
static int npc_shared_file(void)
{
#ifdef SYS_memfd_create
    int fd = (int)syscall(SYS_memfd_create, "taylor-npc-fmu", 1u /* MFD_CLOEXEC */);
    if (fd >= 0)
        return npc_high_fd(fd);
#endif
    char name[] = "/dev/shm/taylor-npc-fmu-XXXXXX";
    int fd2 = mkstemp(name);
    if (fd2 < 0)
        return -1;
    unlink(name);
    fcntl(fd2, F_SETFD, FD_CLOEXEC);
    return npc_high_fd(fd2);
}

static int npc_map(npc_child *c, size_t size)
{
    void *p = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_SHARED, c->block_fd, 0);
    if (p == MAP_FAILED)
        return -1;
    if (c->block)
        munmap(c->block, c->mapped);
    c->block = (npc_oop_header *)p;
    c->mapped = size;
    return 0;
}

/* Room for `payload` bytes after the header: the block grows (both sides map it again)
 * only for a request larger than every earlier one. */
static int npc_reserve(npc_child *c, size_t payload)
{
    size_t need = NPC_OOP_PAYLOAD_OFFSET + payload;
    if (need <= c->mapped)
        return 0;
    size_t size = c->mapped * 2 > need ? c->mapped * 2 : need;
    size = (size + 4095) & ~(size_t)4095;
    if (ftruncate(c->block_fd, (off_t)size) != 0 || npc_map(c, size) != 0) {
        npc_host_fail(c->host, "cannot grow the shared memory of the FMU's child process "
                      "to %lu bytes (%s)", (unsigned long)size, strerror(errno));
        return -1;
    }
    c->block->size = size;
    return 0;
}

/* The slave's log records of this call, to the host's logger in their order. */
static void npc_replay(npc_child *c)
{
    npc_oop_header *h = c->block;
    size_t at = 0;
    while (at + 5 <= h->log_used && at + 5 <= sizeof h->log) {
        const unsigned char *r = h->log + at;
        size_t cl = (size_t)r[1] | (size_t)r[2] << 8, tl = (size_t)r[3] | (size_t)r[4] << 8;
        if (at + 5 + cl + 1 + tl + 1 > h->log_used)
            break;
        c->host->log(c->host, (fmi2Status)r[0], (const char *)r + 5,
                     (const char *)r + 5 + cl + 1);
        at += 5 + cl + 1 + tl + 1;
    }
    h->log_used = 0;
}

/* Wait for the child to be gone; its end as text. */
static void npc_reap(npc_child *c, char *how, size_t n)
{
    int status = 0;
    pid_t r;
    do
        r = waitpid(c->pid, &status, 0);
    while (r < 0 && errno == EINTR);
    if (r != c->pid)
        snprintf(how, n, "ended (reaped elsewhere)");
    else if (WIFSIGNALED(status))
        snprintf(how, n, "was killed by signal %d (%s)", WTERMSIG(status),
                 strsignal(WTERMSIG(status)));
    else
        snprintf(how, n, "exited with status %d", WEXITSTATUS(status));
    c->pid = 0;
}

static fmi2Status npc_died(npc_child *c, int op)
{
    char how[128];
    kill(c->pid, SIGKILL); /* it closed its end, or it is dying: make sure */
    pid_t pid = c->pid;
    npc_reap(c, how, sizeof how);
    c->gone = 1;
    npc_host_fail(c->host, "the FMU's child process (pid %ld, Python %s) %s during %s; the "
                  "instance cannot go on: free it and instantiate the FMU again",
                  (long)pid, c->python, how, OP_NAMES[op]);
    return fmi2Fatal;
}

/* One request (already written into the block) and its answer. */
static fmi2Status npc_call(npc_child *c, int op)
{
    if (c->gone)
        return npc_host_fail(c->host, "the FMU's child process is gone (an earlier call "
                             "said how); free the instance"), fmi2Fatal;
    if (getpid() != c->owner)
        return npc_host_fail(c->host, "this instance belongs to process %ld, which started "
                             "its child process; a forked copy (process %ld) cannot use it: "
                             "instantiate the FMU in that process", (long)c->owner,
                             (long)getpid());
    npc_oop_header *h = c->block;
    h->op = op;
    h->status = fmi2Error;
    h->message[0] = '\0';
    h->log_used = 0;
    h->payload_used = 0;
    if (npc_oop_send(c->sock, NPC_WAKE_REQUEST) != 0)
        return npc_died(c, op);
    for (;;) {
        int wake = npc_oop_receive(c->sock);
        if (wake == NPC_WAKE_DONE)
            break;
        if (wake != NPC_WAKE_LOG)
            return npc_died(c, op);
        npc_replay(c);
        if (npc_oop_send(c->sock, NPC_WAKE_CONTINUE) != 0)
            return npc_died(c, op);
    }
    if (c->block->size > c->mapped && npc_map(c, (size_t)c->block->size) != 0) {
        npc_host_fail(c->host, "cannot map the grown shared memory of the FMU's child "
                      "process (%s)", strerror(errno));
        return fmi2Fatal;
    }
    h = c->block;
    npc_replay(c);
    fmi2Status st = (fmi2Status)h->status;
    if (st > fmi2Warning)
        snprintf(c->host->message, sizeof c->host->message, "%s", h->message);
    return st;
}

/* The dynamic loader of this process (PT_INTERP of the host), which runs the launcher
 * whether or not the extracted file is executable. */
static const char *npc_loader(void)
{
    Dl_info info;
    unsigned long base = getauxval(AT_BASE);
    if (base != 0 && dladdr((void *)base, &info) && info.dli_fname &&
        info.dli_fname[0] == '/' && access(info.dli_fname, X_OK) == 0)
        return info.dli_fname;
    return "/lib64/ld-linux-x86-64.so.2"; /* the x86-64 psABI's */
}

static void npc_release(npc_child *c)
{
    if (c->sock >= 0)
        close(c->sock);
    if (c->pid > 0) {
        char how[128];
        kill(c->pid, SIGKILL);
        npc_reap(c, how, sizeof how);
    }
    if (c->block)
        munmap(c->block, c->mapped);
    if (c->block_fd >= 0)
        close(c->block_fd);
    free(c);
}

npc_child *npc_child_start(npc_host *host, const npc_config *cfg, const char *resources,
                           const char *instance_name, int visible, const char *why)
{
    char launcher[NPC_PATH_MAX], parent[32];
    (void)cfg;
    snprintf(launcher, sizeof launcher, "%s/../binaries/linux64/%s", resources,
             NPC_OOP_LAUNCHER);
    if (access(launcher, R_OK) != 0) {
        npc_host_fail(host, "%s, so this FMU runs its own Python in a child process, but "
                      "its launcher %s is missing or unreadable (%s): extract the whole FMU "
                      "again", why, launcher, strerror(errno));
        return NULL;
    }
    npc_child *c = (npc_child *)calloc(1, sizeof *c);
    if (c == NULL) {
        npc_host_fail(host, "out of memory");
        return NULL;
    }
    c->host = host;
    c->owner = getpid();
    c->sock = c->block_fd = -1;
    snprintf(c->python, sizeof c->python, "%s", cfg->python);
    int pair[2] = {-1, -1};
    size_t names = strlen(instance_name) + 1 + strlen(resources) + 1;
    size_t size = NPC_OOP_PAYLOAD_OFFSET + (names > NPC_OOP_PAYLOAD_MIN ? names
                                                                        : NPC_OOP_PAYLOAD_MIN);
    size = (size + 4095) & ~(size_t)4095;
    if ((c->block_fd = npc_shared_file()) < 0 || ftruncate(c->block_fd, (off_t)size) != 0 ||
        npc_map(c, size) != 0 ||
        socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, pair) != 0) {
        npc_host_fail(host, "cannot set up the FMU's child process: %s", strerror(errno));
        npc_release(c);
        return NULL;
    }
    memset(c->block, 0, NPC_OOP_PAYLOAD_OFFSET);
    c->block->magic = NPC_OOP_MAGIC;
    c->block->version = NPC_OOP_VERSION;
    c->block->size = size;
    c->sock = npc_high_fd(pair[0]);
    int theirs = npc_high_fd(pair[1]);

    const char *loader = npc_loader();
    snprintf(parent, sizeof parent, "%ld", (long)c->owner);
    char *argv[] = {(char *)loader, launcher, (char *)"--parent", parent, NULL};
    posix_spawn_file_actions_t actions;
    posix_spawnattr_t attr;
    sigset_t none, all;
    sigemptyset(&none);
    sigfillset(&all);
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&actions, theirs, NPC_OOP_SOCKET_FD);
    posix_spawn_file_actions_adddup2(&actions, c->block_fd, NPC_OOP_BLOCK_FD);
    posix_spawnattr_init(&attr);
    /* The host's blocked or ignored signals are not the child's. */
    posix_spawnattr_setsigmask(&attr, &none);
    posix_spawnattr_setsigdefault(&attr, &all);
    posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
    pid_t pid = 0;
    int failed = posix_spawn(&pid, loader, &actions, &attr, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    posix_spawnattr_destroy(&attr);
    close(theirs);
    if (failed) {
        npc_host_fail(host, "cannot start the FMU's child process %s %s: %s", loader,
                      launcher, strerror(failed));
        npc_release(c);
        return NULL;
    }
    c->pid = pid;

    unsigned char *p = NPC_OOP_PAYLOAD(c->block);
    memcpy(p, instance_name, strlen(instance_name) + 1);
    memcpy(p + strlen(instance_name) + 1, resources, strlen(resources) + 1);
    c->block->flags = visible;
    c->block->n = names;
    fmi2Status st = npc_call(c, NPC_OP_INSTANTIATE);
    if (st > fmi2Warning) {
        if (!c->gone)
            npc_child_free(c);
        else
            npc_release(c);
        return NULL;
    }
    snprintf(c->python, sizeof c->python, "%.*s", (int)(c->block->payload_used < 159
                                                        ? c->block->payload_used : 159),
             (const char *)NPC_OOP_PAYLOAD(c->block));
    char line[1024];
    snprintf(line, sizeof line, "%s: running in a child process (pid %ld) on the FMU's own "
             "Python %s", why, (long)c->pid, c->python);
    host->log(host, fmi2OK, "logAll", line);
    return c;
}

void npc_child_free(npc_child *c)
{
    if (!c->gone && getpid() == c->owner)
        (void)npc_call(c, NPC_OP_FREE); /* the child frees the slave, answers, exits */
    if (c->sock >= 0)
        close(c->sock);
    c->sock = -1;
    if (c->pid > 0 && getpid() == c->owner) {
        char how[128];
        npc_reap(c, how, sizeof how);
    }
    c->pid = 0;
    npc_release(c);
}

fmi2Status npc_child_setup_experiment(npc_child *c, double start_time, int has_stop,
                                      double stop_time, int has_tolerance, double tolerance)
{
    c->block->a = start_time;
    c->block->has_b = has_stop;
    c->block->b = stop_time;
    c->block->has_c = has_tolerance;
    c->block->c = tolerance;
    return npc_call(c, NPC_OP_SETUP);
}

fmi2Status npc_child_enter_initialization(npc_child *c) { return npc_call(c, NPC_OP_ENTER_INIT); }
fmi2Status npc_child_exit_initialization(npc_child *c) { return npc_call(c, NPC_OP_EXIT_INIT); }
fmi2Status npc_child_terminate(npc_child *c) { return npc_call(c, NPC_OP_TERMINATE); }
fmi2Status npc_child_reset(npc_child *c) { return npc_call(c, NPC_OP_RESET); }

fmi2Status npc_child_get(npc_child *c, int type, const fmi2ValueReference vr[], size_t nvr,
                         void *values)
{
    size_t at = NPC_OOP_ALIGN8(nvr * sizeof *vr), size = npc_oop_value_size(type);
    if (npc_reserve(c, at + nvr * size) != 0)
        return fmi2Error;
    memcpy(NPC_OOP_PAYLOAD(c->block), vr, nvr * sizeof *vr);
    c->block->type = type;
    c->block->n = nvr;
    fmi2Status st = npc_call(c, NPC_OP_GET);
    if (st > fmi2Warning)
        return st;
    const unsigned char *out = NPC_OOP_PAYLOAD(c->block) + at;
    if (type == NPC_STRING) {
        /* Offsets into the payload, where the child copied the strings: they stay valid
         * until the next call, as FMI 2.0 asks of fmi2GetString. */
        const uint64_t *offset = (const uint64_t *)out;
        for (size_t i = 0; i < nvr; i++)
            ((fmi2String *)values)[i] = (const char *)NPC_OOP_PAYLOAD(c->block) + offset[i];
    } else {
        memcpy(values, out, nvr * size);
    }
    return st;
}

fmi2Status npc_child_set(npc_child *c, int type, const fmi2ValueReference vr[], size_t nvr,
                         const void *values)
{
    size_t at = NPC_OOP_ALIGN8(nvr * sizeof *vr), size = npc_oop_value_size(type);
    size_t bytes = nvr * size;
    if (type == NPC_STRING)
        for (size_t i = 0; i < nvr; i++) {
            const char *s = ((const fmi2String *)values)[i];
            bytes += strlen(s ? s : "") + 1;
        }
    if (npc_reserve(c, at + bytes) != 0)
        return fmi2Error;
    unsigned char *p = NPC_OOP_PAYLOAD(c->block);
    memcpy(p, vr, nvr * sizeof *vr);
    if (type == NPC_STRING) {
        /* nvr slots the child fills with its own pointers, then the strings */
        unsigned char *text = p + at + nvr * size;
        for (size_t i = 0; i < nvr; i++) {
            const char *s = ((const fmi2String *)values)[i];
            size_t k = strlen(s ? s : "") + 1;
            memcpy(text, s ? s : "", k);
            text += k;
        }
    } else {
        memcpy(p + at, values, bytes);
    }
    c->block->type = type;
    c->block->n = nvr;
    return npc_call(c, NPC_OP_SET);
}

fmi2Status npc_child_do_step(npc_child *c, double t, double dt)
{
    c->block->a = t;
    c->block->b = dt;
    return npc_call(c, NPC_OP_DO_STEP);
}

fmi2Status npc_child_save(npc_child *c, unsigned char **buffer, size_t *capacity,
                          size_t *size)
{
    fmi2Status st = npc_call(c, NPC_OP_SAVE);
    if (st > fmi2Warning)
        return st;
    size_t n = (size_t)c->block->payload_used;
    if (*buffer == NULL || *capacity < n) {
        unsigned char *grown = (unsigned char *)realloc(*buffer, n ? n : 1);
        if (grown == NULL)
            return npc_host_fail(c->host, "out of memory");
        *buffer = grown;
        *capacity = n;
    }
    memcpy(*buffer, NPC_OOP_PAYLOAD(c->block), n);
    *size = n;
    return st;
}

fmi2Status npc_child_restore(npc_child *c, const unsigned char *bytes, size_t size)
{
    if (npc_reserve(c, size) != 0)
        return fmi2Error;
    memcpy(NPC_OOP_PAYLOAD(c->block), bytes, size);
    c->block->n = size;
    return npc_call(c, NPC_OP_RESTORE);
}
