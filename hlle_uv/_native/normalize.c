/* Loops of hlle_uv/normalize.py. */
#include "common.h"

/* Akl and Toussaint's octagon: the points strictly inside it are no hull
 * corners, and on a big layout nearly all points are inside, so the hull's
 * sweeps see few of them. */
LOOP void outside_octagon(const double *points, idx_t n, uint8_t *keep) {
    idx_t corners[8] = {0};
    double best[8];
    for (int k = 0; k < 8; k++) best[k] = -INFINITY;
    for (idx_t i = 0; i < n; i++) {
        double x = points[2 * i], y = points[2 * i + 1];
        /* Directions at multiples of 45 degrees, counter-clockwise. */
        double reach[8] = {x, x + y, y, y - x, -x, -x - y, -y, x - y};
        for (int k = 0; k < 8; k++) {
            if (reach[k] > best[k]) {
                best[k] = reach[k];
                corners[k] = i;
            }
        }
    }
    for (idx_t i = 0; i < n; i++) {
        double x = points[2 * i], y = points[2 * i + 1];
        int inside = 1;
        for (int k = 0; k < 8; k++) {
            idx_t a = corners[k], b = corners[(k + 1) % 8];
            double ex = points[2 * b] - points[2 * a];
            double ey = points[2 * b + 1] - points[2 * a + 1];
            if (ex == 0.0 && ey == 0.0) continue; /* two directions share an extreme: no side here */
            if (ex * (y - points[2 * a + 1]) - ey * (x - points[2 * a]) <= 0.0) {
                inside = 0;
                break;
            }
        }
        keep[i] = !inside;
    }
}

/* The chain holds at most 2n entries: each sweep pushes n. */
LOOP idx_t monotone_chain(const double *points, idx_t n, double turn_tol, idx_t *chain) {
    idx_t size = 0;
    for (int sweep = 0; sweep < 2; sweep++) {
        idx_t start = size;
        for (idx_t step = 0; step < n; step++) {
            idx_t i = sweep == 0 ? step : n - 1 - step;
            while (size >= start + 2) {
                idx_t a = chain[size - 2], b = chain[size - 1];
                double ux = points[2 * b] - points[2 * a];
                double uy = points[2 * b + 1] - points[2 * a + 1];
                double vx = points[2 * i] - points[2 * a];
                double vy = points[2 * i + 1] - points[2 * a + 1];
                /* A turn within rounding of a straight line is none, as for
                 * Qhull: the points of a turned grid's side are no corners. */
                if (ux * vy - uy * vx > turn_tol * sqrt((ux * ux + uy * uy) * (vx * vx + vy * vy)))
                    break;
                size--;
            }
            chain[size++] = i;
        }
        size--; /* the sweep's last point starts the next one */
    }
    return size > 0 ? size : 0; /* no points: two pops of an empty chain */
}

/* Half the cross product of each face's UV edges b - a and c - a, into
 * out (m,). */
LOOP void signed_areas(const double *uv, const idx_t *faces, idx_t m, double *out) {
    for (idx_t t = 0; t < m; t++) {
        idx_t a = faces[3 * t], b = faces[3 * t + 1], c = faces[3 * t + 2];
        double u1 = uv[2 * b] - uv[2 * a], v1 = uv[2 * b + 1] - uv[2 * a + 1];
        double u2 = uv[2 * c] - uv[2 * a], v2 = uv[2 * c + 1] - uv[2 * a + 1];
        out[t] = 0.5 * (u1 * v2 - v1 * u2);
    }
}

LOOPS(normalize) = {
    ENTRY(outside_octagon),
    ENTRY(monotone_chain),
    ENTRY(signed_areas),
    END_OF_LOOPS,
};
