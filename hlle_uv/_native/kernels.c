/* Loops of hlle_uv/kernels.py: the refinement's per-triangle energies,
 * gradients, step bounds and Newton stencils, and its multigrid smoother.
 *
 * The stretch stage is chaotic under rounding (one ulp anywhere changes the
 * final map), so every expression keeps one fixed grouping and order, that
 * of Python's left-to-right evaluation of a * b * c and a + b + c, its
 * max(a, b) (a unless b > a, so a NaN first argument stays), and the
 * triangles, rows and scatters in index order: each loop's numbers are
 * then the same to the bit on every CPU. */
#include <string.h>

#include "common.h"

/* Python's max(a, b). */
static inline double max_of(double a, double b) { return b > a ? b : a; }

/* keep ? x : -x without a branch (negation flips the sign bit), for a
 * condition no predictor can guess: as a branch it would be mispredicted
 * for a large share of the triangles of safe_step's loop. */
static inline double negated_unless(int keep, double x) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    bits ^= (uint64_t)(keep == 0) << 63;
    memcpy(&x, &bits, sizeof x);
    return x;
}

typedef struct { double j00, j01, j10, j11; } jacobian;

/* Edges b - a and c - a of a triangle in the plane, (u, v) each. */
static inline void uv_edges(const double *uv, idx_t a, idx_t b, idx_t c,
                            double *p1u, double *p1v, double *p2u, double *p2v) {
    *p1u = uv[2 * b] - uv[2 * a];
    *p1v = uv[2 * b + 1] - uv[2 * a + 1];
    *p2u = uv[2 * c] - uv[2 * a];
    *p2v = uv[2 * c + 1] - uv[2 * a + 1];
}

/* J = U B of triangle t, B's entries b00, b01, b10, b11 in the rows of
 * inverse_edges (4, m). */
static inline jacobian jacobian_of(const double *uv, const double *inverse_edges, idx_t m,
                                   const idx_t *faces, idx_t t) {
    double p1u, p1v, p2u, p2v;
    uv_edges(uv, faces[3 * t], faces[3 * t + 1], faces[3 * t + 2], &p1u, &p1v, &p2u, &p2v);
    double b00 = inverse_edges[t], b01 = inverse_edges[m + t];
    double b10 = inverse_edges[2 * m + t], b11 = inverse_edges[3 * m + t];
    jacobian j = {p1u * b00 + p2u * b10, p1u * b01 + p2u * b11,
                  p1v * b00 + p2v * b10, p1v * b01 + p2v * b11};
    return j;
}

static inline double frobenius2(jacobian j) {
    return j.j00 * j.j00 + j.j01 * j.j01 + j.j10 * j.j10 + j.j11 * j.j11;
}

/* dF/dU = dF/dJ Bᵀ, dF/dJ = a J + c cof(J), whose columns belong to the
 * edges b - a and c - a; the corners' updates in the fixed order b, c, a,
 * which matters where a degenerate face repeats a corner. */
static inline void scatter_gradient(double *gradient, const double *inverse_edges, idx_t m,
                                    const idx_t *faces, idx_t t, jacobian j, double a, double c) {
    double g00 = a * j.j00 + c * j.j11, g01 = a * j.j01 - c * j.j10;
    double g10 = a * j.j10 - c * j.j01, g11 = a * j.j11 + c * j.j00;
    double b00 = inverse_edges[t], b01 = inverse_edges[m + t];
    double b10 = inverse_edges[2 * m + t], b11 = inverse_edges[3 * m + t];
    double e1u = g00 * b00 + g01 * b01, e1v = g10 * b00 + g11 * b01;
    double e2u = g00 * b10 + g01 * b11, e2v = g10 * b10 + g11 * b11;
    idx_t ia = faces[3 * t], ib = faces[3 * t + 1], ic = faces[3 * t + 2];
    gradient[2 * ib] += e1u;
    gradient[2 * ib + 1] += e1v;
    gradient[2 * ic] += e2u;
    gradient[2 * ic + 1] += e2v;
    gradient[2 * ia] -= e1u + e2u;
    gradient[2 * ia + 1] -= e1v + e2v;
}

static inline void clear(double *array, idx_t size) {
    for (idx_t i = 0; i < size; i++) array[i] = 0.0;
}

/* A zero determinant of a weighted triangle (positive = 0) divides by zero
 * to inf or NaN, which the sums carry: IEEE division, no error raised. */
LOOP void stretch_sums(const double *uv, const idx_t *faces, idx_t m, const double *inverse_edges,
                       const double *weights, int64_t positive, double *sums) {
    double q = 0.0, s = 0.0;
    for (idx_t t = 0; t < m; t++) {
        jacobian j = jacobian_of(uv, inverse_edges, m, faces, t);
        double det = j.j00 * j.j11 - j.j01 * j.j10;
        double w = weights[t];
        if (w > 0.0) {
            if (positive && !(det > 0.0)) {
                sums[0] = INFINITY;
                sums[1] = 0.0;
                return;
            }
        } else {
            det = 1.0;
        }
        q += w * frobenius2(j) / (det * det);
        s += w * det;
    }
    sums[0] = 0.5 * q;
    sums[1] = s;
}

LOOP double untangle_energy(const double *uv, idx_t n, const idx_t *faces, idx_t m,
                            const double *inverse_edges, const double *weights, double eps,
                            double theta, double *gradient) {
    clear(gradient, 2 * n);
    double energy = 0.0;
    for (idx_t t = 0; t < m; t++) {
        jacobian j = jacobian_of(uv, inverse_edges, m, faces, t);
        double det = j.j00 * j.j11 - j.j01 * j.j10;
        double root = sqrt(eps * eps + det * det);
        double chi = det >= 0.0 ? 0.5 * (det + root) : 0.5 * eps * eps / (root - det);
        double frob = frobenius2(j);
        double f = ((1.0 - theta) * frob + theta * (det * det + 1.0)) / chi;
        double w = weights[t];
        energy += w * f;
        double a = w * (1.0 - theta) * 2.0 / chi;
        double c = w * (theta * 2.0 * det / chi - f / root);
        scatter_gradient(gradient, inverse_edges, m, faces, t, j, a, c);
    }
    return energy;
}

LOOP double symmetric_dirichlet_energy(const double *uv, idx_t n, const idx_t *faces, idx_t m,
                                       const double *inverse_edges, const double *weights,
                                       double *gradient) {
    clear(gradient, 2 * n);
    double energy = 0.0;
    for (idx_t t = 0; t < m; t++) {
        jacobian j = jacobian_of(uv, inverse_edges, m, faces, t);
        double w = weights[t];
        double det = j.j00 * j.j11 - j.j01 * j.j10;
        if (w > 0.0) {
            if (!(det > 0.0)) return INFINITY;
        } else {
            det = 1.0;
        }
        double frob = frobenius2(j);
        double inv_d2 = 1.0 / (det * det);
        energy += w * frob * (1.0 + inv_d2);
        double a = w * 2.0 * (1.0 + inv_d2);
        double c = w * (-2.0 * frob * inv_d2 / det);
        scatter_gradient(gradient, inverse_edges, m, faces, t, j, a, c);
    }
    return energy;
}

LOOP void stretch_gradient(const double *uv, idx_t n, const idx_t *faces, idx_t m,
                           const double *inverse_edges, const double *weights, double q,
                           double s, double *gradient) {
    clear(gradient, 2 * n);
    for (idx_t t = 0; t < m; t++) {
        jacobian j = jacobian_of(uv, inverse_edges, m, faces, t);
        double w = weights[t];
        double det = w > 0.0 ? j.j00 * j.j11 - j.j01 * j.j10 : 1.0;
        double frob = frobenius2(j);
        double inv_det2 = 1.0 / (det * det);
        double a = w * s * inv_det2;
        double c = w * (q - s * frob * inv_det2 / det);
        scatter_gradient(gradient, inverse_edges, m, faces, t, j, a, c);
    }
}

LOOP double safe_step(const double *uv, const double *direction, const idx_t *faces, idx_t m,
                      const double *weights) {
    double best = INFINITY;
    for (idx_t t = 0; t < m; t++) {
        if (!(weights[t] > 0.0)) continue;
        idx_t ia = faces[3 * t], ib = faces[3 * t + 1], ic = faces[3 * t + 2];
        double p1u, p1v, p2u, p2v, q1u, q1v, q2u, q2v;
        uv_edges(uv, ia, ib, ic, &p1u, &p1v, &p2u, &p2v);
        uv_edges(direction, ia, ib, ic, &q1u, &q1v, &q2u, &q2v);
        double a = q1u * q2v - q1v * q2u;
        double b = p1u * q2v + q1u * p2v - p1v * q2u - q1v * p2u;
        double c = p1u * p2v - p1v * p2u;
        double disc = b * b - 4.0 * a * c;
        if (!(disc >= 0.0)) continue;
        double root = sqrt(disc);
        /* Numerically stable pair of roots; a == 0 leaves the linear root. */
        double half = -0.5 * (b + negated_unless(b >= 0.0, root));
        /* The signs of the roots are as unpredictable: gcc turns these
         * selections into minsd and a mask. */
        if (half != 0.0) {
            double r = c / half, lower = r < best ? r : best;
            best = r > 0.0 ? lower : best;
        }
        if (a != 0.0) {
            double r = half / a, lower = r < best ? r : best;
            best = r > 0.0 ? lower : best;
        }
    }
    return best;
}

/* Length and direction of (x, y); (1, 0) for the zero vector. */
static inline double unit(double x, double y, double *cos_out, double *sin_out) {
    double norm = hypot(x, y);
    if (norm > 0.0) {
        *cos_out = x / norm;
        *sin_out = y / norm;
    } else {
        *cos_out = 1.0;
        *sin_out = 0.0;
    }
    return norm;
}

static inline void add_outer(double lam, double x, double y, double *h) {
    h[0] += lam * x * x;
    h[1] += lam * x * y;
    h[2] += lam * y * y;
}

/* Closed form of the clipped Hessian's u-u and v-v parts (docs/algorithm.md
 * §5), see the wrapper's docstring.  The eigenvectors' angle
 * θ = atan2(m12, half_gap) / 2 comes from the half-angle formulas, each in
 * the form that does not cancel: cos θ ≥ 0, and sin θ takes the sign of m12
 * (of -0.0 too, as atan2 reads it). */
static inline void blocks(double j00, double j01, double j10, double j11, double f_a, double f_d,
                          double f_ad, double f_dd, double w, double *uu, double *vv) {
    const double half_root = sqrt(0.5);
    double cos_c, sin_c, cos_a, sin_a;
    /* Coordinates in the orthonormal basis of 2×2 matrices: two
     * similarities (eigenvalue +1 of the Hessian of det J), two reflections
     * (-1). */
    double c = unit(half_root * (j00 + j11), half_root * (j01 - j10), &cos_c, &sin_c);
    double r = unit(half_root * (j00 - j11), half_root * (j01 + j10), &cos_a, &sin_a);
    double m11 = 2.0 * f_a + f_d + (4.0 * f_ad + f_dd) * c * c;
    double m22 = 2.0 * f_a - f_d + (f_dd - 4.0 * f_ad) * r * r;
    double m12 = -f_dd * c * r;
    double mean = 0.5 * (m11 + m22), half_gap = 0.5 * (m11 - m22);
    double radius = hypot(half_gap, m12);
    double cos_t, sin_t;
    if (radius > 0.0) {
        double cos_2t = half_gap / radius, sin_2t = m12 / radius;
        if (cos_2t >= 0.0) {
            cos_t = sqrt(0.5 * (1.0 + cos_2t));
            sin_t = 0.5 * sin_2t / cos_t;
        } else {
            sin_t = sqrt(0.5 * (1.0 - cos_2t));
            if (copysign(1.0, m12) < 0.0) sin_t = -sin_t;
            cos_t = 0.5 * sin_2t / sin_t;
        }
    } else {
        cos_t = 1.0;
        sin_t = 0.0;
    }
    /* Clipped, weighted, and halved: every u or v part has length 1/√2. */
    double lam1 = 0.5 * w * max_of(mean + radius, 0.0);
    double lam2 = 0.5 * w * max_of(mean - radius, 0.0);
    double lam3 = 0.5 * w * max_of(2.0 * f_a + f_d, 0.0);
    double lam4 = 0.5 * w * max_of(2.0 * f_a - f_d, 0.0);
    /* u parts: e(C) and e(A) for the similarity and reflection directions,
     * their right-angle turns for the perpendicular ones. */
    add_outer(lam1, cos_t * cos_c + sin_t * cos_a, cos_t * sin_c + sin_t * sin_a, uu);
    add_outer(lam2, cos_t * cos_a - sin_t * cos_c, cos_t * sin_a - sin_t * sin_c, uu);
    add_outer(lam3, -sin_c, cos_c, uu);
    add_outer(lam4, -sin_a, cos_a, uu);
    /* v parts: e(C) turned left for the similarity direction, e(A) turned
     * right for the reflection one. */
    add_outer(lam1, sin_t * sin_a - cos_t * sin_c, cos_t * cos_c - sin_t * cos_a, vv);
    add_outer(lam2, cos_t * sin_a + sin_t * sin_c, -cos_t * cos_a - sin_t * cos_c, vv);
    add_outer(lam3, -cos_c, -sin_c, vv);
    add_outer(lam4, cos_a, sin_a, vv);
}

LOOP void coordinate_blocks(double j00, double j01, double j10, double j11, double f_a,
                            double f_d, double f_ad, double f_dd, double w, double *uu_vv) {
    blocks(j00, j01, j10, j11, f_a, f_d, f_ad, f_dd, w, uu_vv, uu_vv + 3);
}

/* The corner block Gᵀ H G, where G = d(row of J)/d(corner values) =
 * [[g00, g01, g02], [g10, g11, g12]]: (Gᵀ H G)_ij = g0i (h00 g0j + h01 g1j)
 * + g1i (h01 g0j + h11 g1j).  Stored as its three off-diagonal entries,
 * each at the position of the corner opposite its edge, then its diagonal,
 * at out[i * m] for entry i. */
static inline void stencil(const double *h, double g00, double g01, double g02, double g10,
                           double g11, double g12, double *out, idx_t m) {
    double a0 = h[0] * g00 + h[1] * g10, a1 = h[0] * g01 + h[1] * g11, a2 = h[0] * g02 + h[1] * g12;
    double c0 = h[1] * g00 + h[2] * g10, c1 = h[1] * g01 + h[2] * g11, c2 = h[1] * g02 + h[2] * g12;
    out[0] = g01 * a2 + g11 * c2;
    out[m] = g02 * a0 + g12 * c0;
    out[2 * m] = g00 * a1 + g10 * c1;
    out[3 * m] = g00 * a0 + g10 * c0;
    out[4 * m] = g01 * a1 + g11 * c1;
    out[5 * m] = g02 * a2 + g12 * c2;
}

/* A zero determinant of a weighted triangle divides by zero to inf or NaN,
 * which the stencils carry: IEEE division, no error raised. */
LOOP void stencils(const double *uv, const idx_t *faces, idx_t m, const double *inverse_edges,
                   const double *weights, int64_t kind, double mu, double *out) {
    for (idx_t t = 0; t < m; t++) {
        jacobian j = jacobian_of(uv, inverse_edges, m, faces, t);
        double w = weights[t];
        double a = frobenius2(j);
        double d = w > 0.0 ? j.j00 * j.j11 - j.j01 * j.j10 : 1.0;
        double inv_d = 1.0 / d;
        double inv_d2 = inv_d * inv_d;
        double f_a, f_d, f_ad, f_dd;
        if (kind == 0) {
            f_a = 0.5 * inv_d2;
            f_d = mu - a * inv_d2 * inv_d;
            f_ad = -inv_d2 * inv_d;
            f_dd = 3.0 * a * inv_d2 * inv_d2;
        } else {
            f_a = 1.0 + inv_d2;
            f_d = -2.0 * a * inv_d2 * inv_d;
            f_ad = -2.0 * inv_d2 * inv_d;
            f_dd = 6.0 * a * inv_d2 * inv_d2;
        }
        double h_u[3] = {0.0, 0.0, 0.0}, h_v[3] = {0.0, 0.0, 0.0};
        blocks(j.j00, j.j01, j.j10, j.j11, f_a, f_d, f_ad, f_dd, w, h_u, h_v);
        double b00 = inverse_edges[t], b01 = inverse_edges[m + t];
        double b10 = inverse_edges[2 * m + t], b11 = inverse_edges[3 * m + t];
        stencil(h_u, -b00 - b10, b00, b10, -b01 - b11, b01, b11, out + t, m);
        stencil(h_v, -b00 - b10, b00, b10, -b01 - b11, b01, b11, out + 6 * m + t, m);
    }
}

/* A nearly collinear triangle can keep a nonzero area through rounding and
 * still have e2·y == 0: its 1/e11 is inf (IEEE division, no error
 * raised). */
LOOP void reference_frames(const double *vertices, const idx_t *faces, idx_t m,
                           double *inverse_edges, double *area) {
    for (idx_t t = 0; t < m; t++) {
        idx_t a = faces[3 * t];
        vec3 e1 = edge3(vertices, a, faces[3 * t + 1]);
        vec3 e2 = edge3(vertices, a, faces[3 * t + 2]);
        double l1 = norm3(e1);
        vec3 normal = cross3(e1, e2);
        double twice_area = norm3(normal);
        double e00, e01, e11;
        if (l1 > 0.0 && twice_area > 0.0) {
            vec3 x = {e1.x / l1, e1.y / l1, e1.z / l1};
            vec3 n = {normal.x / twice_area, normal.y / twice_area, normal.z / twice_area};
            vec3 y = cross3(n, x);
            e00 = l1;
            e01 = dot3(e2, x);
            e11 = dot3(e2, y);
            area[t] = 0.5 * twice_area;
        } else {
            e00 = 1.0;
            e01 = 0.0;
            e11 = 1.0;
            area[t] = 0.0;
        }
        inverse_edges[t] = 1.0 / e00;
        inverse_edges[m + t] = -e01 / (e00 * e11);
        inverse_edges[2 * m + t] = 0.0;
        inverse_edges[3 * m + t] = 1.0 / e11;
    }
}

LOOP void cotangents(const double *vertices, const idx_t *faces, idx_t m, double *out) {
    for (idx_t t = 0; t < m; t++) {
        for (int k = 0; k < 3; k++) {
            idx_t o = faces[3 * t + k];
            vec3 a = edge3(vertices, o, faces[3 * t + (k + 1) % 3]);
            vec3 b = edge3(vertices, o, faces[3 * t + (k + 2) % 3]);
            out[3 * t + k] = dot3(a, b) / max_of(norm3(cross3(a, b)), 1e-300);
        }
    }
}

LOOP void determinants(const double *uv, const idx_t *faces, idx_t m, const double *inverse_edges,
                       double *out) {
    for (idx_t t = 0; t < m; t++) {
        jacobian j = jacobian_of(uv, inverse_edges, m, faces, t);
        out[t] = j.j00 * j.j11 - j.j01 * j.j10;
    }
}

/* gram (3, 3) and rhs (3,) arrive zeroed. */
LOOP void edge_metric_equations(const double *coords, const double *vertices, const idx_t *edges,
                                idx_t n_edges, double *gram, double *rhs) {
    for (idx_t e = 0; e < n_edges; e++) {
        idx_t a = edges[2 * e], b = edges[2 * e + 1];
        double length2 = 0.0;
        for (int k = 0; k < 3; k++) {
            double diff = vertices[3 * a + k] - vertices[3 * b + k];
            length2 += diff * diff;
        }
        if (!(length2 > 0.0)) continue;
        double dx = coords[2 * a] - coords[2 * b], dy = coords[2 * a + 1] - coords[2 * b + 1];
        double row[3] = {dx * dx / length2, 2.0 * dx * dy / length2, dy * dy / length2};
        for (int i = 0; i < 3; i++) {
            rhs[i] += row[i];
            for (int j = 0; j < 3; j++) gram[3 * i + j] += row[i] * row[j];
        }
    }
}

/* The multigrid levels' CSR matrices have int32 indices (the refinement
 * builds the finest one so, and scipy's products keep them). */
LOOP void gauss_seidel_int32(const int32_t *indptr, const int32_t *indices, const double *data,
                             idx_t n, double *x, const double *b, int64_t forward) {
    idx_t start = forward ? 0 : n - 1, stop = forward ? n : -1, step = forward ? 1 : -1;
    for (idx_t i = start; i != stop; i += step) {
        double rest = 0.0, diag = 0.0;
        for (idx_t k = indptr[i]; k < indptr[i + 1]; k++) {
            idx_t j = indices[k];
            if (j == i)
                diag = data[k];
            else
                rest += data[k] * x[j];
        }
        if (diag != 0.0) x[i] = (b[i] - rest) / diag;
    }
}

LOOP void multiply_add_int32(const int32_t *indptr, const int32_t *indices, const double *data,
                             idx_t n, const double *x, double *out, double sign) {
    for (idx_t i = 0; i < n; i++) {
        double total = 0.0;
        for (idx_t k = indptr[i]; k < indptr[i + 1]; k++) total += data[k] * x[indices[k]];
        out[i] += sign * total;
    }
}

/* The full symmetric matrix's canonical CSR pattern from its upper
 * triangle's (CSC by column, rows ascending, diagonal included, no
 * duplicates): for each entry, the position in the upper triangle's data
 * it takes its value from.  Row r lists first the strictly lower entries
 * (column r of the CSC, mirrored), then the diagonal and upper ones
 * (every CSC column c >= r that holds row r, in column order): ascending
 * columns, as scipy's conversions give them.  cursor (n,) is scratch;
 * indices and source have 2 nnz - n entries. */
LOOP void symmetric_pattern(const idx_t *upper_indptr, const idx_t *upper_rows, idx_t n,
                            idx_t *indptr, idx_t *indices, idx_t *source, idx_t *cursor) {
    for (idx_t r = 0; r <= n; r++) indptr[r] = 0;
    for (idx_t c = 0; c < n; c++)
        for (idx_t k = upper_indptr[c]; k < upper_indptr[c + 1]; k++) {
            idx_t r = upper_rows[k];
            indptr[r + 1]++;                 /* (r, c) in row r */
            if (r < c) indptr[c + 1]++;      /* its mirror (c, r) in row c */
        }
    for (idx_t r = 0; r < n; r++) indptr[r + 1] += indptr[r];
    for (idx_t r = 0; r < n; r++) {
        idx_t at = indptr[r];
        for (idx_t k = upper_indptr[r]; k < upper_indptr[r + 1] && upper_rows[k] < r; k++) {
            indices[at] = upper_rows[k];
            source[at++] = k;
        }
        cursor[r] = at;
    }
    for (idx_t c = 0; c < n; c++)
        for (idx_t k = upper_indptr[c]; k < upper_indptr[c + 1]; k++) {
            idx_t at = cursor[upper_rows[k]]++;
            indices[at] = c;
            source[at] = k;
        }
}

/* One level's CSR matrix as the W-cycle reads it. */
typedef struct {
    const int32_t *indptr, *indices;
    const double *data;
    idx_t rows;
} csr_matrix;

/* The coarsest level's solve, x = pinv(A) b, which Python computes: numpy's
 * own product, as refine.preconditioner._WCycle uses when there is no level to smooth. */
typedef void (*coarse_solve)(const double *b, double *x);

static void w_cycle_level(idx_t level, idx_t levels, const csr_matrix *matrices,
                          const csr_matrix *down, const csr_matrix *up, double *x, const double *b,
                          double *scratch, coarse_solve coarse) {
    const csr_matrix *a = matrices + level;
    idx_t coarse_rows = down[level].rows;
    double *r = scratch, *coarse_b = r + a->rows, *coarse_x = coarse_b + coarse_rows;
    double *deeper = coarse_x + coarse_rows;
    gauss_seidel_int32(a->indptr, a->indices, a->data, a->rows, x, b, 1);
    gauss_seidel_int32(a->indptr, a->indices, a->data, a->rows, x, b, 0);
    memcpy(r, b, (size_t)a->rows * sizeof(double));
    multiply_add_int32(a->indptr, a->indices, a->data, a->rows, x, r, -1.0);
    memset(coarse_b, 0, (size_t)coarse_rows * sizeof(double));
    multiply_add_int32(down[level].indptr, down[level].indices, down[level].data, coarse_rows, r,
                       coarse_b, 1.0);
    if (level == levels - 1) {
        coarse(coarse_b, coarse_x);
    } else {
        memset(coarse_x, 0, (size_t)coarse_rows * sizeof(double));
        w_cycle_level(level + 1, levels, matrices, down, up, coarse_x, coarse_b, deeper, coarse);
        w_cycle_level(level + 1, levels, matrices, down, up, coarse_x, coarse_b, deeper, coarse);
    }
    multiply_add_int32(up[level].indptr, up[level].indices, up[level].data, a->rows, coarse_x, x,
                       1.0);
    gauss_seidel_int32(a->indptr, a->indices, a->data, a->rows, x, b, 1);
    gauss_seidel_int32(a->indptr, a->indices, a->data, a->rows, x, b, 0);
}

/* One W-cycle from x (zero on entry for a preconditioner) for b: the cycle
 * of refine.preconditioner._WCycle, each level's sweeps, residual, restriction, two visits
 * of the next level (one solve on the last) and prolongation, without
 * coming back to Python between them.  scratch holds, level by level, the
 * residual and the next level's right-hand side and correction. */
LOOP void w_cycle(idx_t levels, const csr_matrix *matrices, const csr_matrix *down,
                  const csr_matrix *up, double *x, const double *b, double *scratch,
                  coarse_solve coarse) {
    if (levels > 0) w_cycle_level(0, levels, matrices, down, up, x, b, scratch, coarse);
}

/* Energy, gradient and projected Newton Hessian of an isotropic distortion
 * energy f(σ1, σ2) for the bijective refinement (hlle_uv/scaffold.py).
 *
 * kind 0, stretch: f = (1/σ1² + 1/σ2²)/2 + μ σ1 σ2, whose minimum over the
 *   map's scale is 2 √(μ · stretch_l2²) (Sander's L2 stretch times the
 *   area ratio): minimizing it with μ = 1 minimizes the scale-free stretch;
 * kind 1, symmetric Dirichlet: f = σ1² + σ2² + 1/σ1² + 1/σ2².
 *
 * The Hessian of each triangle is projected onto the positive
 * semi-definite cone through its analytic eigensystem in J = U Σ Vᵀ
 * (Smith, De Goes and Kim 2019): two scaling modes (the 2x2 Hessian in σ),
 * the twist U [0 -1; 1 0] Vᵀ/√2 with eigenvalue (f1 + f2)/(σ1 + σ2) and
 * the flip U [0 1; 1 0] Vᵀ/√2 with (f1 - f2)/(σ1 - σ2), both written
 * without the division so that σ1 = σ2 is exact.  Negative eigenvalues
 * are clipped to zero.
 *
 * hessians (m, 36): each triangle's 6x6 block, row-major, over its local
 * unknowns (u_a, v_a, u_b, v_b, u_c, v_c), times its weight; a triangle
 * of zero weight gets zeros.  gradient (n, 2) is accumulated into (not
 * cleared).  Returns the weighted energy, or inf if a weighted triangle
 * is not positively oriented (nothing is then guaranteed to be written). */
static inline void sigma_terms(int64_t kind, double mu, double s1, double s2, double *f,
                               double *f1, double *f2, double *f11, double *f22, double *f12,
                               double *twist, double *flip) {
    double d = s1 * s2, d3 = d * d * d;
    if (kind == 0) {
        *f = 0.5 * (1.0 / (s1 * s1) + 1.0 / (s2 * s2)) + mu * d;
        *f1 = -1.0 / (s1 * s1 * s1) + mu * s2;
        *f2 = -1.0 / (s2 * s2 * s2) + mu * s1;
        *f11 = 3.0 / (s1 * s1 * s1 * s1);
        *f22 = 3.0 / (s2 * s2 * s2 * s2);
        *f12 = mu;
        *twist = mu - (s1 * s1 - d + s2 * s2) / d3;
        *flip = (s1 * s1 + d + s2 * s2) / d3 - mu;
    } else {
        *f = s1 * s1 + s2 * s2 + 1.0 / (s1 * s1) + 1.0 / (s2 * s2);
        *f1 = 2.0 * s1 - 2.0 / (s1 * s1 * s1);
        *f2 = 2.0 * s2 - 2.0 / (s2 * s2 * s2);
        *f11 = 2.0 + 6.0 / (s1 * s1 * s1 * s1);
        *f22 = 2.0 + 6.0 / (s2 * s2 * s2 * s2);
        *f12 = 0.0;
        *twist = 2.0 - 2.0 * (s1 * s1 - d + s2 * s2) / d3;
        *flip = 2.0 + 2.0 * (s1 * s1 + d + s2 * s2) / d3;
    }
}

/* The local unknowns' vector Gᵀ vec(M) of a matrix M in J's space. */
static inline void to_corners(double m00, double m01, double m10, double m11, double b00,
                              double b01, double b10, double b11, double *q) {
    double e1u = m00 * b00 + m01 * b01, e1v = m10 * b00 + m11 * b01;
    double e2u = m00 * b10 + m01 * b11, e2v = m10 * b10 + m11 * b11;
    q[0] = -(e1u + e2u);
    q[1] = -(e1v + e2v);
    q[2] = e1u;
    q[3] = e1v;
    q[4] = e2u;
    q[5] = e2v;
}

LOOP double newton_terms(const double *uv, const idx_t *faces, idx_t m,
                           const double *inverse_edges, const double *weights, int64_t kind,
                           double mu, double *gradient, double *hessians) {
    double energy = 0.0;
    for (idx_t t = 0; t < m; t++) {
        double *h = hessians + 36 * t;
        for (int k = 0; k < 36; k++) h[k] = 0.0;
        double w = weights[t];
        if (!(w > 0.0)) continue;
        jacobian j = jacobian_of(uv, inverse_edges, m, faces, t);
        double det = j.j00 * j.j11 - j.j01 * j.j10;
        if (!(det > 0.0)) return INFINITY;
        /* J = R(φ) diag(σ1, σ2) R(θ), R(α) the rotation by α. */
        double e = 0.5 * (j.j00 + j.j11), f = 0.5 * (j.j00 - j.j11);
        double g = 0.5 * (j.j10 + j.j01), hh = 0.5 * (j.j10 - j.j01);
        double q = hypot(e, hh), r = hypot(f, g);
        double s1 = q + r, s2 = q - r;
        if (!(s2 > 0.0)) s2 = det / s1;  /* rounding at a near-degenerate J */
        double a1 = atan2(g, f), a2 = atan2(hh, e);
        double theta = 0.5 * (a2 - a1), phi = 0.5 * (a2 + a1);
        double cu = cos(phi), su = sin(phi), cv = cos(theta), sv = sin(theta);
        /* U = [cu -su; su cu], Vᵀ = [cv -sv; sv cv]. */
        double fv, f1, f2, f11, f22, f12, twist, flip;
        sigma_terms(kind, mu, s1, s2, &fv, &f1, &f2, &f11, &f22, &f12, &twist, &flip);
        energy += w * fv;
        double b00 = inverse_edges[t], b01 = inverse_edges[m + t];
        double b10 = inverse_edges[2 * m + t], b11 = inverse_edges[3 * m + t];
        /* Outer products u_i v_jᵀ of U's and V's columns: U e_i e_jᵀ Vᵀ. */
        double u0x = cu, u0y = su, u1x = -su, u1y = cu;    /* U's columns */
        double v0x = cv, v0y = -sv, v1x = sv, v1y = cv;    /* V's columns (rows of Vᵀ) */
        double p00[4] = {u0x * v0x, u0x * v0y, u0y * v0x, u0y * v0y};
        double p11[4] = {u1x * v1x, u1x * v1y, u1y * v1x, u1y * v1y};
        double p01[4] = {u0x * v1x, u0x * v1y, u0y * v1x, u0y * v1y};
        double p10[4] = {u1x * v0x, u1x * v0y, u1y * v0x, u1y * v0y};
        double grad[6], mode[6];
        to_corners(f1 * p00[0] + f2 * p11[0], f1 * p00[1] + f2 * p11[1],
                   f1 * p00[2] + f2 * p11[2], f1 * p00[3] + f2 * p11[3],
                   b00, b01, b10, b11, grad);
        idx_t corner[3] = {faces[3 * t], faces[3 * t + 1], faces[3 * t + 2]};
        for (int c = 0; c < 3; c++) {
            gradient[2 * corner[c]] += w * grad[2 * c];
            gradient[2 * corner[c] + 1] += w * grad[2 * c + 1];
        }
        /* The σ block's eigenvectors (cos, sin) and (-sin, cos). */
        double half_trace = 0.5 * (f11 + f22), half_gap = 0.5 * (f11 - f22);
        double radius = hypot(half_gap, f12);
        double angle = 0.5 * atan2(f12, half_gap);
        double ca = cos(angle), sa = sin(angle);
        double lam[4] = {half_trace + radius, half_trace - radius, twist, flip};
        double r2 = sqrt(0.5);
        for (int k = 0; k < 4; k++) {
            double l = lam[k];
            if (!(l > 0.0)) continue;
            double c0, c1, c2, c3;
            if (k == 0) {
                c0 = ca * p00[0] + sa * p11[0]; c1 = ca * p00[1] + sa * p11[1];
                c2 = ca * p00[2] + sa * p11[2]; c3 = ca * p00[3] + sa * p11[3];
            } else if (k == 1) {
                c0 = -sa * p00[0] + ca * p11[0]; c1 = -sa * p00[1] + ca * p11[1];
                c2 = -sa * p00[2] + ca * p11[2]; c3 = -sa * p00[3] + ca * p11[3];
            } else if (k == 2) {  /* U [0 -1; 1 0] Vᵀ = u1 v0ᵀ - u0 v1ᵀ */
                c0 = r2 * (p10[0] - p01[0]); c1 = r2 * (p10[1] - p01[1]);
                c2 = r2 * (p10[2] - p01[2]); c3 = r2 * (p10[3] - p01[3]);
            } else {              /* U [0 1; 1 0] Vᵀ = u0 v1ᵀ + u1 v0ᵀ */
                c0 = r2 * (p01[0] + p10[0]); c1 = r2 * (p01[1] + p10[1]);
                c2 = r2 * (p01[2] + p10[2]); c3 = r2 * (p01[3] + p10[3]);
            }
            to_corners(c0, c1, c2, c3, b00, b01, b10, b11, mode);
            double wl = w * l;
            for (int a = 0; a < 6; a++) {
                double x = wl * mode[a];
                for (int b = 0; b < 6; b++) h[6 * a + b] += x * mode[b];
            }
        }
    }
    return energy;
}

LOOPS(kernels) = {
    ENTRY(stretch_sums),
    ENTRY(untangle_energy),
    ENTRY(symmetric_dirichlet_energy),
    ENTRY(stretch_gradient),
    ENTRY(safe_step),
    ENTRY(coordinate_blocks),
    ENTRY(stencils),
    ENTRY(reference_frames),
    ENTRY(cotangents),
    ENTRY(determinants),
    ENTRY(edge_metric_equations),
    ENTRY(gauss_seidel_int32),
    ENTRY(multiply_add_int32),
    ENTRY(symmetric_pattern),
    ENTRY(w_cycle),
    ENTRY(newton_terms),
    END_OF_LOOPS,
};
