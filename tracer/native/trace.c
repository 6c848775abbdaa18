/* The depth loop in C: tracer/whitted.py's trace_arrays (and what it calls: surfaces.py,
 * shading.surface_color, spawn.py, shading.reflect / refract), the same IEEE operations in the
 * same order per ray (compiled with -ffp-contract=off), over a whole batch of rays, so that
 * Python sees one call per batch instead of some sixty numpy passes per generation.
 *
 * The loop is breadth-first, generation by generation, exactly as the numpy one: each
 * generation's misses add weight × background to their sample, then its hits add weight × local
 * (each sum per sample started from 0 and taken in batch order, as np.bincount does, then added
 * to the sample's total); the children are the reflected ones in batch order, then the
 * refracted ones. So every sample's additions come in the order they always did.
 *
 * The first generation (eye rays, neighbours in the image) goes to Embree in packets of eight:
 * rtcIntersect8 for the hits, then one rtcOccluded8 per light for their shadow rays
 * (kernel_closest8, kernel_shade8). Each lane runs the same float64 tests, filters and shading
 * as a single ray; the later generations (scattered) go one ray at a time. Measured on the seeds
 * workload: 24 % less CPU than single rays (docs/benchmarks.md), and every image checked the
 * same bit for bit (tests/tracer/test_trace.py compares with the numpy loop's single rays).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "kernel.h"
#include "trace.h"

#define CHUNK 4096 /* eye rays through all generations at a time */
#define SPAWN_EPS 2e-5                         /* tracer/spawn.py */
#define SPAWN_REL (1.0 / 17592186044416.0)     /* 2^-44 */

/* np.maximum: NaN if either is NaN */
static inline double npmax(double a, double b) { return (a >= b || a != a) ? a : b; }

static inline double max_abs(const double *a) {
    return npmax(npmax(fabs(a[0]), fabs(a[1])), fabs(a[2]));
}

/* vec.normalize for one row: zero rows stay zero */
static inline void normalize3(double *a) {
    double n = sqrt(dot3(a, a));
    if (n == 0.0) n = 1.0;
    for (int c = 0; c < 3; c++) a[c] = a[c] / n;
}

/* What shading needs at a hit (tracer/surfaces.py's Surface for one row). */
typedef struct {
    double p[3], ng[3], ns[3], off;
    int64_t mat, prim;
} Surf;

/* surfaces.surfaces for one hit of the ray o + t·d. */
static void surface1(const World *W, const Trace *R, const double *o, const double *d,
                     const Hit1 *h, Surf *s) {
    const Tables *T = &W->t;
    int64_t i = h->idx;
    double t = h->t, size = 0.0;
    int float32 = 0;
    for (int c = 0; c < 3; c++) s->p[c] = o[c] + t * d[c];
    s->prim = -1;
    if (h->kind == PLANE) {
        memcpy(s->ng, T->plane_n + 3 * i, sizeof s->ng);
        s->mat = R->plane_mat[i];
        size = max_abs(T->plane_p + 3 * i);
    } else if (h->kind == TRIANGLE) {
        memcpy(s->ng, T->tri_ng + 3 * i, sizeof s->ng);
        s->mat = R->tri_mat[i];
        size = max_abs(T->tri_v0 + 3 * i);
        float32 = !T->tri_float64;
        s->prim = T->n_sph + T->n_cone + T->n_poly + i;
    } else if (h->kind == SPHERE) {
        const double *cen = T->sph_c + 3 * i;
        double v[3] = {s->p[0] - cen[0], s->p[1] - cen[1], s->p[2] - cen[2]};
        double len = sqrt(dot3(v, v));
        for (int c = 0; c < 3; c++) s->ng[c] = v[c] / len;
        s->mat = R->sph_mat[i];
        s->prim = i;
        size = T->sph_r[i];
    } else if (h->kind == CONE) {
        const double *base = T->cone_b + 3 * i, *ax = T->cone_a + 3 * i;
        double slope = T->cone_s[i], hgt = T->cone_h[i];
        double w[3] = {s->p[0] - base[0], s->p[1] - base[1], s->p[2] - base[2]};
        double sa = dot3(w, ax);
        double radial[3] = {w[0] - sa * ax[0], w[1] - sa * ax[1], w[2] - sa * ax[2]};
        double rl = sqrt(dot3(radial, radial));
        if (rl == 0.0) rl = 1.0;
        double nrm[3];
        for (int c = 0; c < 3; c++) nrm[c] = radial[c] / rl - slope * ax[c];
        double nl = sqrt(dot3(nrm, nrm));
        for (int c = 0; c < 3; c++) s->ng[c] = nrm[c] / nl;
        s->mat = R->cone_mat[i];
        s->prim = i + T->n_sph;
        size = (hgt + T->cone_r0[i]) + fabs(slope) * hgt;
    } else { /* POLYGON */
        memcpy(s->ng, T->poly_n + 3 * i, sizeof s->ng);
        s->mat = R->poly_mat[i];
        size = max_abs(T->poly_p + 3 * i);
        s->prim = i + T->n_sph + T->n_cone;
    }
    if (h->kind == TRIANGLE) { /* the shading normal, interpolated (flat: ng three times) */
        const double *vn = R->tri_vn + 9 * i;
        double u = h->u, v = h->v, a = (1.0 - u) - v;
        for (int c = 0; c < 3; c++) s->ns[c] = ((a * vn[c]) + (u * vn[3 + c])) + (v * vn[6 + c]);
        normalize3(s->ns);
    } else {
        memcpy(s->ns, s->ng, sizeof s->ns);
    }
    s->off = float32 ? SPAWN_EPS * npmax(1.0, max_abs(s->p))
                     : SPAWN_REL * (((max_abs(o) + t) + max_abs(s->p)) + size);
}

/* shading.surface_color for one point */
static void surface_color1(const Trace *R, const Surf *s, double *col) {
    int64_t m = s->mat;
    memcpy(col, R->color + 3 * m, 3 * sizeof(double));
    if (!R->checker[m]) return;
    double cs = R->checker_size[m], f[3];
    for (int c = 0; c < 3; c++) f[c] = floor((s->p[c] * R->scale + R->centre[c]) / cs);
    int64_t cells = (int64_t)((f[0] + f[1]) + f[2]);
    if ((cells & 1) == 1) memcpy(col, R->checker_color + 3 * m, 3 * sizeof(double));
}

/* shading.reflect: D − 2(N·D)N */
static inline void reflect3(const double *d, const double *n, double *out) {
    double k = 2.0 * dot3(n, d);
    for (int c = 0; c < 3; c++) out[c] = d[c] - k * n[c];
}

/* One generation of rays. */
typedef struct {
    double *o, *d, *weight;
    int64_t *sample, *origin;
    uint8_t *outward;
    int64_t n, cap;
} Gen;

static void gen_free(Gen *g) {
    free(g->o);
    free(g->d);
    free(g->weight);
    free(g->sample);
    free(g->origin);
    free(g->outward);
    memset(g, 0, sizeof *g);
}

static int gen_reserve(Gen *g, int64_t n) {
    if (n <= g->cap) return 0;
    Gen r = {0};
    size_t k = (size_t)n;
    r.o = malloc(3 * k * sizeof(double));
    r.d = malloc(3 * k * sizeof(double));
    r.weight = malloc(k * sizeof(double));
    r.sample = malloc(k * sizeof(int64_t));
    r.origin = malloc(k * sizeof(int64_t));
    r.outward = malloc(k);
    if (!(r.o && r.d && r.weight && r.sample && r.origin && r.outward)) {
        gen_free(&r);
        return -1;
    }
    gen_free(g);
    *g = r;
    g->cap = n;
    return 0;
}

/* A call's buffers: three generations (this one, the next, its refracted children) and, per
 * sample, its miss and hit sums of this generation, the generation that last touched it and
 * the list of samples touched. Kept in the World between calls (World.scratch). */
struct Scratch {
    Gen eye, a, b, refr; /* the first generation (the caller's rays), two more, refracted */
    Gen *next;           /* where this generation's reflected children go */
    double *part;   /* (cap, 6): miss rgb, hit rgb */
    int64_t *stamp; /* (cap,) */
    int64_t *touched;
    int64_t touched_n, cap;
};

void trace_scratch_free(void *p) {
    Scratch *s = p;
    if (!s) return;
    gen_free(&s->eye);
    gen_free(&s->a);
    gen_free(&s->b);
    gen_free(&s->refr);
    free(s->part);
    free(s->stamp);
    free(s->touched);
    free(s);
}

static int samples_reserve(Scratch *s, int64_t n) {
    if (n <= s->cap) return 0;
    free(s->part);
    free(s->stamp);
    free(s->touched);
    s->part = malloc(6 * (size_t)n * sizeof(double));
    s->stamp = malloc((size_t)n * sizeof(int64_t));
    s->touched = malloc((size_t)n * sizeof(int64_t));
    s->cap = s->part && s->stamp && s->touched ? n : 0;
    return s->cap ? 0 : -1;
}

/* Append a child leaving the surface s in direction dir (not yet unit) to g. */
static inline void push_child(Gen *g, const Surf *s, double *dir, double weight, int64_t sample) {
    int64_t k = g->n++;
    normalize3(dir); /* unit to the last bit (tracer/whitted.py) */
    int outward = dot3(s->ng, dir) >= 0.0;
    double side = outward ? s->off : -s->off;
    for (int c = 0; c < 3; c++) {
        g->o[3 * k + c] = s->p[c] + side * s->ng[c];
        g->d[3 * k + c] = dir[c];
    }
    g->outward[k] = (uint8_t)outward;
    g->weight[k] = weight;
    g->sample[k] = sample;
    g->origin[k] = s->prim;
}

/* The children of a hit (whitted.trace_arrays): reflected into next, refracted into refr. */
static inline void spawn_children(Scratch *X, const Trace *R, const Surf *s, const double *dk,
                                  const double *nf, double w, int64_t smp, double min_weight) {
    double kr = R->kr[s->mat], kt = R->kt[s->mat];
    if (kr > 0.0 && !(min_weight > 0.0 && !(w * kr >= min_weight))) {
        double rd[3];
        reflect3(dk, nf, rd);
        push_child(X->next, s, rd, w * kr, smp);
    }
    if (kt > 0.0 && !(min_weight > 0.0 && !(w * kt >= min_weight))) {
        int entering = dot3(s->ng, dk) < 0.0;
        double ior = R->ior[s->mat];
        double eta = entering ? 1.0 / ior : ior;
        double cosi = -dot3(nf, dk);
        double kk = 1.0 - eta * eta * (1.0 - cosi * cosi);
        double td[3];
        if (kk < 0.0) { /* total internal reflection: the reflected direction */
            reflect3(dk, nf, td);
        } else {
            double b = eta * cosi - sqrt(npmax(kk, 0.0));
            for (int c = 0; c < 3; c++) td[c] = eta * dk[c] + b * nf[c];
        }
        push_child(&X->refr, s, td, w * kt, smp);
    }
}

/* Append g's rays to the end of dst (which has room). */
static void gen_append(Gen *dst, const Gen *g) {
    int64_t a = dst->n, b = g->n;
    memcpy(dst->o + 3 * a, g->o, 3 * (size_t)b * sizeof(double));
    memcpy(dst->d + 3 * a, g->d, 3 * (size_t)b * sizeof(double));
    memcpy(dst->weight + a, g->weight, (size_t)b * sizeof(double));
    memcpy(dst->sample + a, g->sample, (size_t)b * sizeof(int64_t));
    memcpy(dst->origin + a, g->origin, (size_t)b * sizeof(int64_t));
    memcpy(dst->outward + a, g->outward, (size_t)b);
    dst->n = a + b;
}

/* Rays k .. k+m-1 (m <= 8) of the generation cur: their hits, misses and shading into the
 * samples' sums, their children; as packets (rtcIntersect8, rtcOccluded8) where `packets`.
 * Returns the number of hits. */
static int64_t trace_block(const World *W, const Shading *S, const Trace *R, Scratch *X,
                           const Gen *cur, int64_t k, int m, int packets, int last,
                           double min_weight, int64_t depth, int64_t *stats) {
    Hit1 h[8];
    Surf s[8];
    int lane[8], nh = 0;
    double nf[8][3], col[8][3], local[8][3];
    if (packets) {
        stats[5] += kernel_closest8(W, m, cur->o + 3 * k, cur->d + 3 * k, cur->origin + k,
                                    cur->outward + k, h);
    } else {
        for (int l = 0; l < m; l++)
            stats[5] += kernel_closest1(W, cur->o + 3 * (k + l), cur->d + 3 * (k + l),
                                        cur->origin[k + l], cur->outward[k + l], &h[l]);
    }
    stats[4] += m;
    for (int l = 0; l < m; l++) {
        int64_t r = k + l, smp = cur->sample[r];
        const double *dk = cur->d + 3 * r;
        double *part = X->part + 6 * smp; /* this generation's miss and hit sums */
        if (X->stamp[smp] != depth) {
            X->stamp[smp] = depth;
            X->touched[X->touched_n++] = smp;
            memset(part, 0, 6 * sizeof(double));
        }
        if (h[l].kind == MISS) {
            for (int c = 0; c < 3; c++) part[c] += cur->weight[r] * R->background[c];
            continue;
        }
        Surf *sf = &s[nh];
        surface1(W, R, cur->o + 3 * r, dk, &h[l], sf);
        double facing = dot3(sf->ns, dk) > 0.0 ? -1.0 : 1.0;
        for (int c = 0; c < 3; c++) nf[nh][c] = sf->ns[c] * facing;
        surface_color1(R, sf, col[nh]);
        lane[nh++] = l;
    }
    if (packets && nh > 1) {
        double p[8][3], g[8][3], dd[8][3], off[8];
        int64_t mat[8], prim[8];
        for (int i = 0; i < nh; i++) {
            memcpy(p[i], s[i].p, sizeof p[i]);
            memcpy(g[i], s[i].ng, sizeof g[i]);
            memcpy(dd[i], cur->d + 3 * (k + lane[i]), sizeof dd[i]);
            off[i] = s[i].off;
            mat[i] = s[i].mat;
            prim[i] = s[i].prim;
        }
        int64_t sh = kernel_shade8(W, S, nh, p[0], g[0], nf[0], dd[0], col[0], mat, prim, off,
                                   local[0], &stats[5]);
        stats[1] += sh;
        stats[4] += sh;
    } else {
        for (int i = 0; i < nh; i++) {
            int64_t sh = kernel_shade1(W, S, s[i].p, s[i].ng, nf[i], cur->d + 3 * (k + lane[i]),
                                       col[i], s[i].mat, s[i].prim, s[i].off, local[i],
                                       &stats[5]);
            stats[1] += sh;
            stats[4] += sh;
        }
    }
    for (int i = 0; i < nh; i++) {
        int64_t r = k + lane[i], smp = cur->sample[r];
        double w = cur->weight[r], *part = X->part + 6 * smp;
        for (int c = 0; c < 3; c++) part[3 + c] += w * local[i][c];
        if (!last) spawn_children(X, R, &s[i], cur->d + 3 * r, nf[i], w, smp, min_weight);
    }
    return nh;
}

/* The World's kept buffers (or new ones) with room for n first-generation rays: the caller
 * writes their origins and directions to *o, *d (n, 3), then calls trace_run. NULL where memory
 * ran out. */
Scratch *trace_take(const World *W, int64_t n, double **o, double **d) {
    World *Wm = (World *)W; /* only its scratch slot changes */
    Scratch *X = atomic_exchange(&Wm->scratch, NULL);
    if (!X) X = calloc(1, sizeof(Scratch));
    if (X && !gen_reserve(&X->eye, n) && !samples_reserve(X, n)) {
        *o = X->eye.o;
        *d = X->eye.d;
        return X;
    }
    trace_scratch_free(X);
    return NULL;
}

/* X back to the World's slot (or freed, if another call put its own there meanwhile) */
static void trace_give(const World *W, Scratch *X) {
    World *Wm = (World *)W;
    void *expected = NULL;
    if (!atomic_compare_exchange_strong(&Wm->scratch, &expected, X)) trace_scratch_free(X);
}

/* Radiance of the n rays trace_take's caller wrote (unit directions) into out (n, 3): the depth
 * loop of whitted.trace_arrays. stats (6,): eye, shadow, reflected, refracted rays, then the
 * kernel rays (closest and shadow) and exact analytic tests, added to. Gives X back. Returns 0,
 * or -1 where memory ran out. */
int64_t trace_run(const World *W, const Shading *S, const Trace *R, Scratch *X, int64_t n,
                  double min_weight, double *out, int64_t *stats) {
    int64_t rc = -1;
    Gen *eye = &X->eye;
    for (int64_t k = 0; k < n; k++) {
        eye->weight[k] = 1.0;
        eye->sample[k] = k;
        eye->origin[k] = -1;
        eye->outward[k] = 0;
        X->stamp[k] = -1;
    }
    memset(out, 0, 3 * (size_t)n * sizeof(double));
    stats[0] += n;
    /* CHUNK eye rays at a time through all generations (a sample's sums depend on its own ray
     * tree only, never on the batch): the generations' buffers stay small */
    for (int64_t c0 = 0; c0 < n; c0 += CHUNK) {
        int64_t c1 = n - c0 < CHUNK ? n : c0 + CHUNK;
        Gen view = {eye->o + 3 * c0, eye->d + 3 * c0, eye->weight + c0, eye->sample + c0,
                    eye->origin + c0, eye->outward + c0, c1 - c0, c1 - c0};
        Gen *cur = &view, *spare = &X->b;
        X->next = &X->a;
        for (int64_t depth = 0; depth <= R->max_depth && cur->n > 0; depth++) {
            int last = depth == R->max_depth;
            if (!last && (gen_reserve(X->next, 2 * cur->n) || gen_reserve(&X->refr, cur->n)))
                goto done;
            X->next->n = X->refr.n = 0;
            int64_t hits = 0;
            X->touched_n = 0;
            int packets = depth == 0; /* eye rays are coherent: packets of 8 */
            for (int64_t k = 0; k < cur->n; k += 8) {
                int m = cur->n - k < 8 ? (int)(cur->n - k) : 8;
                hits += trace_block(W, S, R, X, cur, k, m, packets, last, min_weight, depth,
                                    stats);
            }
            /* out += Σ misses, then += Σ hits, per sample (np.bincount's sums, then the add) */
            for (int64_t j = 0; j < X->touched_n; j++) {
                int64_t smp = X->touched[j];
                const double *part = X->part + 6 * smp;
                double *o = out + 3 * smp;
                for (int c = 0; c < 3; c++) o[c] = (o[c] + part[c]) + part[3 + c];
            }
            if (hits == 0 || last) break;
            stats[2] += X->next->n;
            stats[3] += X->refr.n;
            gen_append(X->next, &X->refr); /* the refracted children after the reflected ones */
            Gen *done_gen = cur == &view ? spare : cur;
            cur = X->next;
            X->next = done_gen;
        }
    }
    rc = 0;
done:
    trace_give(W, X);
    return rc;
}

/* trace_run of n rays o + t·d (unit d) given as (n, 3) arrays. */
int64_t rf_trace(const World *W, const Shading *S, const Trace *R, int64_t n, const double *o,
                 const double *d, double min_weight, double *out, int64_t *stats) {
    double *xo, *xd;
    Scratch *X = trace_take(W, n, &xo, &xd);
    if (!X) return -1;
    memcpy(xo, o, 3 * (size_t)n * sizeof(double));
    memcpy(xd, d, 3 * (size_t)n * sizeof(double));
    return trace_run(W, S, R, X, n, min_weight, out, stats);
}
