/* Loops of hlle_uv/sampling.py. */
#include "common.h"

/* The run's nearest closeness is kept, not read back through best: a load
 * less in the chain from one key to the next. */
LOOP idx_t first_nearest(const idx_t *restrict key, const double *restrict closeness, idx_t n,
                         idx_t *restrict out) {
    if (n == 0) return 0;
    idx_t runs = 0, best = 0;
    double nearest = closeness[0];
    for (idx_t i = 1; i < n; i++) {
        double c = closeness[i];
        if (key[i] != key[i - 1]) {
            out[runs++] = best;
            best = i;
            nearest = c;
        } else if (c < nearest) {
            best = i;
            nearest = c;
        }
    }
    out[runs++] = best;
    return runs;
}

/* (int64)floor(x / spacing), the cell numpy's floor of the same quotient
 * gives, without a call of libm's floor (which this build, for any x86-64,
 * does not inline): truncated, then one down where that rounded up.  Where
 * the quotient does not fit (or is NaN), the truncation's INT64_MIN, as
 * the conversion of its floor gives. */
static inline idx_t cell_of(double x, double spacing) {
    double q = x / spacing;
    idx_t cell = (idx_t)q;
    return cell - ((double)cell > q && cell != INT64_MIN);
}

/* The lowest and highest cell along each axis.  x -> floor(x / spacing) is
 * monotone (a correctly rounded quotient is), so they are the cells of the
 * lowest and highest coordinates: one division per axis instead of one per
 * point.  That holds for finite quotients that fit int64, as the mesh's
 * are by far; a NaN or an overflow would give other (equally meaningless)
 * bounds than the cells' own. */
LOOP void cell_bounds(const double *restrict points, idx_t n, double spacing,
                      idx_t *restrict low, idx_t *restrict high) {
    double least[3] = {points[0], points[1], points[2]};
    double most[3] = {points[0], points[1], points[2]};
    for (idx_t i = 1; i < n; i++) {
        for (int k = 0; k < 3; k++) {
            double x = points[3 * i + k];
            least[k] = x < least[k] ? x : least[k];
            most[k] = x > most[k] ? x : most[k];
        }
    }
    for (int k = 0; k < 3; k++) {
        idx_t a = cell_of(least[k], spacing), b = cell_of(most[k], spacing);
        low[k] = a < b ? a : b;  /* the other way round for a negative spacing */
        high[k] = a < b ? b : a;
    }
}

LOOP idx_t count_cells(const double *restrict points, idx_t n, double spacing,
                       const idx_t *restrict low, const idx_t *restrict extent,
                       uint8_t *restrict occupied) {
    idx_t count = 0;
    for (idx_t i = 0; i < n; i++) {
        idx_t key = 0;
        for (int k = 0; k < 3; k++)
            key = key * extent[k] + (cell_of(points[3 * i + k], spacing) - low[k]);
        if (!occupied[key]) {
            occupied[key] = 1;
            count++;
        }
    }
    return count;
}

LOOPS(sampling) = {
    ENTRY(first_nearest),
    ENTRY(cell_bounds),
    ENTRY(count_cells),
    END_OF_LOOPS,
};
