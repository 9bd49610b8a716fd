/* The limits of a study or system file, counted at the speed of libyaml.
 *
 * taylor_npc.common.yaml_marks builds a document from libyaml's events in Python, at
 * about 1.3 us per event for the event objects alone: a generated file of 11 MB reaches
 * the value limit (10^6 values) only after 2 s or more. This library runs libyaml's
 * parser over the same text with no Python objects (about 0.25 us per event) and counts
 * exactly as yaml_marks._build counts: every scalar and every mapping or list is one
 * value, an alias counts the values of the node it names (the size recorded when that
 * node ended), nesting is the depth of open collections, an alias adding the depth of
 * its node. It reports the first event at which a limit is crossed and its line.
 *
 * It stops with NPC_UNSURE, leaving the verdict to the Python builder, at the first
 * event at which the builder could stop for another reason or count differently: a
 * syntax error, a second document, an anchor defined twice, an alias undefined or inside
 * its own node, a mapping or list (or an alias of one) as a key, a tag the builder does
 * not read or a tagged value it refuses, a merge ("<<") of anything but a mapping or a
 * non-empty list of mappings, a plain scalar long
 * enough to be an integer past Python's int() limit. Up to that event the two agree, so
 * a limit reported here is the very message the builder would give, at the same line.
 *
 * libyaml is not linked: the caller passes the functions of the libyaml that PyYAML's
 * own C parser uses (libyaml_bridge.h), so that both read the same events.
 *
 * Part of the optional extension taylor_npc.common._libyaml (setup.py), loaded with
 * ctypes by taylor_npc.common.libyaml; this half uses no Python API.
 */
#define _POSIX_C_SOURCE 200809L /* strdup */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "libyaml_bridge.h"

enum {
    NPC_WITHIN = 0,           /* the whole stream read, no limit crossed */
    NPC_TOO_MANY = 1,         /* more than max_nodes values */
    NPC_TOO_DEEP = 2,         /* a mapping or list at depth max_depth */
    NPC_TOO_DEEP_ALIAS = 3,   /* an alias taking the nesting past max_depth */
    NPC_UNSURE = -1,          /* stopped where the Python builder may decide otherwise */
    NPC_NO_MEMORY = -2
};

int npc_libyaml_abi(void) { return NPC_LIBYAML_ABI; }

/* --- anchors: name -> size and depth of the node (open while the node is read) --------- */

typedef struct {
    char *name;
    long long size;   /* values of the node, aliases in it expanded */
    int depth;        /* collections nested in it, itself included (0 for a scalar) */
    int open;         /* the node has not ended yet */
    int kind;         /* NODE_* of the node (a collection: not NODE_SCALAR) */
} anchor_t;

/* The anchors in the order defined (indices stay valid as it grows), and an open-
 * addressing table of index + 1 (0: a free slot) over their names. */
typedef struct {
    anchor_t *entries;
    size_t used, room;
    size_t *table;
    size_t capacity;  /* a power of two, at least twice `used` */
} anchors_t;

static uint64_t hash_name(const char *s) {
    uint64_t h = 1469598103934665603ULL;  /* FNV-1a */
    for (; *s; s++) {
        h ^= (unsigned char)*s;
        h *= 1099511628211ULL;
    }
    return h;
}

/* The table slot of `name`: the one holding it, or the free one where it would go. */
static size_t *slot_of(const anchors_t *a, size_t *table, size_t capacity, const char *name) {
    size_t i = (size_t)hash_name(name) & (capacity - 1);
    while (table[i] != 0 && strcmp(a->entries[table[i] - 1].name, name) != 0)
        i = (i + 1) & (capacity - 1);
    return &table[i];
}

/* Index of the anchor `name`, or -1. */
static long anchor_find(const anchors_t *a, const char *name) {
    if (a->capacity == 0)
        return -1;
    size_t k = *slot_of(a, a->table, a->capacity, name);
    return k != 0 ? (long)(k - 1) : -1;
}

/* Index of a new anchor `name` (the caller checked it is not there), or -1 when out of
 * memory. */
static long anchor_add(anchors_t *a, const char *name) {
    if (a->used == a->room) {
        size_t room = a->room ? 2 * a->room : 32;
        anchor_t *entries = realloc(a->entries, room * sizeof *entries);
        if (entries == NULL)
            return -1;
        a->entries = entries;
        a->room = room;
    }
    if (2 * (a->used + 1) > a->capacity) {
        size_t capacity = a->capacity ? 2 * a->capacity : 64;
        size_t *table = calloc(capacity, sizeof *table);
        if (table == NULL)
            return -1;
        for (size_t k = 0; k < a->used; k++)
            *slot_of(a, table, capacity, a->entries[k].name) = k + 1;
        free(a->table);
        a->table = table;
        a->capacity = capacity;
    }
    anchor_t *e = &a->entries[a->used];
    memset(e, 0, sizeof *e);
    e->name = strdup(name);
    if (e->name == NULL)
        return -1;
    *slot_of(a, a->table, a->capacity, name) = a->used + 1;
    return (long)a->used++;
}

static void anchors_free(anchors_t *a) {
    for (size_t k = 0; k < a->used; k++)
        free(a->entries[k].name);
    free(a->entries);
    free(a->table);
}

/* --- scalars the builder refuses (yaml_marks._tagged, resolve_scalar) ------------------- */

#define TAG "tag:yaml.org,2002:"
#define LONG_DIGITS 4000  /* below Python's 4300-digit limit of int(str): longer is unsure */

static int in_list(const char *s, const char *const *words) {
    for (; *words; words++)
        if (strcmp(s, *words) == 0)
            return 1;
    return 0;
}

static int all_of(const char *s, const char *set) {
    if (*s == '\0')
        return 0;
    for (; *s; s++)
        if (strchr(set, *s) == NULL)
            return 0;
    return 1;
}

#define DIGITS "0123456789"

/* _NUMBER of yaml_marks: [-+]?(?:[0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][-+]?[0-9]+)?
 * 0: no match, 1: an integer (no point, no exponent), 2: a float. */
static int core_number(const char *s) {
    int is_float = 0;
    size_t n;
    if (*s == '-' || *s == '+')
        s++;
    n = strspn(s, DIGITS);
    if (n > 0) {
        s += n;
        if (*s == '.') {
            is_float = 1;
            s += 1 + strspn(s + 1, DIGITS);
        }
    } else {
        if (*s != '.' || strspn(s + 1, DIGITS) == 0)
            return 0;
        is_float = 1;
        s += 1 + strspn(s + 1, DIGITS);
    }
    if (*s == 'e' || *s == 'E') {
        s++;
        if (*s == '-' || *s == '+')
            s++;
        n = strspn(s, DIGITS);
        if (n == 0)
            return 0;
        s += n;
        is_float = 1;
    }
    return *s == '\0' ? 1 + is_float : 0;
}

static int oct_or_hex(const char *s) {
    if (s[0] != '0')
        return 0;
    if (s[1] == 'o')
        return all_of(s + 2, "01234567");
    if (s[1] == 'x')
        return all_of(s + 2, DIGITS "abcdefABCDEF");
    return 0;
}

static const char *const BOOLS[] = {"true", "True", "TRUE", "yes", "Yes", "YES", "on", "On",
                                    "ON", "false", "False", "FALSE", "no", "No", "NO", "off",
                                    "Off", "OFF", NULL};
static const char *const NULLS[] = {"", "~", "null", "Null", "NULL", NULL};
static const char *const SPECIAL_FLOATS[] = {".inf", ".Inf", ".INF", "+.inf", "+.Inf", "+.INF",
                                             "-.inf", "-.Inf", "-.INF", ".nan", ".NaN", ".NAN",
                                             NULL};

/* Whether the builder reads this scalar without refusing it and without a merge. */
static int scalar_is_plain_sailing(const yaml_event_t *ev) {
    const char *tag = (const char *)ev->data.scalar.tag;
    const char *text = (const char *)ev->data.scalar.value;
    size_t length = ev->data.scalar.length;
    if (tag == NULL && !ev->data.scalar.plain_implicit)
        return 1;  /* quoted: a string, whatever it holds */
    if (strlen(text) != length)
        return 0;  /* a NUL inside a tagged scalar: leave it to the builder */
    if (tag == NULL) {
        if (length > LONG_DIGITS && strchr("-+" DIGITS, text[0]) != NULL)
            return 0;
        return 1;
    }
    if (strcmp(tag, "!") == 0 || strcmp(tag, TAG "str") == 0)
        return 1;
    if (length > LONG_DIGITS)
        return 0;
    if (strcmp(tag, TAG "int") == 0)
        return core_number(text) == 1 || oct_or_hex(text);
    if (strcmp(tag, TAG "float") == 0)
        return core_number(text) != 0 || in_list(text, SPECIAL_FLOATS) || oct_or_hex(text);
    if (strcmp(tag, TAG "bool") == 0)
        return in_list(text, BOOLS);
    if (strcmp(tag, TAG "null") == 0)
        return in_list(text, NULLS);
    return 0;  /* a tag the builder does not read */
}

static int collection_tag_ok(const char *tag, int is_mapping) {
    return tag == NULL || strcmp(tag, "!") == 0
           || strcmp(tag, is_mapping ? TAG "map" : TAG "seq") == 0;
}

/* --- the count ---------------------------------------------------------------------------- */

typedef struct {
    long long start_count;  /* the count once this collection was counted */
    int inner;              /* depth of the deepest collection inside it */
    int is_mapping;
    int want_key;           /* a mapping: the next node is a key */
    int merge_next;         /* a mapping: the next node is the value of a "<<" key */
    long items;             /* a list: its items so far */
    int all_mappings;       /* a list: every item so far a mapping */
    long anchor;            /* index of its anchor, or -1 */
} frame_t;

/* What a finished node is, for a merge (yaml_marks._build's merge(): a mapping, or a
 * non-empty list of mappings). */
enum { NODE_SCALAR, NODE_MAPPING, NODE_MERGEABLE_LIST, NODE_LIST };

/* Once a node of that kind is complete inside `top`: a mapping alternates between keys
 * and values, a list counts its items. 0 when the builder refuses the node (a merge of
 * something else). */
static int node_done(frame_t *top, int kind) {
    if (top == NULL)
        return 1;
    if (!top->is_mapping) {
        top->items++;
        if (kind != NODE_MAPPING)
            top->all_mappings = 0;
        return 1;
    }
    if (!top->want_key && top->merge_next) {
        top->merge_next = 0;
        if (kind != NODE_MAPPING && kind != NODE_MERGEABLE_LIST)
            return 0;
    }
    top->want_key = !top->want_key;
    return 1;
}

/* Reads `text` (UTF-8, `size` bytes) with libyaml and returns one of the NPC_* codes;
 * `line` receives the 1-based line of the event that crossed a limit (or of the event
 * at which it stopped). */
int npc_yaml_count(const npc_libyaml *y, const unsigned char *text, size_t size,
                    long long max_nodes, int max_depth, long long *line) {
    yaml_parser_t parser;
    yaml_event_t ev;
    anchors_t anchors = {NULL, 0, 0, NULL, 0};
    frame_t *stack = calloc((size_t)max_depth + 1, sizeof *stack);
    int sp = 0;  /* open collections */
    long long count = 0;
    int documents = 0;
    int result = NPC_UNSURE;
    *line = 1;
    if (stack == NULL)
        return NPC_NO_MEMORY;
    if (!y->parser_initialize(&parser)) {
        free(stack);
        return NPC_NO_MEMORY;
    }
    y->set_input_string(&parser, text, size);
    y->set_encoding(&parser, YAML_UTF8_ENCODING);  /* as PyYAML's CParser does for a str */
    for (;;) {
        if (!y->parse(&parser, &ev)) {
            result = NPC_UNSURE;  /* a syntax error: the builder's parser reports it */
            *line = (long long)parser.problem_mark.line + 1;
            break;
        }
        frame_t *top = sp > 0 ? &stack[sp - 1] : NULL;
        int stop = 0;
        *line = (long long)ev.start_mark.line + 1;
        switch (ev.type) {
        case YAML_STREAM_END_EVENT:
            result = NPC_WITHIN;
            stop = 1;
            break;
        case YAML_DOCUMENT_START_EVENT:
            if (++documents > 1)
                stop = 1;  /* the builder refuses a second document */
            break;
        case YAML_SCALAR_EVENT: {
            if (++count > max_nodes) {
                result = NPC_TOO_MANY;
                stop = 1;
                break;
            }
            if (!scalar_is_plain_sailing(&ev)) {
                stop = 1;
                break;
            }
            const char *name = (const char *)ev.data.scalar.anchor;
            if (name != NULL) {
                if (anchor_find(&anchors, name) >= 0) {
                    stop = 1;  /* defined twice */
                    break;
                }
                long k = anchor_add(&anchors, name);
                if (k < 0) {
                    result = NPC_NO_MEMORY;
                    stop = 1;
                    break;
                }
                anchors.entries[k].size = 1;
                anchors.entries[k].kind = NODE_SCALAR;
            }
            if (top != NULL && top->is_mapping && top->want_key && ev.data.scalar.tag == NULL
                && ev.data.scalar.plain_implicit
                && strcmp((const char *)ev.data.scalar.value, "<<") == 0)
                top->merge_next = 1;  /* a merge key: what its value may be is checked */
            if (!node_done(top, NODE_SCALAR))
                stop = 1;
            break;
        }
        case YAML_SEQUENCE_START_EVENT:
        case YAML_MAPPING_START_EVENT: {
            int is_mapping = ev.type == YAML_MAPPING_START_EVENT;
            const char *tag = (const char *)(is_mapping ? ev.data.mapping_start.tag
                                                        : ev.data.sequence_start.tag);
            const char *name = (const char *)(is_mapping ? ev.data.mapping_start.anchor
                                                         : ev.data.sequence_start.anchor);
            if (top != NULL && top->want_key) {
                stop = 1;  /* a collection as a key: the builder refuses it */
                break;
            }
            if (++count > max_nodes) {
                result = NPC_TOO_MANY;
                stop = 1;
                break;
            }
            if (sp >= max_depth) {
                result = NPC_TOO_DEEP;
                stop = 1;
                break;
            }
            if (!collection_tag_ok(tag, is_mapping)) {
                stop = 1;
                break;
            }
            long k = -1;
            if (name != NULL) {
                if (anchor_find(&anchors, name) >= 0) {
                    stop = 1;  /* defined twice */
                    break;
                }
                k = anchor_add(&anchors, name);
                if (k < 0) {
                    result = NPC_NO_MEMORY;
                    stop = 1;
                    break;
                }
                anchors.entries[k].open = 1;
                anchors.entries[k].kind = is_mapping ? NODE_MAPPING : NODE_LIST;
            }
            frame_t *f = &stack[sp++];
            f->start_count = count;
            f->inner = 0;
            f->is_mapping = is_mapping;
            f->want_key = is_mapping;
            f->merge_next = 0;
            f->items = 0;
            f->all_mappings = 1;
            f->anchor = k;
            break;
        }
        case YAML_SEQUENCE_END_EVENT:
        case YAML_MAPPING_END_EVENT: {
            frame_t *f = &stack[--sp];
            int depth = f->inner + 1;
            int kind = f->is_mapping ? NODE_MAPPING
                       : f->items > 0 && f->all_mappings ? NODE_MERGEABLE_LIST : NODE_LIST;
            if (f->anchor >= 0) {
                anchor_t *a = &anchors.entries[f->anchor];
                a->open = 0;
                a->size = count - f->start_count + 1;
                a->depth = depth;
                a->kind = kind;
            }
            top = sp > 0 ? &stack[sp - 1] : NULL;
            if (top != NULL && top->inner < depth)
                top->inner = depth;
            if (!node_done(top, kind))
                stop = 1;
            break;
        }
        case YAML_ALIAS_EVENT: {
            long k = anchor_find(&anchors, (const char *)ev.data.alias.anchor);
            if (k < 0 || anchors.entries[k].open) {
                stop = 1;  /* undefined, or inside the node it names */
                break;
            }
            const anchor_t *a = &anchors.entries[k];
            count += a->size;
            if (count > max_nodes) {
                result = NPC_TOO_MANY;
                stop = 1;
                break;
            }
            if (sp + a->depth > max_depth) {
                result = NPC_TOO_DEEP_ALIAS;
                stop = 1;
                break;
            }
            if (top != NULL && top->want_key && a->kind != NODE_SCALAR) {
                stop = 1;  /* a mapping or list as a key */
                break;
            }
            if (top != NULL && top->inner < a->depth)
                top->inner = a->depth;
            if (!node_done(top, a->kind))
                stop = 1;
            break;
        }
        default:
            break;
        }
        y->event_delete(&ev);
        if (stop)
            break;
    }
    y->parser_delete(&parser);
    anchors_free(&anchors);
    free(stack);
    return result;
}
