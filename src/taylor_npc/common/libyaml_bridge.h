/* What the C helpers of taylor_npc.common.libyaml share: the libyaml functions they
 * are handed (those of PyYAML's own C parser, whose extension module exports them, so
 * that every helper reads exactly the events PyYAML's CParser reads) and the ABI
 * version the Python side checks. Types come from yaml.h (the libyaml 0.2 series; the
 * Python side checks yaml_get_version() of the libyaml it binds). */
#ifndef NPC_LIBYAML_BRIDGE_H
#define NPC_LIBYAML_BRIDGE_H

#include <yaml.h>

#define NPC_LIBYAML_ABI 2

typedef struct {
    int (*parser_initialize)(yaml_parser_t *);
    void (*parser_delete)(yaml_parser_t *);
    void (*set_input_string)(yaml_parser_t *, const unsigned char *, size_t);
    void (*set_encoding)(yaml_parser_t *, yaml_encoding_t);
    int (*parse)(yaml_parser_t *, yaml_event_t *);
    void (*event_delete)(yaml_event_t *);
} npc_libyaml;

#endif
