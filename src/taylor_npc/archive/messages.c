/* A run file's message records assembled in C: taylor_npc.archive.messages.
 *
 * runs.py formats every value of a run with orjson in one call (the shortest
 * round-trip text of each double, or null) and hands this function that text, the
 * comma-separated values row after row, with the fixed parts of a message: the JSON
 * between the values ("{\"t\":", ",\"plant\":{\"q1\":", ...), one fragment before each
 * column and one after the last. npc_json_messages() writes every MCAP Message record
 * back to back, each its 31-byte header (opcode, record length, channel id, sequence,
 * log time, publish time, little-endian) and its JSON, and the end offset of each
 * record: what mcapfile.write_mcap puts into its chunks and message indexes.
 *
 * The Python fallback (runs.py, where this library is not built) joins the same
 * fragments with the same values; tests/archive/test_messages.py requires the same
 * bytes from both. No allocation, no global state, no Python API; loaded with ctypes. */
#include <stdint.h>
#include <string.h>

/* Bumped whenever the signature below changes: messages.py refuses a library built
 * from an older messages.c. */
#define NPC_MESSAGES_ABI 1

int npc_messages_abi(void) { return NPC_MESSAGES_ABI; }

static void put_le(unsigned char *p, uint64_t v, int bytes) {
    for (int i = 0; i < bytes; i++) p[i] = (unsigned char)(v >> (8 * i));
}

#define OPCODE_MESSAGE 0x05
#define HEADER 31 /* opcode 1, record length 8, channel 2, sequence 4, two times 8 + 8 */

/* Write the n_rows Message records of channel `channel` into out[0..cap).
 *
 * values   n_rows * n_cols values, separated by single commas, no brackets
 * frags    the fragments back to back; fragment c ends at frag_ends[c] (c = 0..n_cols:
 *          fragment c precedes value c of a row, fragment n_cols closes the message)
 * log_times  n_rows log times (also the publish times); a record's sequence is its row
 * ends     out: the end offset in `out` of each record
 *
 * Returns the bytes written; -1 when `cap` is too small, -2 when `values` does not
 * hold n_rows * n_cols non-empty values. */
int64_t npc_json_messages(const char *values, int64_t values_len, int64_t n_rows,
                          int64_t n_cols, const char *frags, const int64_t *frag_ends,
                          const uint64_t *log_times, int64_t channel, unsigned char *out,
                          int64_t cap, uint64_t *ends) {
    const char *v = values, *v_end = values + values_len;
    int64_t pos = 0;
    for (int64_t r = 0; r < n_rows; r++) {
        int64_t head = pos;
        if ((pos += HEADER) > cap) return -1;
        int64_t f_start = 0;
        for (int64_t c = 0; c <= n_cols; c++) {
            int64_t f_len = frag_ends[c] - f_start;
            if (pos + f_len > cap) return -1;
            memcpy(out + pos, frags + f_start, (size_t)f_len);
            pos += f_len;
            f_start = frag_ends[c];
            if (c == n_cols) break;
            const char *s = v;
            const char *comma = memchr(v, ',', (size_t)(v_end - v));
            v = comma != NULL ? comma : v_end;
            int64_t v_len = v - s;
            if (v_len == 0) return -2;
            if (pos + v_len > cap) return -1;
            memcpy(out + pos, s, (size_t)v_len);
            pos += v_len;
            if (v < v_end) v++; /* past the comma */
            else if (r != n_rows - 1 || c != n_cols - 1) return -2;
        }
        unsigned char *h = out + head;
        h[0] = OPCODE_MESSAGE;
        put_le(h + 1, (uint64_t)(pos - head - 9), 8); /* the record after opcode and length */
        put_le(h + 9, (uint64_t)channel, 2);
        put_le(h + 11, (uint64_t)r, 4);
        put_le(h + 15, log_times[r], 8);
        put_le(h + 23, log_times[r], 8);
        ends[r] = (uint64_t)pos;
    }
    if (v != v_end) return -2; /* values left over */
    return pos;
}
