/* The protocol between a Python FMU's export library and its child process.
 *
 * Where the FMU cannot join the host's interpreter (another minor version, another ABI, a
 * free-threaded or debug build), fmu_src/export/out_of_process.c starts the FMU's own
 * launcher (binaries/linux64/npc_fmu_child, fmu_src/export/child_main.c) and forwards
 * every call of the model interface (native/src/npc_model.h) to it. The glue
 * (native/src/fmi2.c) stays in the host: the state machine, the checks and the FMU state
 * records are the same code in both modes; only the Fmi2Slave runs in the child.
 *
 * One call is one request in a shared memory block and two bytes over a socket pair:
 *
 *   parent                                   child
 *   writes the request into the block
 *   sends NPC_WAKE_REQUEST       ------->    reads the request, calls the bridge
 *                                <-------    NPC_WAKE_LOG: the log area is full
 *   forwards the records, sends
 *   NPC_WAKE_CONTINUE            ------->    goes on
 *                                <-------    NPC_WAKE_DONE: status, message, values
 *   forwards the remaining log records, reads the answer
 *
 * The block has a fixed layout of plain data (no pointers cross it) and is allocated
 * once, at fmi2Instantiate; it grows (both sides map it again) only for a request or an
 * answer larger than every earlier one, so a run of fixed-size calls allocates nothing.
 * The socket is the wake-up and the lifeline: when either process dies, the other's
 * read returns end-of-file (the parent reports fmi2Fatal, the child exits).
 *
 * File descriptors in the child: 3 the socket, 4 the block (a memfd). */
#ifndef NPC_OOP_PROTOCOL_H
#define NPC_OOP_PROTOCOL_H

#include <errno.h>
#include <stddef.h>
#include <stdint.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <unistd.h>

#include "npc_model.h"

#define NPC_OOP_MAGIC 0x4e50434fu /* "NPCO" */
#define NPC_OOP_VERSION 1u
#define NPC_OOP_SOCKET_FD 3
#define NPC_OOP_BLOCK_FD 4
#define NPC_OOP_LOG_SIZE 16384 /* the log records one call may write before a flush */
#define NPC_OOP_PAYLOAD_MIN 65536
/* The launcher's file name in binaries/linux64/. */
#define NPC_OOP_LAUNCHER "npc_fmu_child"

enum {
    NPC_OP_INSTANTIATE = 1, /* payload: instance name NUL resources folder NUL */
    NPC_OP_SETUP,           /* a = start, b = stop (has_b), c = tolerance (has_c) */
    NPC_OP_ENTER_INIT,
    NPC_OP_EXIT_INIT,
    NPC_OP_TERMINATE,
    NPC_OP_RESET,
    NPC_OP_GET,             /* type, n; payload: vr[n], then the values */
    NPC_OP_SET,             /* type, n; payload: vr[n], then the values (strings: bytes) */
    NPC_OP_DO_STEP,         /* a = t, b = dt */
    NPC_OP_SAVE,            /* answer: payload_used bytes of state */
    NPC_OP_RESTORE,         /* n bytes of state in the payload */
    NPC_OP_FREE             /* the child frees the slave, answers and exits */
};

enum { NPC_WAKE_REQUEST = 'R', NPC_WAKE_CONTINUE = 'C', NPC_WAKE_LOG = 'L',
       NPC_WAKE_DONE = 'D' };

typedef struct {
    uint32_t magic, version;
    uint64_t size; /* bytes of the whole block as last grown, header included */
    /* the request */
    int32_t op, type, flags, has_b, has_c, pad_;
    uint64_t n;
    double a, b, c;
    /* the answer */
    int32_t status;
    uint32_t log_used;     /* bytes of records in log[] */
    uint64_t payload_used; /* bytes of a variable-size answer (state, strings) */
    char message[NPC_MESSAGE_SIZE];
    /* log records: u8 status, u16 category length, u16 text length, the two texts */
    unsigned char log[NPC_OOP_LOG_SIZE];
} npc_oop_header;

/* The payload follows the header at a 64-byte boundary. */
#define NPC_OOP_PAYLOAD_OFFSET ((sizeof(npc_oop_header) + 63) & ~(size_t)63)
#define NPC_OOP_PAYLOAD(h) ((unsigned char *)(h) + NPC_OOP_PAYLOAD_OFFSET)
#define NPC_OOP_ALIGN8(n) (((n) + 7) & ~(size_t)7)

/* Bytes of one value of `type` in the payload. */
static inline size_t npc_oop_value_size(int type)
{
    return type == NPC_REAL ? sizeof(double) : type == NPC_STRING ? sizeof(uint64_t)
                                                                  : sizeof(int32_t);
}

/* One wake-up byte; 0, or -1 when the peer is gone. Never raises SIGPIPE. */
static inline int npc_oop_send(int fd, char byte)
{
    for (;;) {
        ssize_t k = send(fd, &byte, 1, MSG_NOSIGNAL);
        if (k == 1)
            return 0;
        if (k < 0 && errno == EINTR)
            continue;
        return -1;
    }
}

/* The next wake-up byte, or -1 at end-of-file (the peer died) or on an error. */
static inline int npc_oop_receive(int fd)
{
    for (;;) {
        unsigned char byte;
        ssize_t k = recv(fd, &byte, 1, 0);
        if (k == 1)
            return byte;
        if (k < 0 && errno == EINTR)
            continue;
        return -1;
    }
}

#endif /* NPC_OOP_PROTOCOL_H */
