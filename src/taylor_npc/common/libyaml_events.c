/* libyaml's events as plain tuples, for the YAML builder of taylor_npc.common.yaml_marks.
 *
 * PyYAML's CParser makes each event a Python object with two Mark objects, about
 * 1.3 us per event, three quarters of the time the builder takes for a generated study
 * file. This reader runs the same libyaml (PyYAML's own, see libyaml_bridge.h) and
 * appends to a list, a batch at a time, one tuple per event that the builder reads:
 *
 *     (kind, line, value, tag, anchor, plain)
 *
 * kind: NPC_EV_* below; line: 1-based line of the event's start; value: a scalar's
 * text, None otherwise (for NPC_EV_ERROR: libyaml's problem); tag, anchor: str or None
 * (an alias's name is its anchor); plain: whether a scalar is plain (PyYAML's
 * implicit[0]). Stream start and document end are not passed on: the builder ignores
 * them. A syntax error ends the batch with one NPC_EV_ERROR tuple at the problem's line.
 *
 * Part of the optional extension taylor_npc.common._libyaml, loaded with ctypes.PyDLL
 * (the calls hold the GIL: they make Python objects).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stdlib.h>

#include "libyaml_bridge.h"

enum {
    NPC_EV_SCALAR = 1,
    NPC_EV_MAPPING_START = 2,
    NPC_EV_SEQUENCE_START = 3,
    NPC_EV_MAPPING_END = 4,
    NPC_EV_SEQUENCE_END = 5,
    NPC_EV_ALIAS = 6,
    NPC_EV_DOCUMENT_START = 7,
    NPC_EV_STREAM_END = 8,
    NPC_EV_ERROR = 9
};

typedef struct {
    const npc_libyaml *y;
    yaml_parser_t parser;
    PyObject *data;  /* the bytes libyaml reads, held while it reads them */
    int done;        /* the end or an error was passed on */
} npc_reader;

/* A reader of `data` (bytes, UTF-8), or NULL when out of memory. */
void *npc_yaml_events_open(const npc_libyaml *y, PyObject *data) {
    npc_reader *r;
    if (!PyBytes_Check(data))
        return NULL;
    r = calloc(1, sizeof *r);
    if (r == NULL)
        return NULL;
    if (!y->parser_initialize(&r->parser)) {
        free(r);
        return NULL;
    }
    r->y = y;
    Py_INCREF(data);
    r->data = data;
    y->set_input_string(&r->parser, (const unsigned char *)PyBytes_AS_STRING(data),
                        (size_t)PyBytes_GET_SIZE(data));
    y->set_encoding(&r->parser, YAML_UTF8_ENCODING);  /* as CParser does for a str */
    return r;
}

void npc_yaml_events_close(void *handle) {
    npc_reader *r = handle;
    if (r == NULL)
        return;
    r->y->parser_delete(&r->parser);
    Py_XDECREF(r->data);
    free(r);
}

/* A str of `s` (NULL: None); NULL with a Python error set on failure. */
static PyObject *text_or_none(const yaml_char_t *s) {
    if (s == NULL)
        Py_RETURN_NONE;
    return PyUnicode_FromString((const char *)s);
}

static int append(PyObject *out, long kind, size_t line, PyObject *value, PyObject *tag,
                  PyObject *anchor, int plain) {
    /* steals value, tag and anchor (each may be NULL after a failed conversion) */
    PyObject *item = NULL, *k = NULL, *l = NULL;
    int rc = -1;
    if (value == NULL || tag == NULL || anchor == NULL)
        goto done;
    k = PyLong_FromLong(kind);  /* a small int: cached by Python, no allocation */
    l = PyLong_FromSize_t(line);
    item = PyTuple_New(6);
    if (k == NULL || l == NULL || item == NULL)
        goto done;
    PyTuple_SET_ITEM(item, 0, k);
    PyTuple_SET_ITEM(item, 1, l);
    PyTuple_SET_ITEM(item, 2, value);
    PyTuple_SET_ITEM(item, 3, tag);
    PyTuple_SET_ITEM(item, 4, anchor);
    PyTuple_SET_ITEM(item, 5, Py_NewRef(plain ? Py_True : Py_False));
    k = l = value = tag = anchor = NULL;  /* the tuple holds them now */
    rc = PyList_Append(out, item);
done:
    Py_XDECREF(item);
    Py_XDECREF(k);
    Py_XDECREF(l);
    Py_XDECREF(value);
    Py_XDECREF(tag);
    Py_XDECREF(anchor);
    return rc;
}

/* Appends up to `n` events to the list `out`. Returns 1 when the stream ended (its last
 * tuple is NPC_EV_STREAM_END or NPC_EV_ERROR), 0 when there are more, -1 with a Python
 * error set (out of memory). */
int npc_yaml_events_next(void *handle, PyObject *out, int n) {
    npc_reader *r = handle;
    yaml_event_t ev;
    int count = 0;
    if (r->done)
        return 1;
    while (count < n) {
        int rc = 0;
        size_t line;
        if (!r->y->parse(&r->parser, &ev)) {
            const char *problem = r->parser.problem ? r->parser.problem : "not valid YAML";
            r->done = 1;
            if (append(out, NPC_EV_ERROR, r->parser.problem_mark.line + 1,
                       PyUnicode_FromString(problem), Py_NewRef(Py_None),
                       Py_NewRef(Py_None), 0) < 0)
                return -1;
            return 1;
        }
        line = ev.start_mark.line + 1;
        switch (ev.type) {
        case YAML_SCALAR_EVENT:
            rc = append(out, NPC_EV_SCALAR, line,
                        PyUnicode_DecodeUTF8((const char *)ev.data.scalar.value,
                                             (Py_ssize_t)ev.data.scalar.length, "strict"),
                        text_or_none(ev.data.scalar.tag), text_or_none(ev.data.scalar.anchor),
                        ev.data.scalar.plain_implicit);
            break;
        case YAML_MAPPING_START_EVENT:
            rc = append(out, NPC_EV_MAPPING_START, line, Py_NewRef(Py_None),
                        text_or_none(ev.data.mapping_start.tag),
                        text_or_none(ev.data.mapping_start.anchor), 0);
            break;
        case YAML_SEQUENCE_START_EVENT:
            rc = append(out, NPC_EV_SEQUENCE_START, line, Py_NewRef(Py_None),
                        text_or_none(ev.data.sequence_start.tag),
                        text_or_none(ev.data.sequence_start.anchor), 0);
            break;
        case YAML_MAPPING_END_EVENT:
        case YAML_SEQUENCE_END_EVENT:
            rc = append(out, ev.type == YAML_MAPPING_END_EVENT ? NPC_EV_MAPPING_END
                                                                : NPC_EV_SEQUENCE_END,
                        line, Py_NewRef(Py_None), Py_NewRef(Py_None), Py_NewRef(Py_None), 0);
            break;
        case YAML_ALIAS_EVENT:
            rc = append(out, NPC_EV_ALIAS, line, Py_NewRef(Py_None), Py_NewRef(Py_None),
                        text_or_none(ev.data.alias.anchor), 0);
            break;
        case YAML_DOCUMENT_START_EVENT:
            rc = append(out, NPC_EV_DOCUMENT_START, line, Py_NewRef(Py_None),
                        Py_NewRef(Py_None), Py_NewRef(Py_None), 0);
            break;
        case YAML_STREAM_END_EVENT:
            rc = append(out, NPC_EV_STREAM_END, line, Py_NewRef(Py_None), Py_NewRef(Py_None),
                        Py_NewRef(Py_None), 0);
            r->done = 1;
            break;
        default:  /* stream start, document end: nothing the builder reads */
            r->y->event_delete(&ev);
            continue;
        }
        r->y->event_delete(&ev);
        if (rc < 0)
            return -1;
        if (r->done)
            return 1;
        count++;
    }
    return 0;
}
