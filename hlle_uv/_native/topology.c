/* Loops of hlle_uv/topology.py. */
#include "common.h"

/* Heapsort of items by key[item]: in place, O(k log k) for the rare big
 * bucket (a high-valence vertex).  The order among equal keys does not
 * matter, since only the runs of equal keys are read. */
static void sort_by_key(idx_t *restrict items, idx_t k, const idx_t *restrict key) {
    for (idx_t end = k, start = k / 2; end > 1;) {
        idx_t root;
        if (start > 0) {
            root = --start;
        } else {
            idx_t top = items[0];
            items[0] = items[--end];
            items[end] = top;
            root = 0;
        }
        idx_t item = items[root];
        for (idx_t child; (child = 2 * root + 1) < end; root = child) {
            if (child + 1 < end && key[items[child + 1]] > key[items[child]]) child++;
            if (key[items[child]] <= key[item]) break;
            items[root] = items[child];
        }
        items[root] = item;
    }
}

/* start (n_major + 1,) and order (k,) are scratch.  The counting sort
 * places with start[m]++, which leaves start[m] at the end of bucket m, so
 * it needs no second copy of the starts. */
LOOP idx_t bucket_pairs(const idx_t *restrict major, const idx_t *restrict minor, idx_t k,
                        idx_t n_major, idx_t *restrict inverse, idx_t *restrict unique,
                        idx_t *restrict counts, idx_t *restrict start, idx_t *restrict order) {
    for (idx_t m = 0; m <= n_major; m++) start[m] = 0;
    for (idx_t i = 0; i < k; i++) start[major[i] + 1]++;
    for (idx_t m = 0; m < n_major; m++) start[m + 1] += start[m];
    for (idx_t i = 0; i < k; i++) order[start[major[i]]++] = i;
    idx_t u = 0;
    for (idx_t m = 0, lo = 0; m < n_major; lo = start[m], m++) {
        idx_t hi = start[m];
        if (hi - lo > 16) {
            sort_by_key(order + lo, hi - lo, minor);
        } else {
            for (idx_t j = lo + 1; j < hi; j++) {
                idx_t item = order[j], key = minor[item], at = j - 1;
                for (; at >= lo && minor[order[at]] > key; at--) order[at + 1] = order[at];
                order[at + 1] = item;
            }
        }
        for (idx_t j = lo; j < hi; j++) {
            idx_t item = order[j];
            if (j == lo || minor[item] != minor[order[j - 1]]) {
                unique[2 * u] = m;
                unique[2 * u + 1] = minor[item];
                counts[u++] = 0;
            }
            inverse[item] = u - 1;
            counts[u - 1]++;
        }
    }
    return u;
}

/* CSR indptr and indices of int32 or int64, as the matrix's size needs:
 * the counts go straight into indptr, each entry is placed with
 * indptr[row]++, which leaves indptr[row] at the start of row + 1, and a
 * shift by one restores the starts. */
#define SYMMETRIC_ROWS(name, index_t)                                                       \
    LOOP void name(const idx_t *restrict pairs, const double *restrict weight, idx_t e,     \
                   idx_t n, index_t *restrict indptr, index_t *restrict indices,            \
                   double *restrict data) {                                                 \
        for (idx_t i = 0; i <= n; i++) indptr[i] = 0;                                       \
        for (idx_t k = 0; k < e; k++) {                                                     \
            indptr[pairs[2 * k] + 1]++;                                                     \
            indptr[pairs[2 * k + 1] + 1]++;                                                 \
        }                                                                                   \
        for (idx_t i = 1; i < n; i++) indptr[i + 1] += indptr[i];                           \
        for (idx_t k = 0; k < e; k++) {                                                     \
            idx_t a = pairs[2 * k], b = pairs[2 * k + 1];                                   \
            index_t at = indptr[b]++;                                                       \
            indices[at] = (index_t)a;                                                       \
            data[at] = weight[k];                                                           \
            at = indptr[a]++;                                                               \
            indices[at] = (index_t)b;                                                       \
            data[at] = weight[k];                                                           \
        }                                                                                   \
        for (idx_t i = n; i > 0; i--) indptr[i] = indptr[i - 1];                            \
        indptr[0] = 0;                                                                      \
    }

SYMMETRIC_ROWS(symmetric_rows, idx_t)
SYMMETRIC_ROWS(symmetric_rows_int32, int32_t)

LOOP void face_normals(const double *restrict vertices, const idx_t *restrict faces, idx_t m,
                       double *restrict out) {
    for (idx_t f = 0; f < m; f++) {
        vec3 c = cross3(edge3(vertices, faces[3 * f], faces[3 * f + 1]),
                        edge3(vertices, faces[3 * f], faces[3 * f + 2]));
        out[3 * f] = c.x;
        out[3 * f + 1] = c.y;
        out[3 * f + 2] = c.z;
    }
}

LOOP void half_lengths(const double *restrict vectors, idx_t m, double *restrict out) {
    for (idx_t i = 0; i < m; i++) {
        vec3 a = {vectors[3 * i], vectors[3 * i + 1], vectors[3 * i + 2]};
        out[i] = 0.5 * norm3(a);
    }
}

/* Corner by corner in column order (every face's first corner, then its
 * second, its third): the order np.add.at sums in, so the sums are its
 * numbers to the bit. */
LOOP void accumulate_normals(const double *restrict face_normals, const idx_t *restrict faces,
                             idx_t m, idx_t n, double *restrict out) {
    for (int k = 0; k < 3; k++) {
        for (idx_t f = 0; f < m; f++) {
            idx_t v = faces[3 * f + k];
            for (int d = 0; d < 3; d++) out[3 * v + d] += face_normals[3 * f + d];
        }
    }
    for (idx_t v = 0; v < n; v++) {
        vec3 a = {out[3 * v], out[3 * v + 1], out[3 * v + 2]};
        double length = norm3(a);
        if (length == 0.0) {
            out[3 * v] = 0.0;
            out[3 * v + 1] = 0.0;
            out[3 * v + 2] = 1.0;
        } else {
            for (int d = 0; d < 3; d++) out[3 * v + d] /= length;
        }
    }
}

/* Root of item's set, halving the path on the way. */
static inline idx_t find_root(idx_t *parent, idx_t item) {
    while (parent[item] != item) {
        parent[item] = parent[parent[item]];
        item = parent[item];
    }
    return item;
}

/* Connected components of the undirected graph on n nodes with the k edges
 * (a[i], b[i]): labels (n,) numbered by each component's lowest node, as
 * scipy's connected_components numbers them; returns their count.  The
 * higher root always joins the lower, so a root is its set's lowest node
 * and one pass in node order labels every set before its other members.
 * parent (n,) is scratch. */
LOOP idx_t components(idx_t n, const idx_t *restrict a, const idx_t *restrict b, idx_t k,
                      idx_t *restrict parent, idx_t *restrict labels) {
    for (idx_t v = 0; v < n; v++) parent[v] = v;
    for (idx_t i = 0; i < k; i++) {
        idx_t ra = find_root(parent, a[i]), rb = find_root(parent, b[i]);
        if (ra < rb) parent[rb] = ra;
        else if (rb < ra) parent[ra] = rb;
    }
    idx_t count = 0;
    for (idx_t v = 0; v < n; v++) {
        idx_t root = find_root(parent, v);
        labels[v] = root == v ? count++ : labels[root];
    }
    return count;
}

static inline void join(idx_t *parent, idx_t a, idx_t b) {
    idx_t ra = find_root(parent, a), rb = find_root(parent, b);
    if (ra < rb) parent[rb] = ra;
    else if (rb < ra) parent[ra] = rb;
}

/* Corner of half-edge h = j*m + f (the layout of directed_edges): corner
 * f*3 + j starts it, the next corner of the face ends it. */
static inline void half_edge_corners(idx_t h, idx_t m, idx_t *start, idx_t *end) {
    idx_t j = h / m, f = h - j * m;
    *start = f * 3 + j;
    *end = j == 2 ? *start - 2 : *start + 1;
}

/* Vertices whose corners form more than one fan (see nonmanifold_vertices
 * in topology.py), ascending into out; returns their count.  first
 * (n_edges,), parent (3m,) and fans (n_vertices,) are scratch. */
LOOP idx_t nonmanifold_vertices(const idx_t *faces, idx_t m, const idx_t *counts,
                                const idx_t *inverse, idx_t n_edges, idx_t n_vertices,
                                idx_t *first, idx_t *parent, idx_t *fans, idx_t *out) {
    for (idx_t e = 0; e < n_edges; e++) first[e] = -1;
    for (idx_t c = 0; c < 3 * m; c++) parent[c] = c;
    for (idx_t h = 0; h < 3 * m; h++) {
        idx_t e = inverse[h];
        if (counts[e] != 2) continue;
        if (first[e] < 0) { first[e] = h; continue; }
        idx_t start1, end1, start2, end2;
        half_edge_corners(first[e], m, &start1, &end1);
        half_edge_corners(h, m, &start2, &end2);
        /* The two half-edges share both end vertices; the corners on the
         * same vertex are linked, whichever way the edges run.  A
         * degenerate edge (a, a) links all four. */
        int same = faces[start1] == faces[start2];
        idx_t to_start1 = same ? start2 : end2, to_end1 = same ? end2 : start2;
        join(parent, start1, to_start1);
        join(parent, end1, to_end1);
        if (faces[start1] == faces[end1]) {
            join(parent, start1, to_end1);
            join(parent, end1, to_start1);
        }
    }
    for (idx_t v = 0; v < n_vertices; v++) fans[v] = 0;
    for (idx_t c = 0; c < 3 * m; c++)
        if (find_root(parent, c) == c) fans[faces[c]]++;
    idx_t count = 0;
    for (idx_t v = 0; v < n_vertices; v++)
        if (fans[v] > 1) out[count++] = v;
    return count;
}

LOOPS(topology) = {
    ENTRY(bucket_pairs),
    ENTRY(face_normals),
    ENTRY(half_lengths),
    ENTRY(accumulate_normals),
    ENTRY(components),
    ENTRY(nonmanifold_vertices),
    ENTRY(symmetric_rows),
    ENTRY(symmetric_rows_int32),
    END_OF_LOOPS,
};
