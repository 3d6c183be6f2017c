/* Shared by every C file of hlle-uv's compiled loops (see hlle_uv/native.py).
 *
 * The C files are compiled together, with module.c, into one extension
 * module, hlle_uv._native (meson.build).  Each file's loops are static, and
 * the file ends with a table of them, LOOPS(<file>): module.c hands every
 * table to Python as a dict of function addresses, which hlle_uv.native
 * turns into ctypes functions with their argument types.
 *
 * Conventions: arrays arrive C-contiguous, float64 as double, indices as
 * int64_t (idx_t) unless a function's name says otherwise; shapes are
 * passed as int64_t.  No function allocates memory it returns, keeps state
 * between calls, or touches Python: ctypes releases the interpreter lock
 * around every call, so the second core runs these loops in parallel.
 *
 * Compiled with -ffp-contract=off (no fused multiply-adds), so every sum is
 * evaluated as written, in the order written: the maps are reproducible to
 * the bit across compilers and CPUs.
 */
#ifndef HLLE_UV_COMMON_H
#define HLLE_UV_COMMON_H

#include <math.h>
#include <stddef.h>
#include <stdint.h>

typedef int64_t idx_t;

/* A loop Python calls: static, reached only through its file's table. */
#define LOOP static

/* One entry of a file's table: the loop's name, as Python declares it, and
 * its address, as a generic function pointer (ctypes casts it back to the
 * loop's prototype).  A table ends with END_OF_LOOPS. */
typedef void (*loop_address)(void);
typedef struct {
    const char *name;
    loop_address address;
} loop_entry;

#define LOOPS(file) const loop_entry hlle_uv_loops_##file[]
#define ENTRY(function) {#function, (loop_address)function}
#define END_OF_LOOPS {NULL, NULL}

/* 3D edge, cross product, norm and dot product over (n, 3) points, each
 * summed in one fixed order, shared by every loop so that a quantity is the
 * same number wherever it is computed: norm sums x, y, z as
 * np.linalg.norm(axis=1) does; dot sums (x + z) + y, as the numpy
 * references of the tests write it. */
typedef struct { double x, y, z; } vec3;

static inline vec3 edge3(const double *points, idx_t origin, idx_t to) {
    vec3 e = {points[3 * to] - points[3 * origin],
              points[3 * to + 1] - points[3 * origin + 1],
              points[3 * to + 2] - points[3 * origin + 2]};
    return e;
}

static inline vec3 cross3(vec3 a, vec3 b) {
    vec3 c = {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
    return c;
}

static inline double norm3(vec3 a) { return sqrt(a.x * a.x + a.y * a.y + a.z * a.z); }

static inline double dot3(vec3 a, vec3 b) { return a.x * b.x + a.z * b.z + a.y * b.y; }

#endif
