/* What the kernel's units share (kernel.c: the Embree scene, its queries and the fused
 * shading; trace.c: the depth loop, surfaces and spawning; camera.c: camera rays and sample
 * offsets): the scene's tables, the World, one query's state, the shading table, and the
 * functions one unit calls in another.
 */
#ifndef RAYFARM_KERNEL_H
#define RAYFARM_KERNEL_H

#include <math.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "embree4.h" /* the part of Embree 4's C API the kernel calls */

/* ---- the scene's tables (float64, normalised space; owned by the Python side) ---------------- */
enum { MISS = 0, PLANE = 1, TRIANGLE = 2, SPHERE = 3, CONE = 4, POLYGON = 5 };

typedef struct {
    int64_t n_plane, n_tri, n_sph, n_cone, n_poly;
    int64_t tri_float64;                            /* triangles as float64 user geometry */
    const double *plane_p, *plane_n;                /* (P, 3): point, unit normal */
    const double *tri_v0, *tri_ng;                  /* (T, 3) */
    const float *tri_vertices;                      /* (3T, 3) float32, corner by corner */
    const double *sph_c, *sph_r;                    /* (S, 3), (S,) */
    const double *cone_b, *cone_a, *cone_h, *cone_r0, *cone_s;
    const double *poly_n, *poly_p;                  /* (P, 3) */
    const int64_t *poly_axes;                       /* (P, 2) */
    const double *ua, *va, *ub, *vb;                /* edge table */
    const double *slab_v0, *slab_h;                 /* (P,) */
    const int64_t *slab_n, *slab_base, *slab_start, *slab_edge;
    const float *sph_box, *cone_box, *poly_box;     /* (k, 8): lo xyz, 0, hi xyz, 0 (padded) */
    const float *tri_box;                           /* (T, 8): used when tri_float64 */
    const double *tri_v1, *tri_v2;                  /* (T, 3): the other two corners */
} Tables;

typedef struct {
    Tables t;
    RTCDevice device;
    RTCScene scene;
    int error;
    _Atomic(void *) scratch; /* trace.c's buffers, kept for the next call (NULL while in use) */
} World;

/* One query's state. The Embree context comes first (Embree passes its address to callbacks),
 * with room for any RTC_MAX_INSTANCE_LEVEL_COUNT = 1 layout. */
typedef struct {
    unsigned int embree_context[4];
    const World *w;
    double o[3], d[3];
    int64_t origin; /* analytic id the ray leaves (-1: none), skipped when outward */
    int outward;
    double best;    /* closest: float64 t of the best hit so far; occluded: the segment's end */
    int kind;
    int64_t idx;
    double u, v;
    int64_t tests;  /* exact analytic tests run */
} Query;

/* ---- local shading's table (tracer/shading.py builds it) ------------------------------------ */
typedef struct {
    const double *ka, *kd, *ks, *shininess; /* (M,) */
    const double *ambient;                  /* (3,) */
    const double *light_pos, *light_color;  /* (L, 3) */
    int64_t n_lights;
    double shadow_reach;                    /* 1 - SHADOW_BIAS */
} Shading;

/* The nearest hit of one ray (kernel.c's rf_closest for one row). */
typedef struct {
    double t, u, v;
    int64_t idx;
    int kind;
} Hit1;

static inline double dot3(const double *a, const double *b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* ---- helpers the units share ---------------------------------------------------------------- */
/* (N·(pt − o)) / (N·d): where o + t·d meets the plane through pt with normal n; *denom = N·d */
static inline double plane_param(const double *pt, const double *n, const double *o,
                                 const double *d, double *denom) {
    double w[3] = {pt[0] - o[0], pt[1] - o[1], pt[2] - o[2]};
    *denom = dot3(d, n);
    return dot3(w, n) / *denom;
}

static inline double plane_t(const Tables *T, int64_t j, const double *o, const double *d) {
    double denom, t = plane_param(T->plane_p + 3 * j, T->plane_n + 3 * j, o, d, &denom);
    return (denom != 0.0 && t > 0.0) ? t : INFINITY;
}

static inline float f32_up(double t) { /* a float32 >= t (Embree's tfar must not cut it) */
    float f = (float)t;
    if (!((double)f < t)) return f;
    uint32_t b; /* nextafterf(f, INFINITY) (f is a number below +inf here), without the call */
    memcpy(&b, &f, sizeof b);
    b = f == 0.0f ? 1u : (f > 0.0f ? b + 1u : b - 1u);
    memcpy(&f, &b, sizeof f);
    return f;
}

/* Embree's tfar for a float64 reach t: rounded up (never cut short), at most 3e38 */
static inline float f32_limit(double t) { return t < 3.0e38 ? f32_up(t) : 3.0e38f; }

/* A fresh query for the ray o + t·d (3 doubles each) leaving analytic primitive `origin`. */
static inline void begin_query(Query *q, const World *W, const double *o, const double *d,
                               int64_t origin, int outward) {
    memset(q->embree_context, 0xff, sizeof q->embree_context); /* no instance on the stack */
    q->w = W;
    for (int j = 0; j < 3; j++) {
        q->o[j] = o[j];
        q->d[j] = d[j];
    }
    q->origin = origin;
    q->outward = outward;
    q->tests = 0;
}


/* rf_closest for one ray o + t·d leaving analytic primitive `origin` (-1: none) on its outer
 * side where outward; returns the exact analytic tests run. */
int64_t kernel_closest1(const World *W, const double *o, const double *d, int64_t origin,
                        int outward, Hit1 *h);

/* kernel_closest1 of n <= 8 rays as one packet (rtcIntersect8); origin, outward may be NULL. */
int64_t kernel_closest8(const World *W, int n, const double *o, const double *d,
                        const int64_t *origin, const uint8_t *outward, Hit1 *h);

/* One shadow segment of the query q: anything on o + t·d for 0 < t < dist, planes first. */
int kernel_occluded1(const World *W, Query *q, double dist);

/* rf_local for one point: writes out[0..2], returns the shadow rays cast, adds to *tests. */
int64_t kernel_shade1(const World *W, const Shading *S, const double *P, const double *G,
                      const double *N, const double *D, const double *C, int64_t m, int64_t prim,
                      double off, double *out, int64_t *tests);

/* trace.c: free the depth loop's kept buffers (rf_world_free) */
void trace_scratch_free(void *scratch);

/* kernel_shade1 at n <= 8 points, each light's shadow rays as one packet (rtcOccluded8). */
int64_t kernel_shade8(const World *W, const Shading *S, int n, const double *p, const double *g,
                      const double *nrm, const double *d, const double *color, const int64_t *m,
                      const int64_t *prim, const double *off, double *out, int64_t *tests);

#endif
