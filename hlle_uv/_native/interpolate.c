/* Loops of hlle_uv/interpolate.py. */
#include "common.h"

/* Summed in column order, as scipy's product sums a row.  Column indices
 * are int32: scipy's, read in place (they are below n, so an int64 matrix
 * converts losslessly once per extension).  Unrolled, so that more of the
 * loads and products overlap the chain of additions (GCC does not unroll
 * at -O3 by itself). */
static inline double row_product(const idx_t *indptr, const int32_t *indices,
                                 const double *data, const double *work, idx_t row) {
    double total = 0.0;
#if defined(__GNUC__)
#pragma GCC unroll 4
#endif
    for (idx_t k = indptr[row]; k < indptr[row + 1]; k++) total += data[k] * work[indices[k]];
    return total;
}

/* scipy's cg, step for step.  scratch is (4, r): residual, preconditioned
 * residual, direction, product.  Returns 1 when converged. */
LOOP int64_t masked_conjugate_gradient(const idx_t *indptr, const int32_t *indices,
                                       const double *data, const idx_t *rows, idx_t r,
                                       const double *b, double *x, const double *diagonal,
                                       double rtol, idx_t max_iter, double *work,
                                       double *scratch) {
    double *residual = scratch, *scaled = scratch + r, *direction = scratch + 2 * r;
    double *product = scratch + 3 * r;
    for (idx_t i = 0; i < r; i++) work[rows[i]] = x[i];
    double bound = 0.0;
    for (idx_t i = 0; i < r; i++) {
        residual[i] = b[i] - row_product(indptr, indices, data, work, rows[i]);
        bound += b[i] * b[i];
    }
    bound = rtol * sqrt(bound);
    if (bound == 0.0) {
        for (idx_t i = 0; i < r; i++) x[i] = 0.0;
        return 1;
    }
    double rho_previous = 1.0;
    for (idx_t iteration = 0; iteration < max_iter; iteration++) {
        double norm = 0.0, rho = 0.0;
        for (idx_t i = 0; i < r; i++) {
            norm += residual[i] * residual[i];
            scaled[i] = residual[i] / diagonal[i];
            rho += residual[i] * scaled[i];
        }
        if (sqrt(norm) < bound) return 1;
        double beta = iteration > 0 ? rho / rho_previous : 0.0;
        for (idx_t i = 0; i < r; i++) {
            direction[i] = iteration > 0 ? scaled[i] + beta * direction[i] : scaled[i];
            work[rows[i]] = direction[i];
        }
        double curvature = 0.0;
        for (idx_t i = 0; i < r; i++) {
            product[i] = row_product(indptr, indices, data, work, rows[i]);
            curvature += direction[i] * product[i];
        }
        double alpha = rho / curvature;
        for (idx_t i = 0; i < r; i++) {
            x[i] += alpha * direction[i];
            residual[i] -= alpha * product[i];
        }
        rho_previous = rho;
    }
    double norm = 0.0;
    for (idx_t i = 0; i < r; i++) norm += residual[i] * residual[i];
    return sqrt(norm) < bound;
}

LOOPS(interpolate) = {
    ENTRY(masked_conjugate_gradient),
    END_OF_LOOPS,
};
