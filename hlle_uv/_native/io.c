/* Loops of hlle_uv/io.py. */
#include <stdlib.h> /* strtod */

#include "common.h"

/* What scan_obj_plain found (io._SCAN_READ, _SCAN_NOT_PLAIN, _SCAN_UNSURE). */
enum { SCAN_READ = 0, SCAN_NOT_PLAIN = 1, SCAN_UNSURE = 2 };

/* io._MAX_WORD: the longest number the readers take.  A longer word goes to
 * the Python reading, which refuses it with its own message. */
#define MAX_WORD 400

/* bytes.split()'s separators: " \t\n\r\v\f". */
static const uint8_t SPACE[256] = {
    ['\t'] = 1, ['\n'] = 1, ['\v'] = 1, ['\f'] = 1, ['\r'] = 1, [' '] = 1,
};

/* 10^k for k <= 22 are exact doubles: a mantissa below 2^53 times or over
 * one of them is a single rounding, strtod's correctly rounded value. */
static const double EXACT_POWERS[23] = {
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11,
    1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
};
#define EXACT_MANTISSA ((int64_t)1 << 53)

/* The first pass has checked that every '#' starts a comment line. */
static inline idx_t skip_blank(const uint8_t *data, idx_t i, idx_t n) {
    while (i < n) {
        uint8_t c = data[i];
        if (c == '#') {
            while (i < n && data[i] != '\n') i++;
        } else if (SPACE[c]) {
            i++;
        } else {
            break;
        }
    }
    return i;
}

/* The first pass: every byte printable or a separator, every '#' after
 * nothing but spaces and tabs on its line (a comment line, which runs to
 * the newline, as the numpy reading's regex removes it).  Counts the words
 * that start with 'v' and with 'f', upper bounds of the rows the second
 * pass fills (exact when it reads the file). */
LOOP idx_t scan_obj_plain_count(const uint8_t *data, idx_t n, idx_t *counts) {
    idx_t n_v = 0, n_f = 0, i = 0;
    int start = 1, blank = 1;
    while (i < n) {
        uint8_t c = data[i];
        if (c == '#') {
            if (!blank) return SCAN_NOT_PLAIN;
            while (i < n && data[i] != '\n') i++;
            continue;
        }
        i++;
        if (SPACE[c]) {
            start = 1;
            if (c == '\n') blank = 1;
            else if (c != ' ' && c != '\t') blank = 0;
            continue;
        }
        if (c < 32 || c > 126) return SCAN_NOT_PLAIN;
        blank = 0;
        if (start) {
            if (c == 'v') n_v++;
            else if (c == 'f') n_f++;
        }
        start = 0;
    }
    counts[0] = n_v;
    counts[1] = n_f;
    return SCAN_READ;
}

/* The second pass, into vertices (n_v, 3) and faces (n_f, 3) of the first
 * pass's counts.  A float needs strtod where it is not m * 10^e with
 * m < 2^53 and |e| <= 22; strtod stops at the separator that ends the
 * word, which always exists: vertices come before faces, so a vertex word
 * is never the file's last. */
LOOP idx_t scan_obj_plain_read(const uint8_t *data, idx_t n, idx_t n_v, idx_t n_f,
                               double *vertices, idx_t *faces) {
    if (n_v == 0 || n_f == 0) return SCAN_NOT_PLAIN;
    idx_t i = 0, row_v = 0, row_f = 0;
    for (;;) {
        i = skip_blank(data, i, n);
        if (i == n) break;
        uint8_t keyword = data[i];
        if (i + 1 < n && !SPACE[data[i + 1]]) return SCAN_NOT_PLAIN; /* vt, vn, usemtl... */
        i++;
        if (keyword == 'v') {
            if (row_f > 0) return SCAN_NOT_PLAIN;
        } else if (keyword != 'f') {
            return SCAN_NOT_PLAIN;
        }
        for (int k = 0; k < 3; k++) {
            i = skip_blank(data, i, n);
            if (i == n) return SCAN_NOT_PLAIN;
            uint8_t c = data[i];
            if (c == 'v' || c == 'f') return SCAN_NOT_PLAIN; /* fewer than three numbers */
            idx_t word = i;
            int negative = 0;
            if (c == '+' || c == '-') {
                negative = c == '-';
                i++;
            }
            int64_t mantissa = 0, exponent = 0;
            idx_t digits = 0;
            int exact = 1;
            while (i < n && data[i] >= '0' && data[i] <= '9') {
                if (mantissa < EXACT_MANTISSA) mantissa = mantissa * 10 + (data[i] - '0');
                else exact = 0;
                digits++;
                i++;
            }
            if (keyword == 'f') {
                if (i < n && !SPACE[data[i]]) return SCAN_UNSURE; /* 1.0, 1e3 or a stray byte */
                if (digits == 0 || !exact || i - word > MAX_WORD) return SCAN_UNSURE;
                int64_t index = negative ? -mantissa : mantissa;
                if (index < 1 || index > n_v) return SCAN_NOT_PLAIN; /* relative or out of range */
                faces[3 * row_f + k] = index - 1;
                continue;
            }
            if (i < n && data[i] == '.') {
                i++;
                while (i < n && data[i] >= '0' && data[i] <= '9') {
                    if (mantissa < EXACT_MANTISSA) {
                        mantissa = mantissa * 10 + (data[i] - '0');
                        exponent--;
                    } else if (data[i] != '0') {
                        exact = 0;
                    }
                    digits++;
                    i++;
                }
            }
            if (digits == 0) return SCAN_UNSURE;
            if (i < n && (data[i] == 'e' || data[i] == 'E')) {
                i++;
                int64_t sign = 1, power = 0;
                if (i < n && (data[i] == '+' || data[i] == '-')) {
                    sign = data[i] == '-' ? -1 : 1;
                    i++;
                }
                idx_t power_digits = 0;
                while (i < n && data[i] >= '0' && data[i] <= '9') {
                    if (power < 1000) power = power * 10 + (data[i] - '0');
                    power_digits++;
                    i++;
                }
                if (power_digits == 0) return SCAN_UNSURE;
                exponent += sign * power;
            }
            if (i < n && !SPACE[data[i]]) return SCAN_UNSURE; /* e.g. 1.2.3 or 1e5e5 */
            if (i - word > MAX_WORD) return SCAN_UNSURE;
            double value;
            if (!exact || mantissa >= EXACT_MANTISSA || (mantissa && (exponent > 22 || exponent < -22))) {
                vertices[3 * row_v + k] = strtod((const char *)data + word, NULL);
                continue;
            }
            if (mantissa == 0) value = 0.0;
            else if (exponent >= 0) value = (double)mantissa * EXACT_POWERS[exponent];
            else value = (double)mantissa / EXACT_POWERS[-exponent];
            vertices[3 * row_v + k] = negative ? -value : value;
        }
        if (keyword == 'v') row_v++;
        else row_f++;
    }
    return SCAN_READ;
}

/* Length of the longest run of bytes other than the separators of
 * bytes.split(): the readers refuse a number longer than io._MAX_WORD before
 * numpy sizes a fixed-width array of every word by the longest one. */
LOOP idx_t longest_word(const uint8_t *data, idx_t n) {
    idx_t longest = 0, run = 0;
    for (idx_t i = 0; i < n; i++) {
        if (SPACE[data[i]]) {
            run = 0;
        } else if (++run > longest) {
            longest = run;
        }
    }
    return longest;
}

static inline int64_t read_count(const uint8_t *p, idx_t size, int is_signed, int big_endian) {
    uint64_t u = 0;
    for (idx_t b = 0; b < size; b++) {
        uint64_t byte = p[big_endian ? b : size - 1 - b];
        u = (u << 8) | byte;
    }
    if (is_signed && size < 8 && (u >> (8 * size - 1))) return (int64_t)u - ((int64_t)1 << (8 * size));
    return (int64_t)u;
}

/* Walks n_records records of a binary PLY element from data[start] and
 * returns the offset just past them, or -1 where they run past the end or
 * a list count is negative.  Property p is a scalar of sizes[p] bytes where
 * count_sizes[p] == 0, else a list whose count has count_sizes[p] bytes
 * (signed where count_signed[p]) and whose items have sizes[p] bytes.  For
 * the list property `want` (or none: -1), the offset of each record's first
 * item and its count go to offsets and counts, until the first record whose
 * count is below min_count; short[0] counts those records. */
LOOP idx_t ply_walk(const uint8_t *data, idx_t n, idx_t start, idx_t n_records,
                    idx_t n_props, const idx_t *sizes, const idx_t *count_sizes,
                    const idx_t *count_signed, idx_t big_endian, idx_t want,
                    idx_t min_count, idx_t *offsets, idx_t *counts, idx_t *short_records) {
    idx_t at = start;
    short_records[0] = 0;
    for (idx_t r = 0; r < n_records; r++) {
        for (idx_t p = 0; p < n_props; p++) {
            if (count_sizes[p] == 0) {
                at += sizes[p];
                if (at > n) return -1;
                continue;
            }
            if (at + count_sizes[p] > n) return -1;
            int64_t count = read_count(data + at, count_sizes[p], (int)count_signed[p], (int)big_endian);
            at += count_sizes[p];
            if (count < 0 || count > (n - at) / (sizes[p] ? sizes[p] : 1)) return -1;
            if (p == want) {
                if (count < min_count) short_records[0]++;
                if (short_records[0] == 0) {
                    offsets[r] = at;
                    counts[r] = count;
                }
            }
            at += count * sizes[p];
        }
    }
    return at;
}

LOOPS(io) = {
    ENTRY(scan_obj_plain_count),
    ENTRY(scan_obj_plain_read),
    ENTRY(longest_word),
    ENTRY(ply_walk),
    END_OF_LOOPS,
};
