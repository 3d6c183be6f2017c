/* Loops of hlle_uv/metrics.py. */
#include "common.h"

/* Term for term the numpy whole-array formulas (a test compares the two);
 * a triangle without 3D area divides by zero into nan/inf as they do.
 * out is (5, m): sigma1, sigma2, det, 3D area, signed UV area. */
LOOP void singular_values(const double *vertices, const idx_t *faces, idx_t m,
                          const double *tuv, double *out) {
    for (idx_t t = 0; t < m; t++) {
        vec3 e1 = edge3(vertices, faces[3 * t], faces[3 * t + 1]);
        vec3 e2 = edge3(vertices, faces[3 * t], faces[3 * t + 2]);
        double nlen = norm3(cross3(e1, e2));
        double l1 = norm3(e1);
        const double *c = tuv + 6 * t;
        double d1u = c[2] - c[0], d1v = c[3] - c[1];
        double d2u = c[4] - c[0], d2v = c[5] - c[1];
        /* Orthonormal frame of the triangle's plane: x along e1, y = n x x,
         * so the 3D triangle is counter-clockwise in its frame (the face
         * order defines the orientation) and lies at q0 = 0, q1 = (l1, 0),
         * q2 = (p, q).  J @ [[l1, p], [0, q]] = [d1 d2]  =>  J = [d1 d2] @ inv(Q). */
        double p = dot3(e1, e2) / l1;
        double q = nlen / l1;
        double j00 = d1u / l1;
        double j10 = d1v / l1;
        double j01 = (d2u - p * j00) / q;
        double j11 = (d2v - p * j10) / q;
        /* Closed-form SVD of a 2x2 matrix: J = similarity + anti-similarity,
         * s1 = r1 + r2, s2 = |r1 - r2|, det = r1^2 - r2^2 (Blinn's decomposition). */
        double similarity = hypot(0.5 * (j00 + j11), 0.5 * (j10 - j01));
        double anti = hypot(0.5 * (j00 - j11), 0.5 * (j10 + j01));
        out[t] = similarity + anti;
        out[m + t] = fabs(similarity - anti);
        out[2 * m + t] = j00 * j11 - j01 * j10;
        out[3 * m + t] = 0.5 * nlen;
        out[4 * m + t] = 0.5 * (d1u * d2v - d1v * d2u);
    }
}

/* Corner 0 of every face first, then corner 1, then 2: the order of a
 * bincount over the corner columns (the whole-array formula). */
LOOP void angle_sums(const double *uv, const idx_t *faces, idx_t m, double *total) {
    for (int k = 0; k < 3; k++) {
        int i = (k + 1) % 3, j = (k + 2) % 3;
        for (idx_t f = 0; f < m; f++) {
            idx_t a = faces[3 * f + k], b = faces[3 * f + i], c = faces[3 * f + j];
            double au = uv[2 * b] - uv[2 * a], av = uv[2 * b + 1] - uv[2 * a + 1];
            double bu = uv[2 * c] - uv[2 * a], bv = uv[2 * c + 1] - uv[2 * a + 1];
            total[a] += atan2(au * bv - av * bu, au * bu + av * bv);
        }
    }
}

LOOPS(metrics) = {
    ENTRY(singular_values),
    ENTRY(angle_sums),
    END_OF_LOOPS,
};
