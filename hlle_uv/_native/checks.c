/* Loops of hlle_uv/checks.py. */
#include "common.h"

/* (a * n + b) * n + c of each face's indices sorted, a <= b <= c, into
 * code (m,): three compare-and-swaps per face in one pass, where np.sort
 * along the rows runs a general sort for every row of three. */
LOOP void sorted_triple_codes(const idx_t *faces, idx_t m, idx_t n, idx_t *code) {
    for (idx_t f = 0; f < m; f++) {
        idx_t a = faces[3 * f], b = faces[3 * f + 1], c = faces[3 * f + 2], swap;
        if (a > b) { swap = a; a = b; b = swap; }
        if (b > c) { swap = b; b = c; c = swap; }
        if (a > b) { swap = a; a = b; b = swap; }
        code[f] = (a * n + b) * n + c;
    }
}

LOOPS(checks) = {
    ENTRY(sorted_triple_codes),
    END_OF_LOOPS,
};
