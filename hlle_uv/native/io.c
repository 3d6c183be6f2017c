/* Loops of hlle_uv/io.py. */
#include <stdlib.h> /* strtod */

#include "common.h"

MODULE(io)

/* What scan_obj_plain found (io._SCAN_READ, _SCAN_NOT_PLAIN, _SCAN_UNSURE). */
enum { SCAN_READ = 0, SCAN_NOT_PLAIN = 1, SCAN_UNSURE = 2 };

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
EXPORT idx_t scan_obj_plain_count(const uint8_t *data, idx_t n, idx_t *counts) {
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
EXPORT idx_t scan_obj_plain_read(const uint8_t *data, idx_t n, idx_t n_v, idx_t n_f,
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
                if (digits == 0 || !exact) return SCAN_UNSURE;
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
