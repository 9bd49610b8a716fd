/* The launcher of the Python FMUs' out-of-process mode: binaries/linux64/npc_fmu_child.
 *
 * Started by the export library (out_of_process.c) as `<loader> npc_fmu_child --parent
 * PID`, with the socket on fd 3 and the shared block on fd 4 (oop_protocol.h). It runs
 * the in-process bridge (python_bridge.c) in a process of its own, where no other
 * interpreter is loaded, so the FMU's own libpython and modules always start here: the
 * host's Python version and ABI no longer matter. Each request is one call of the
 * bridge; its status, message, values and the slave's log records go back in the block.
 *
 * It never outlives the instance: it exits after answering NPC_OP_FREE, at end-of-file
 * on the socket (the host closed it or died), and on its parent-death signal (the host
 * died while the child was inside a call). That signal is SIGHUP, delivered by the
 * kernel when the thread that started the child ends: only if the host process is gone
 * (the child was re-parented) does the child exit; another thread of a living host
 * ending is no reason. SIGINT is ignored: a terminal's Ctrl-C is the host's to handle. */
#define _GNU_SOURCE
#include <errno.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/syscall.h>
#include <unistd.h>

#include "oop_protocol.h"
#include "python_bridge.h"

static pid_t parent;
static npc_oop_header *block;
static size_t mapped;
static npc_host host;
static npc_py *slave;
static unsigned char *state;    /* the slave's last saved state (npc_py_save's buffer) */
static size_t state_capacity;

/* npc_model.h's failure helper, which the glue defines in the export library. */
fmi2Status npc_host_fail(npc_host *h, const char *format, ...)
{
    va_list ap;
    va_start(ap, format);
    vsnprintf(h->message, sizeof h->message, format, ap);
    va_end(ap);
    return fmi2Error;
}

static void parent_death(int signal_number)
{
    (void)signal_number;
    if (getppid() != parent)
        _exit(0);
}

static int map_block(size_t size)
{
    void *p = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_SHARED, NPC_OOP_BLOCK_FD, 0);
    if (p == MAP_FAILED)
        return -1;
    if (block)
        munmap(block, mapped);
    block = (npc_oop_header *)p;
    mapped = size;
    return 0;
}

/* Room for `payload` bytes of an answer: the child grows the block, the parent maps it
 * again when it sees the new size. */
static int reserve(size_t payload)
{
    size_t need = NPC_OOP_PAYLOAD_OFFSET + payload;
    if (need <= mapped)
        return 0;
    size_t size = mapped * 2 > need ? mapped * 2 : need;
    size = (size + 4095) & ~(size_t)4095;
    if (ftruncate(NPC_OOP_BLOCK_FD, (off_t)size) != 0 || map_block(size) != 0) {
        npc_host_fail(&host, "the FMU's child process cannot grow its shared memory to %lu "
                      "bytes (%s)", (unsigned long)size, strerror(errno));
        return -1;
    }
    block->size = size;
    return 0;
}

/* A log record of the slave's into the block; a full block is flushed to the host first
 * (NPC_WAKE_LOG), so the records keep their order and their number is not bounded. */
static void child_log(npc_host *h, fmi2Status status, const char *category, const char *text)
{
    size_t cl = strlen(category), tl = strlen(text);
    (void)h;
    if (cl > 255)
        cl = 255;
    if (tl > NPC_OOP_LOG_SIZE / 2)
        tl = NPC_OOP_LOG_SIZE / 2;
    size_t need = 5 + cl + 1 + tl + 1;
    if (block->log_used + need > NPC_OOP_LOG_SIZE) {
        if (npc_oop_send(NPC_OOP_SOCKET_FD, NPC_WAKE_LOG) != 0 ||
            npc_oop_receive(NPC_OOP_SOCKET_FD) != NPC_WAKE_CONTINUE)
            _exit(0); /* the host is gone */
    }
    unsigned char *r = block->log + block->log_used;
    r[0] = (unsigned char)status;
    r[1] = (unsigned char)(cl & 0xff);
    r[2] = (unsigned char)(cl >> 8);
    r[3] = (unsigned char)(tl & 0xff);
    r[4] = (unsigned char)(tl >> 8);
    memcpy(r + 5, category, cl);
    r[5 + cl] = '\0';
    memcpy(r + 6 + cl, text, tl);
    r[6 + cl + tl] = '\0';
    block->log_used += (uint32_t)need;
}

static fmi2Status instantiate(void)
{
    const char *name = (const char *)NPC_OOP_PAYLOAD(block);
    char resources[NPC_PATH_MAX], err[4096];
    snprintf(resources, sizeof resources, "%s", name + strlen(name) + 1);
    npc_config cfg;
    if (npc_read_config(resources, &cfg, err, sizeof err))
        return npc_host_fail(&host, "%s", err);
    int wrong_abi = 0;
    slave = npc_py_instantiate(&host, &cfg, resources, name, block->flags, &wrong_abi);
    if (slave == NULL)
        return fmi2Error;
    const char *version = npc_py_version();
    size_t k = strcspn(version, " ");
    memcpy(NPC_OOP_PAYLOAD(block), version, k);
    block->payload_used = k;
    return fmi2OK;
}

static fmi2Status get(void)
{
    size_t n = (size_t)block->n, at = NPC_OOP_ALIGN8(n * sizeof(fmi2ValueReference));
    if (block->type != NPC_STRING)
        return npc_py_get(slave, block->type,
                          (const fmi2ValueReference *)NPC_OOP_PAYLOAD(block), n,
                          NPC_OOP_PAYLOAD(block) + at);
    /* Strings: n offsets (the answer), n slots for the bridge's pointers (into the
     * slave's Python strings, alive until its next get_string), then the copies. */
    size_t slots = at + n * sizeof(uint64_t), text = slots + n * sizeof(uint64_t);
    if (reserve(text) != 0)
        return fmi2Error;
    fmi2Status st = npc_py_get(slave, NPC_STRING,
                               (const fmi2ValueReference *)NPC_OOP_PAYLOAD(block), n,
                               NPC_OOP_PAYLOAD(block) + slots);
    if (st > fmi2Warning)
        return st;
    size_t bytes = 0;
    for (size_t i = 0; i < n; i++)
        bytes += strlen(((fmi2String *)(NPC_OOP_PAYLOAD(block) + slots))[i]) + 1;
    if (reserve(text + bytes) != 0) /* may map the block elsewhere: offsets, not pointers */
        return fmi2Error;
    unsigned char *p = NPC_OOP_PAYLOAD(block);
    const fmi2String *from = (const fmi2String *)(p + slots);
    uint64_t *offset = (uint64_t *)(p + at);
    for (size_t i = 0; i < n; i++) {
        size_t k = strlen(from[i]) + 1;
        memcpy(p + text, from[i], k);
        offset[i] = text;
        text += k;
    }
    return st;
}

static fmi2Status set(void)
{
    size_t n = (size_t)block->n, at = NPC_OOP_ALIGN8(n * sizeof(fmi2ValueReference));
    const fmi2ValueReference *vr = (const fmi2ValueReference *)NPC_OOP_PAYLOAD(block);
    unsigned char *in = NPC_OOP_PAYLOAD(block) + at;
    if (block->type == NPC_STRING) {
        fmi2String *slot = (fmi2String *)in;
        const char *text = (const char *)in + n * sizeof(uint64_t);
        for (size_t i = 0; i < n; i++) {
            slot[i] = text;
            text += strlen(text) + 1;
        }
    }
    return npc_py_set(slave, block->type, vr, n, in);
}

static fmi2Status save(void)
{
    size_t size = 0;
    fmi2Status st = npc_py_save(slave, &state, &state_capacity, &size);
    if (st > fmi2Warning)
        return st;
    if (reserve(size) != 0)
        return fmi2Error;
    memcpy(NPC_OOP_PAYLOAD(block), state, size);
    block->payload_used = size;
    return st;
}

static fmi2Status serve(int op)
{
    if (op != NPC_OP_INSTANTIATE && op != NPC_OP_FREE && slave == NULL)
        return npc_host_fail(&host, "the FMU's child process has no slave"), fmi2Fatal;
    switch (op) {
    case NPC_OP_INSTANTIATE: return instantiate();
    case NPC_OP_SETUP:
        return npc_py_setup_experiment(slave, block->a, block->has_b, block->b, block->has_c,
                                       block->c);
    case NPC_OP_ENTER_INIT: return npc_py_enter_initialization(slave);
    case NPC_OP_EXIT_INIT: return npc_py_exit_initialization(slave);
    case NPC_OP_TERMINATE: return npc_py_terminate(slave);
    case NPC_OP_RESET: return npc_py_reset(slave);
    case NPC_OP_GET: return get();
    case NPC_OP_SET: return set();
    case NPC_OP_DO_STEP: return npc_py_do_step(slave, block->a, block->b);
    case NPC_OP_SAVE: return save();
    case NPC_OP_RESTORE:
        return npc_py_restore(slave, NPC_OOP_PAYLOAD(block), (size_t)block->n);
    case NPC_OP_FREE:
        if (slave)
            npc_py_free(slave);
        slave = NULL;
        return fmi2OK;
    default: return npc_host_fail(&host, "unknown request %d", op), fmi2Fatal;
    }
}

static void close_inherited(void)
{
#ifdef SYS_close_range
    if (syscall(SYS_close_range, NPC_OOP_BLOCK_FD + 1, ~0u, 0) == 0)
        return;
#endif
    long most = sysconf(_SC_OPEN_MAX);
    for (long fd = NPC_OOP_BLOCK_FD + 1; fd < (most > 0 && most < 65536 ? most : 65536); fd++)
        close((int)fd);
}

int main(int argc, char **argv)
{
    if (argc != 3 || strcmp(argv[1], "--parent") != 0) {
        fprintf(stderr, "npc_fmu_child: the out-of-process part of a taylor-npc FMU; its "
                        "export library starts it, nobody else\n");
        return 2;
    }
    parent = (pid_t)strtol(argv[2], NULL, 10);
    struct sigaction on_death;
    memset(&on_death, 0, sizeof on_death);
    on_death.sa_handler = parent_death;
    on_death.sa_flags = SA_RESTART;
    sigaction(SIGHUP, &on_death, NULL);
    prctl(PR_SET_PDEATHSIG, SIGHUP);
    if (getppid() != parent) /* it died before the signal was armed */
        return 0;
    signal(SIGINT, SIG_IGN);
    signal(SIGPIPE, SIG_IGN);
    close_inherited();
    off_t size = lseek(NPC_OOP_BLOCK_FD, 0, SEEK_END);
    if (size < (off_t)NPC_OOP_PAYLOAD_OFFSET || map_block((size_t)size) != 0 ||
        block->magic != NPC_OOP_MAGIC || block->version != NPC_OOP_VERSION) {
        fprintf(stderr, "npc_fmu_child: no shared block from the export library on fd %d\n",
                NPC_OOP_BLOCK_FD);
        return 2;
    }
    host.log = child_log;
    for (;;) {
        if (npc_oop_receive(NPC_OOP_SOCKET_FD) != NPC_WAKE_REQUEST)
            return 0; /* end-of-file: the host freed the instance or died */
        if (block->size > mapped && map_block((size_t)block->size) != 0)
            return 3;
        int op = block->op;
        host.message[0] = '\0';
        fmi2Status st = serve(op);
        block->status = st;
        if (st > fmi2Warning)
            snprintf(block->message, sizeof block->message, "%s", host.message);
        if (npc_oop_send(NPC_OOP_SOCKET_FD, NPC_WAKE_DONE) != 0 || op == NPC_OP_FREE)
            _exit(0);
    }
}
