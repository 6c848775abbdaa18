/* The hits stage in C: one Embree 4 scene over exact triangles and the analytic primitives as
 * Embree user geometry, queried one ray at a time (rtcIntersect1 / rtcOccluded1) for whole
 * batches handed over from numpy, or eight coherent rays at a time (rtcIntersect8; shade.c's
 * rtcOccluded8) for trace.c's eye rays: the callbacks serve every lane of a packet with that
 * lane's own Query. setup.py builds it (with trace.c, camera.c, shade.c) at install;
 * tracer/native/__init__.py loads it; tracer/native/hits.py is its Python side (tracer/hits.py's
 * interface).
 *
 * Exactness: the analytic primitives (spheres, open cones, non-convex polygons) are intersected
 * in float64 from the float64 ray, by the same formulas, in the same order of IEEE operations, as
 * tracer/geometry/{sphere,cone,polygon}.py (compiled with -ffp-contract=off: no fused multiply-
 * adds). Triangles are found by Embree in float32 and their t is refined in float64 on the
 * triangle's plane, in an intersection filter, so every candidate competes by its float64 t;
 * in a scene float32 cannot resolve (Tables.tri_float64) they are user geometry too, tested by
 * Moller-Trumbore in float64 (tracer/geometry/triangle.py).
 * Embree only needs the user primitives' boxes (computed and padded in Python) to be
 * conservative; nothing is stepped over. tests/hits_oracle.py is the brute-force reference.
 *
 * embree4.h declares the parts of Embree 4's public C API the kernel uses, written out
 * because the embreex wheel ships libembree4 without its headers. They follow Embree 4.x's
 * documented ABI (RTC_MAX_INSTANCE_LEVEL_COUNT = 1, no RTC_MIN_WIDTH); RTCHit and the ray query
 * context get room to spare so that a library built with instance arrays (instPrimID) cannot
 * write past them.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "kernel.h" /* the tables, the World, Query, Shading; embree4.h */


/* ---- exact float64 tests: as tracer/geometry/ computes them, operation for operation --------- */

static double sphere_t(const Tables *T, int64_t i, const double *o, const double *d) {
    const double *c = T->sph_c + 3 * i;
    double oc[3] = {o[0] - c[0], o[1] - c[1], o[2] - c[2]};
    double b = dot3(oc, d);
    double f[3] = {oc[0] - b * d[0], oc[1] - b * d[1], oc[2] - b * d[2]};
    double r2 = T->sph_r[i] * T->sph_r[i];
    double disc = r2 - dot3(f, f);
    double cc = dot3(oc, oc) - r2;
    if (!(disc >= 0.0)) return INFINITY;
    double s = sqrt(disc);
    double q = -b - copysign(s, b);
    double t0 = q != 0.0 ? cc / q : 0.0;
    double t1 = q;
    double near = fmin(t0, t1), far = fmax(t0, t1);
    return near > 0.0 ? near : (far > 0.0 ? far : INFINITY);
}

static double cone_t(const Tables *T, int64_t i, const double *o, const double *d) {
    const double *base = T->cone_b + 3 * i, *ax = T->cone_a + 3 * i;
    double height = T->cone_h[i], r0 = T->cone_r0[i], slope = T->cone_s[i];
    double w[3] = {o[0] - base[0], o[1] - base[1], o[2] - base[2]};
    double ws = dot3(w, ax), ds = dot3(d, ax);
    double wp[3] = {w[0] - ws * ax[0], w[1] - ws * ax[1], w[2] - ws * ax[2]};
    double dp[3] = {d[0] - ds * ax[0], d[1] - ds * ax[1], d[2] - ds * ax[2]};
    double rw = r0 + slope * ws;
    double a = dot3(dp, dp) - slope * slope * ds * ds;
    double b = dot3(wp, dp) - slope * rw * ds;
    double c = dot3(wp, wp) - rw * rw;
    double disc = b * b - a * c;
    double s = sqrt(fmax(disc, 0.0));
    double q = -(b + copysign(s, b));
    int linear = fabs(a) < 1e-14;
    double t0 = linear ? -c / (2.0 * b) : q / a;
    double t1 = linear ? INFINITY : c / q;
    if (!isfinite(t0)) t0 = INFINITY;
    if (!isfinite(t1)) t1 = INFINITY;
    double near = fmin(t0, t1), far = fmax(t0, t1);
    if (!(disc >= 0.0 || linear)) return INFINITY;
    double best = INFINITY;
    double cand[2] = {far, near}; /* near last so it wins when both are valid */
    for (int k = 0; k < 2; k++) {
        double sa = ws + cand[k] * ds;
        if (cand[k] > 0.0 && sa >= 0.0 && sa <= height && isfinite(cand[k])) best = cand[k];
    }
    return best;
}

static double polygon_t(const Tables *T, int64_t i, const double *o, const double *d) {
    double denom, t = plane_param(T->poly_p + 3 * i, T->poly_n + 3 * i, o, d, &denom);
    if (!(denom != 0.0 && t > 0.0 && isfinite(t))) return INFINITY;
    double p[3] = {o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]};
    double pu = p[T->poly_axes[2 * i]], pv = p[T->poly_axes[2 * i + 1]];
    double band_f = floor((pv - T->slab_v0[i]) / T->slab_h[i]);
    double top = (double)(T->slab_n[i] - 1);
    band_f = band_f < 0.0 ? 0.0 : (band_f > top ? top : band_f);
    int64_t band = T->slab_base[i] + (int64_t)band_f;
    int inside = 0;
    for (int64_t e = T->slab_start[band]; e < T->slab_start[band + 1]; e++) {
        int64_t k = T->slab_edge[e];
        double ua = T->ua[k] - pu, ub = T->ub[k] - pu;
        double va = T->va[k] - pv, vb = T->vb[k] - pv;
        int straddle = (va >= 0.0) != (vb >= 0.0);
        if (!straddle) continue;
        int both_right = (ua > 0.0) && (ub > 0.0);
        int one_right = (ua > 0.0) || (ub > 0.0);
        double u_cross = ua - va * (ub - ua) / (vb - va);
        inside ^= both_right || (one_right && u_cross > 0.0);
    }
    return inside ? t : INFINITY;
}

/* the analytic id of primitive i of a kind (the numpy path's numbering); triangles follow */
static inline int64_t analytic_id(const Tables *T, int kind, int64_t i) {
    return kind == SPHERE ? i : kind == CONE ? T->n_sph + i
         : kind == POLYGON ? T->n_sph + T->n_cone + i : T->n_sph + T->n_cone + T->n_poly + i;
}

static inline void cross3(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* A triangle's float64 t on its plane, as the oracle refines it: (v0 − o)·Ng / (d·Ng); the
 * fallback where that is not a positive finite number. */
static inline double triangle_plane_t(const Tables *T, int64_t f, const double *o,
                                      const double *d, double fallback) {
    const double *v0 = T->tri_v0 + 3 * f, *ng = T->tri_ng + 3 * f;
    double w[3] = {v0[0] - o[0], v0[1] - o[1], v0[2] - o[2]};
    double t = dot3(w, ng) / dot3(d, ng);
    return (isfinite(t) && t > 0.0) ? t : fallback;
}

/* Möller-Trumbore in float64 (tracer/geometry/triangle.py, operation for operation) decides the
 * hit, the plane gives t (as the oracle); inf where it misses. u, v: the barycentrics. */
static double triangle_t(const Tables *T, int64_t f, const double *o, const double *d,
                         double *u_out, double *v_out) {
    const double *v0 = T->tri_v0 + 3 * f, *v1 = T->tri_v1 + 3 * f, *v2 = T->tri_v2 + 3 * f;
    double e1[3] = {v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2]};
    double e2[3] = {v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2]};
    double p[3], q[3];
    cross3(d, e2, p);
    double det = dot3(e1, p);
    double inv = 1.0 / det;
    double s[3] = {o[0] - v0[0], o[1] - v0[1], o[2] - v0[2]};
    double u = dot3(s, p) * inv;
    cross3(s, e1, q);
    double v = dot3(d, q) * inv;
    double t = dot3(e2, q) * inv;
    if (!(det != 0.0 && u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0)) return INFINITY;
    *u_out = u;
    *v_out = v;
    return triangle_plane_t(T, f, o, d, t);
}

/* Does a hit (t, kind, idx) beat the query's best? Nearest t; an exact tie (coplanar surfaces)
 * goes to the lower (kind, index), so the answer never depends on Embree's traversal order. */
static inline int beats(const Query *q, double t, int kind, int64_t idx) {
    return t < q->best || (t == q->best && (kind < q->kind || (kind == q->kind && idx < q->idx)));
}

/* ---- Embree callbacks ---------------------------------------------------------------------- */
static void box_bounds(const RTCBoundsFunctionArguments *a) {
    const float *b = (const float *)a->geometryUserPtr + 8 * (size_t)a->primID;
    memcpy(a->bounds_o, b, 8 * sizeof(float));
}

/* A ray leaving a primitive's outer side cannot meet it again (each analytic primitive is convex
 * seen from outside, or flat): its own test is skipped. A triangle is flat: on either side. */
static inline int leaves(const Query *q, int kind, int64_t i) {
    return q->origin == analytic_id(&q->w->t, kind, i) && (q->outward || kind == TRIANGLE);
}

/* Lane l of Embree's N-wide rays and hits (RTCRayN, RTCHitN, RTCRayHitN: structs of arrays of
 * N 4-byte fields; an RTCRay or RTCRayHit is the N = 1 case). The query of lane l is the ray's
 * id-th Query from the context: single rays have id 0, packet lanes their lane. */
#define LANE_F(p, N, f, l) (((float *)(p))[(size_t)(f) * (N) + (l)])
#define LANE_U(p, N, f, l) (((unsigned int *)(p))[(size_t)(f) * (N) + (l)])
enum { RAY_TFAR = 8, RAY_ID = 10, RAY_FIELDS = 12, HIT_U = 3, HIT_V = 4, HIT_PRIM = 5,
       HIT_GEOM = 6 };

static inline Query *lane_query(void *context, const void *ray, unsigned int N, unsigned int l) {
    return (Query *)context + LANE_U(ray, N, RAY_ID, l);
}

/* a user primitive's hit at t in lane l: the query's best, Embree's tfar (rounded up) and hit */
static inline void user_hit(const RTCIntersectFunctionNArguments *a, unsigned int l, Query *q,
                            double t, int kind, double u, double v) {
    unsigned int N = a->N;
    q->best = t;
    q->kind = kind;
    q->idx = a->primID;
    q->u = u;
    q->v = v;
    LANE_F(a->rayhit, N, RAY_TFAR, l) = f32_up(t);
    LANE_U(a->rayhit, N, RAY_FIELDS + HIT_GEOM, l) = a->geomID;
    LANE_U(a->rayhit, N, RAY_FIELDS + HIT_PRIM, l) = a->primID;
}

#define ANALYTIC_CALLBACKS(NAME, KIND, TEST)                                                      \
    static void NAME##_intersect(const RTCIntersectFunctionNArguments *a) {                     \
        int64_t i = a->primID;                                                                   \
        for (unsigned int l = 0; l < a->N; l++) {                                                \
            if (!a->valid[l]) continue;                                                          \
            Query *q = lane_query(a->context, a->rayhit, a->N, l);                               \
            if (leaves(q, KIND, i)) continue;                                                    \
            q->tests++;                                                                          \
            double t = TEST(&q->w->t, i, q->o, q->d);                                            \
            if (beats(q, t, KIND, i)) user_hit(a, l, q, t, KIND, 0.0, 0.0);                      \
        }                                                                                        \
    }                                                                                            \
    static void NAME##_occluded(const RTCOccludedFunctionNArguments *a) {                       \
        int64_t i = a->primID;                                                                   \
        for (unsigned int l = 0; l < a->N; l++) {                                                \
            if (!a->valid[l]) continue;                                                          \
            Query *q = lane_query(a->context, a->ray, a->N, l);                                  \
            if (leaves(q, KIND, i)) continue;                                                    \
            q->tests++;                                                                          \
            if (TEST(&q->w->t, i, q->o, q->d) < q->best)                                         \
                LANE_F(a->ray, a->N, RAY_TFAR, l) = -INFINITY;                                   \
        }                                                                                        \
    }

ANALYTIC_CALLBACKS(sphere, SPHERE, sphere_t)
ANALYTIC_CALLBACKS(cone, CONE, cone_t)
ANALYTIC_CALLBACKS(polygon, POLYGON, polygon_t)

/* Float64 triangles (tri_float64): user geometry with the exact test. */
static void tri64_intersect(const RTCIntersectFunctionNArguments *a) {
    int64_t f = a->primID;
    for (unsigned int l = 0; l < a->N; l++) {
        if (!a->valid[l]) continue;
        Query *q = lane_query(a->context, a->rayhit, a->N, l);
        if (leaves(q, TRIANGLE, f)) continue;
        q->tests++;
        double u = 0.0, v = 0.0;
        double t = triangle_t(&q->w->t, f, q->o, q->d, &u, &v);
        if (beats(q, t, TRIANGLE, f)) user_hit(a, l, q, t, TRIANGLE, u, v);
    }
}

static void tri64_occluded(const RTCOccludedFunctionNArguments *a) {
    int64_t f = a->primID;
    for (unsigned int l = 0; l < a->N; l++) {
        if (!a->valid[l]) continue;
        Query *q = lane_query(a->context, a->ray, a->N, l);
        if (leaves(q, TRIANGLE, f)) continue;
        q->tests++;
        double u, v;
        if (triangle_t(&q->w->t, f, q->o, q->d, &u, &v) < q->best)
            LANE_F(a->ray, a->N, RAY_TFAR, l) = -INFINITY;
    }
}

/* A triangle candidate of Embree's float32 test (closest queries): not the triangle the ray
 * leaves; its float64 t on the triangle's plane must beat the best so far; Embree's float32 t
 * is kept where the plane gives none. */
static void triangle_filter(const RTCFilterFunctionNArguments *a) {
    unsigned int N = a->N;
    for (unsigned int l = 0; l < N; l++) {
        if (!a->valid[l]) continue;
        Query *q = lane_query(a->context, a->ray, N, l);
        int64_t f = LANE_U(a->hit, N, HIT_PRIM, l);
        if (leaves(q, TRIANGLE, f)) {
            a->valid[l] = 0;
            continue;
        }
        double t = triangle_plane_t(&q->w->t, f, q->o, q->d,
                                    (double)LANE_F(a->ray, N, RAY_TFAR, l));
        if (beats(q, t, TRIANGLE, f)) {
            q->best = t;
            q->kind = TRIANGLE;
            q->idx = f;
            q->u = LANE_F(a->hit, N, HIT_U, l);
            q->v = LANE_F(a->hit, N, HIT_V, l);
        } else {
            a->valid[l] = 0;
        }
    }
}

/* The same for shadow rays: not the triangle the ray leaves, and its float64 t short of the
 * segment's end. */
static void triangle_occluded_filter(const RTCFilterFunctionNArguments *a) {
    unsigned int N = a->N;
    for (unsigned int l = 0; l < N; l++) {
        if (!a->valid[l]) continue;
        Query *q = lane_query(a->context, a->ray, N, l);
        int64_t f = LANE_U(a->hit, N, HIT_PRIM, l);
        if (leaves(q, TRIANGLE, f) ||
            !(triangle_plane_t(&q->w->t, f, q->o, q->d, (double)LANE_F(a->ray, N, RAY_TFAR, l))
              < q->best))
            a->valid[l] = 0;
    }
}

/* ---- building -------------------------------------------------------------------------------- */
static void add_user(World *W, int64_t count, const float *boxes, IntersectFn isect,
                     OccludedFn occl) {
    if (count == 0) return;
    RTCGeometry g = rtcNewGeometry(W->device, RTC_GEOMETRY_TYPE_USER);
    rtcSetGeometryUserPrimitiveCount(g, (unsigned int)count);
    rtcSetGeometryUserData(g, (void *)boxes);
    rtcSetGeometryBoundsFunction(g, box_bounds, NULL);
    rtcSetGeometryIntersectFunction(g, isect);
    rtcSetGeometryOccludedFunction(g, occl);
    rtcCommitGeometry(g);
    rtcAttachGeometry(W->scene, g);
    rtcReleaseGeometry(g);
}

/* A World over the tables (copied; the arrays they point to must outlive it), or NULL. */
World *rf_world_new(const Tables *tables, const char *config) {
    World *W = calloc(1, sizeof(World));
    if (!W) return NULL;
    W->t = *tables;
    W->device = rtcNewDevice(config);
    if (!W->device) {
        free(W);
        return NULL;
    }
    W->scene = rtcNewScene(W->device);
    rtcSetSceneFlags(W->scene, RTC_SCENE_FLAG_ROBUST); /* watertight triangles, as embreex */
    const Tables *T = &W->t;
    if (T->n_tri && T->tri_float64) {
        add_user(W, T->n_tri, T->tri_box, tri64_intersect, tri64_occluded);
    } else if (T->n_tri) {
        RTCGeometry g = rtcNewGeometry(W->device, RTC_GEOMETRY_TYPE_TRIANGLE);
        float *vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                            3 * sizeof(float), (size_t)(3 * T->n_tri));
        unsigned int *ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                   3 * sizeof(unsigned int), (size_t)T->n_tri);
        if (vb && ib) {
            memcpy(vb, T->tri_vertices, (size_t)(9 * T->n_tri) * sizeof(float));
            for (int64_t k = 0; k < 3 * T->n_tri; k++) ib[k] = (unsigned int)k;
        }
        rtcSetGeometryIntersectFilterFunction(g, triangle_filter);
        rtcSetGeometryOccludedFilterFunction(g, triangle_occluded_filter);
        rtcCommitGeometry(g);
        rtcAttachGeometry(W->scene, g);
        rtcReleaseGeometry(g);
    }
    add_user(W, T->n_sph, T->sph_box, sphere_intersect, sphere_occluded);
    add_user(W, T->n_cone, T->cone_box, cone_intersect, cone_occluded);
    add_user(W, T->n_poly, T->poly_box, polygon_intersect, polygon_occluded);
    rtcCommitScene(W->scene);
    W->error = rtcGetDeviceError(W->device);
    return W;
}

int rf_world_error(const World *W) { return W->error; }

/* The library's Embree version as MAJOR*10000 + MINOR*100 + PATCH (RTC_DEVICE_PROPERTY_VERSION,
 * 0 in Embree 3 and 4), or -1 if no device can be made: the ABI above is Embree 4.x's. */
int64_t rf_embree_version(void) {
    RTCDevice dev = rtcNewDevice(NULL);
    if (!dev) return -1;
    int64_t v = (int64_t)rtcGetDeviceProperty(dev, 0);
    rtcReleaseDevice(dev);
    return v;
}

void rf_world_free(World *W) {
    if (!W) return;
    trace_scratch_free(atomic_exchange(&W->scratch, NULL));
    rtcReleaseScene(W->scene);
    rtcReleaseDevice(W->device);
    free(W);
}

/* begin_query for row k of the (n, 3) arrays o, d and the optional per-row origin, outward. */
static inline void start_query(Query *q, const World *W, const double *o, const double *d,
                               int64_t k, const int64_t *origin, const uint8_t *outward) {
    begin_query(q, W, o + 3 * k, d + 3 * k, origin ? origin[k] : -1, outward ? outward[k] : 0);
}

static inline void fill_ray(RTCRay *r, const Query *q, float tfar) {
    r->org_x = (float)q->o[0];
    r->org_y = (float)q->o[1];
    r->org_z = (float)q->o[2];
    r->tnear = 0.0f;
    r->dir_x = (float)q->d[0];
    r->dir_y = (float)q->d[1];
    r->dir_z = (float)q->d[2];
    r->time = 0.0f;
    r->tfar = tfar;
    r->mask = 0xffffffffu;
    r->id = 0; /* the query is the context itself (lane_query) */
    r->flags = 0;
}

/* The nearest hit of one ray, planes first (the first of equal t wins, as Geometry._planes):
 * t, kind, idx (inf, MISS, -1 where nothing is hit); u, v for triangle hits (else 0). Returns
 * the number of exact analytic tests run. */
int64_t kernel_closest1(const World *W, const double *o, const double *d, int64_t origin,
                        int outward, Hit1 *h) {
    RTCQueryArguments args = {0, RTC_FEATURE_FLAG_ALL, NULL, NULL, NULL};
    Query q;
    RTCRayHit rh;
    begin_query(&q, W, o, d, origin, outward);
    q.best = INFINITY;
    q.kind = MISS;
    q.idx = -1;
    for (int64_t j = 0; j < W->t.n_plane; j++) {
        double tp = plane_t(&W->t, j, q.o, q.d);
        if (tp < q.best) {
            q.best = tp;
            q.kind = PLANE;
            q.idx = j;
        }
    }
    q.u = q.v = 0.0;
    fill_ray(&rh.ray, &q, f32_limit(q.best));
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
    args.context = &q;
    rtcIntersect1(W->scene, &rh, &args);
    h->t = q.best;
    h->kind = q.kind;
    h->idx = q.idx;
    h->u = q.u;
    h->v = q.v;
    return q.tests;
}

/* kernel_closest1 of n <= 8 rays o, d (n, 3) leaving primitives origin (n,) on their outer side
 * where outward (n,) (both NULL: none), as one packet (rtcIntersect8): h[0..n-1]. Returns the
 * exact analytic tests run. */
int64_t kernel_closest8(const World *W, int n, const double *o, const double *d,
                        const int64_t *origin, const uint8_t *outward, Hit1 *h) {
    RTCQueryArguments args = {0, RTC_FEATURE_FLAG_ALL, NULL, NULL, NULL};
    Query q[8];
    RTCRayHit8 rh;
    _Alignas(32) int valid[8];
    int64_t tests = 0;
    for (int l = 0; l < 8; l++) {
        int live = l < n;
        valid[l] = live ? -1 : 0;
        int r = live ? l : 0;
        begin_query(&q[l], W, o + 3 * r, d + 3 * r, origin ? origin[r] : -1,
                    outward ? outward[r] : 0);
        q[l].best = INFINITY;
        q[l].kind = MISS;
        q[l].idx = -1;
        for (int64_t j = 0; j < W->t.n_plane; j++) {
            double tp = plane_t(&W->t, j, q[l].o, q[l].d);
            if (tp < q[l].best) {
                q[l].best = tp;
                q[l].kind = PLANE;
                q[l].idx = j;
            }
        }
        q[l].u = q[l].v = 0.0;
        rh.ray.org_x[l] = (float)q[l].o[0];
        rh.ray.org_y[l] = (float)q[l].o[1];
        rh.ray.org_z[l] = (float)q[l].o[2];
        rh.ray.tnear[l] = 0.0f;
        rh.ray.dir_x[l] = (float)q[l].d[0];
        rh.ray.dir_y[l] = (float)q[l].d[1];
        rh.ray.dir_z[l] = (float)q[l].d[2];
        rh.ray.time[l] = 0.0f;
        rh.ray.tfar[l] = f32_limit(q[l].best);
        rh.ray.mask[l] = 0xffffffffu;
        rh.ray.id[l] = (unsigned int)l;
        rh.ray.flags[l] = 0;
        rh.hit.geomID[l] = rh.hit.primID[l] = rh.hit.instID[0][l] = RTC_INVALID_GEOMETRY_ID;
    }
    args.context = &q[0];
    rtcIntersect8(valid, W->scene, &rh, &args);
    for (int l = 0; l < n; l++) {
        tests += q[l].tests;
        h[l].t = q[l].best;
        h[l].kind = q[l].kind;
        h[l].idx = q[l].idx;
        h[l].u = q[l].u;
        h[l].v = q[l].v;
    }
    return tests;
}

/* Nearest hit of n rays (kernel_closest1 row by row) into t, kind, idx, u, v. Returns the
 * number of exact analytic tests run. */
int64_t rf_closest(const World *W, int64_t n, const double *o, const double *d,
                   const int64_t *origin, const uint8_t *outward, double *t, int8_t *kind,
                   int64_t *idx, double *u, double *v) {
    int64_t tests = 0;
    Hit1 h;
    for (int64_t k = 0; k < n; k++) {
        tests += kernel_closest1(W, o + 3 * k, d + 3 * k, origin ? origin[k] : -1,
                                 outward ? outward[k] : 0, &h);
        t[k] = h.t;
        kind[k] = (int8_t)h.kind;
        idx[k] = h.idx;
        u[k] = h.u;
        v[k] = h.v;
    }
    return tests;
}

/* One shadow segment: anything on o + t·d for 0 < t < dist, planes first. */
int kernel_occluded1(const World *W, Query *q, double dist) {
    for (int64_t j = 0; j < W->t.n_plane; j++)
        if (plane_t(&W->t, j, q->o, q->d) < dist) return 1;
    RTCQueryArguments args = {0, RTC_FEATURE_FLAG_ALL, q, NULL, NULL};
    _Alignas(16) RTCRay ray;
    q->best = dist;
    fill_ray(&ray, q, f32_limit(dist));
    rtcOccluded1(W->scene, &ray, &args);
    return ray.tfar == -INFINITY;
}

/* blocked[k] = anything on o + t·d for 0 < t < dist[k], planes first. Returns the number of
 * exact analytic tests run. */
int64_t rf_occluded(const World *W, int64_t n, const double *o, const double *d,
                    const double *dist, const int64_t *origin, const uint8_t *outward,
                    uint8_t *blocked) {
    Query q;
    int64_t tests = 0;
    for (int64_t k = 0; k < n; k++) {
        start_query(&q, W, o, d, k, origin, outward);
        blocked[k] = (uint8_t)kernel_occluded1(W, &q, dist[k]);
        tests += q.tests;
    }
    return tests;
}

