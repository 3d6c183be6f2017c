/* Loops of hlle_uv/hessian.py. */
#include "common.h"

/* GCC's vectorizer turns the loops of these two, a few to a few dozen terms
 * long, into in-order vector reductions behind alias checks, which on loops
 * this short cost more than they save; the numbers are the same either way,
 * so it is off here. */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC push_options
#pragma GCC optimize("no-tree-vectorize")
#endif

/* The design row [1, u, v, u², uv, v²] of one neighbour (as _monomials). */
static inline void quadratic_row(double u, double v, double *row) {
    row[0] = 1.0;
    row[1] = u;
    row[2] = v;
    row[3] = u * u;
    row[4] = u * v;
    row[5] = v * v;
}

/* Each inner product adds its k terms in turn, so a neighbourhood's
 * estimator does not depend on the others in its batch.  columns is (6, k)
 * scratch. */
LOOP void quadratic_directions(const double *t, idx_t g, idx_t k, double *out,
                               double *columns) {
    double row[6];
    for (idx_t r = 0; r < g; r++) {
        const double *tr = t + 2 * k * r;
        for (idx_t i = 0; i < k; i++) {
            quadratic_row(tr[2 * i], tr[2 * i + 1], row);
            for (int c = 0; c < 6; c++) columns[c * k + i] = row[c];
        }
        for (int c = 0; c < 6; c++) {
            double *column = columns + c * k;
            for (int q = 0; q < c; q++) {
                const double *basis = columns + q * k;
                double along = basis[0] * column[0];
                for (idx_t i = 1; i < k; i++) along += basis[i] * column[i];
                for (idx_t i = 0; i < k; i++) column[i] -= along * basis[i];
            }
            double length2 = column[0] * column[0];
            for (idx_t i = 1; i < k; i++) length2 += column[i] * column[i];
            double length = sqrt(length2);
            for (idx_t i = 0; i < k; i++) column[i] /= length;
        }
        for (int c = 0; c < 3; c++)
            for (idx_t i = 0; i < k; i++) out[(3 * r + c) * k + i] = columns[(3 + c) * k + i];
    }
}

/* The Cholesky factorization stops at the first pivot that is not
 * positive (NaN included): that neighbourhood is not cleared. */
LOOP void cleared_fits(const double *t, idx_t g, idx_t k, double threshold, _Bool *cleared) {
    double gram[6][6], low[6][6], row[6];
    for (idx_t r = 0; r < g; r++) {
        const double *tr = t + 2 * k * r;
        for (int a = 0; a < 6; a++)
            for (int b = 0; b < 6; b++) gram[a][b] = 0.0;
        for (idx_t i = 0; i < k; i++) {
            quadratic_row(tr[2 * i], tr[2 * i + 1], row);
            for (int a = 0; a < 6; a++)
                for (int b = a; b < 6; b++) gram[a][b] += row[a] * row[b];
        }
        double frobenius = 0.0;
        for (int a = 0; a < 6; a++) {
            frobenius += gram[a][a] * gram[a][a];
            for (int b = a + 1; b < 6; b++) frobenius += 2.0 * gram[a][b] * gram[a][b];
        }
        double shift = 2.0 * threshold * threshold * sqrt(frobenius);
        _Bool ok = 1;
        for (int j = 0; j < 6; j++) {
            double pivot = gram[j][j] - shift;
            for (int m = 0; m < j; m++) pivot -= low[j][m] * low[j][m];
            if (!(pivot > 0.0)) {
                ok = 0;
                break;
            }
            double root = sqrt(pivot);
            low[j][j] = root;
            for (int i = j + 1; i < 6; i++) {
                double value = gram[j][i];
                for (int m = 0; m < j; m++) value -= low[i][m] * low[j][m];
                low[i][j] = value / root;
            }
        }
        cleared[r] = ok;
    }
}

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC pop_options
#endif

/* numpy's pairwise summation of values[:n] for n <= 128 (its reduction
 * along a contiguous axis, PW_BLOCKSIZE = 128): sequential below 8 terms,
 * else eight interleaved partial sums added in pairs, then the rest in
 * turn.  Larger n are summed the same way, which numpy would not. */
static inline double pairwise_sum(const double *values, idx_t n) {
    if (n < 8) {
        double total = 0.0;
        for (idx_t i = 0; i < n; i++) total += values[i];
        return total;
    }
    double r0 = values[0], r1 = values[1], r2 = values[2], r3 = values[3];
    double r4 = values[4], r5 = values[5], r6 = values[6], r7 = values[7];
    idx_t i = 8;
    for (; i < n - n % 8; i += 8) {
        r0 += values[i];
        r1 += values[i + 1];
        r2 += values[i + 2];
        r3 += values[i + 3];
        r4 += values[i + 4];
        r5 += values[i + 5];
        r6 += values[i + 6];
        r7 += values[i + 7];
    }
    double total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7));
    for (; i < n; i++) total += values[i];
    return total;
}

/* Offsets added as _in_frame adds them (x and z first) and the mean square
 * summed as numpy sums it, so the numbers are those of the same numpy
 * formulas to the bit (a test compares them).  squares is (k,) scratch. */
LOOP void frame_coordinates(const double *points, const idx_t *centres, const idx_t *idx,
                            idx_t g, idx_t k, const double *frames, double *out,
                            double *squares) {
    for (idx_t r = 0; r < g; r++) {
        idx_t c = centres[r];
        const double *frame = frames + 6 * r;
        double *o = out + 2 * k * r;
        for (idx_t j = 0; j < k; j++) {
            vec3 e = edge3(points, c, idx[k * r + j]);
            for (int axis = 0; axis < 2; axis++) {
                double along = e.x * frame[3 * axis];
                along += e.z * frame[3 * axis + 2];
                along += e.y * frame[3 * axis + 1];
                o[2 * j + axis] = along;
            }
            squares[j] = o[2 * j] * o[2 * j] + o[2 * j + 1] * o[2 * j + 1];
        }
        double scale = sqrt(pairwise_sum(squares, k) / (double)k);
        if (scale == 0.0) scale = 1.0;
        for (idx_t j = 0; j < k; j++) {
            o[2 * j] /= scale;
            o[2 * j + 1] /= scale;
        }
    }
}

/* Rows src_rows of the source CSR copied into rows dst_rows of dst, whose
 * row starts dst_indptr are final; the rows' lengths agree. */
LOOP void scatter_rows(idx_t *dst, const idx_t *dst_indptr, const idx_t *dst_rows,
                       const idx_t *src_indptr, const idx_t *src_indices,
                       const idx_t *src_rows, idx_t count) {
    for (idx_t r = 0; r < count; r++) {
        const idx_t *from = src_indices + src_indptr[src_rows[r]];
        idx_t *to = dst + dst_indptr[dst_rows[r]];
        idx_t length = src_indptr[src_rows[r] + 1] - src_indptr[src_rows[r]];
        for (idx_t i = 0; i < length; i++) to[i] = from[i];
    }
}

LOOPS(hessian) = {
    ENTRY(quadratic_directions),
    ENTRY(cleared_fits),
    ENTRY(frame_coordinates),
    ENTRY(scatter_rows),
    END_OF_LOOPS,
};
