/* The one thing the numerics need from the FMI glue: a way to fail with a message.
 *
 * npc_fail formats a message into the instance (no allocation) and returns 1, so a
 * failing computation reads `return npc_fail(c, "h must be > 0, got %g", h);`. The glue
 * logs the message with the FMI call and instance name and returns fmi2Error. */
#ifndef NPC_STATUS_H
#define NPC_STATUS_H

typedef struct npc_instance npc_instance;

#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
int npc_fail(npc_instance *c, const char *format, ...);

#endif /* NPC_STATUS_H */
