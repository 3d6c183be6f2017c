/* Loops of hlle_uv/raster.py. */
#include "common.h"

/* Edge a-b, lower endpoint first.  A horizontal edge is never active (its
 * half-open row range is empty); a zero slope keeps it finite. */
typedef struct { double x0, y0, y1, slope; } edge;

static inline edge canonical_edge(double xa, double ya, double xb, double yb) {
    if (yb < ya) {
        double x = xa, y = ya;
        xa = xb; ya = yb; xb = x; yb = y;
    }
    double dy = yb - ya;
    edge e = {xa, ya, yb, dy > 0 ? (xb - xa) / dy : 0.0};
    return e;
}

/* ceil(x) clipped to [0, res], also for x = ±inf; 0 for a NaN, which must
 * never become an index. */
static inline idx_t texel_index(double x, idx_t res) {
    if (x >= (double)res) return res;
    if (x > 0.0) return (idx_t)ceil(x);
    return 0;
}

/* Python's min and max: the first argument unless the second is strictly
 * beyond it, so a NaN crossing (from an overflowing slope) leaves a span
 * as it was. */
static inline double min2(double a, double b) { return b < a ? b : a; }
static inline double max2(double a, double b) { return b > a ? b : a; }

/* Where the centre line y = rowf crosses the edge, if it does, widens the
 * span [left, right). */
static inline void cross(edge e, double rowf, double *left, double *right) {
    if (e.y0 <= rowf && rowf < e.y1) {
        double xs = e.x0 + (rowf - e.y0) * e.slope;
        *left = min2(*left, xs);
        *right = max2(*right, xs);
    }
}

/* One loop over the triangles and their rows, rather than numpy passes
 * per row offset: no temporary per triangle or per row. */
LOOP void add_spans(const double *tri, idx_t m, idx_t res, int32_t *diff) {
    idx_t width = res + 1;
    double scale = (double)res;
    for (idx_t t = 0; t < m; t++) {
        /* Each corner is converted on its own, so corners shared by
         * adjacent triangles stay bit-identical. */
        const double *c = tri + 6 * t;
        double x0 = c[0] * scale - 0.5, y0 = c[1] * scale - 0.5;
        double x1 = c[2] * scale - 0.5, y1 = c[3] * scale - 0.5;
        double x2 = c[4] * scale - 0.5, y2 = c[5] * scale - 0.5;
        if (!(isfinite(x0) && isfinite(y0) && isfinite(x1) && isfinite(y1)
              && isfinite(x2) && isfinite(y2)))
            continue;
        idx_t row0 = texel_index(min2(min2(y0, y1), y2), res);
        idx_t row1 = texel_index(max2(max2(y0, y1), y2), res);
        if (row1 <= row0) continue;
        edge e0 = canonical_edge(x0, y0, x1, y1);
        edge e1 = canonical_edge(x1, y1, x2, y2);
        edge e2 = canonical_edge(x2, y2, x0, y0);
        for (idx_t row = row0; row < row1; row++) {
            double rowf = (double)row, left = INFINITY, right = -INFINITY;
            cross(e0, rowf, &left, &right);
            cross(e1, rowf, &left, &right);
            cross(e2, rowf, &left, &right);
            idx_t c0 = texel_index(left, res), c1 = texel_index(right, res);
            if (c1 > c0) {
                diff[row * width + c0] += 1;
                diff[row * width + c1] -= 1;
            }
        }
    }
}

LOOPS(raster) = {
    ENTRY(add_spans),
    END_OF_LOOPS,
};
