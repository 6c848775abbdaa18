/* The depth loop's tables (trace.c; tracer/native/trace.py builds them from a World): the
 * materials' columns, each primitive kind's materials and the triangles' vertex normals (the
 * geometry itself is the World's Tables), the background, the checker's map to world space.
 */
#ifndef RAYFARM_TRACE_H
#define RAYFARM_TRACE_H

#include <stdint.h>

#include "kernel.h"

typedef struct {
    const double *color, *kr, *kt, *ior;      /* materials: (M, 3), (M,) */
    const uint8_t *checker;                   /* (M,) bool */
    const double *checker_color, *checker_size;
    const int64_t *plane_mat, *tri_mat, *sph_mat, *cone_mat, *poly_mat;
    const double *tri_vn;                     /* (T, 3, 3) unit vertex normals */
    const double *background;                 /* (3,) */
    const double *centre;                     /* (3,): world = local · scale + centre */
    double scale;
    int64_t max_depth;
} Trace;

/* trace.c's buffers for one call (kept in the World between calls) */
typedef struct Scratch Scratch;

/* Buffers with room for n first-generation rays, their origins and directions at *o, *d
 * (n, 3) for the caller to fill; NULL where memory ran out. */
Scratch *trace_take(const World *W, int64_t n, double **o, double **d);

/* The depth loop over those n rays (trace.c), radiance into out (n, 3); gives X back. */
int64_t trace_run(const World *W, const Shading *S, const Trace *R, Scratch *X, int64_t n,
                  double min_weight, double *out, int64_t *stats);

#endif
