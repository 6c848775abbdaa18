/* Local shading fused with its shadow rays (tracer/shading.py's local): one point at a time
 * (kernel_shade1, rf_local), or eight coherent points at once with their shadow rays as packets
 * (kernel_shade8, rtcOccluded8), the same operations in the same order per point.
 */
#include <math.h>
#include <stdint.h>

#include "kernel.h"

/* ---- local shading (tracer/shading.py's local, fused) ---------------------------------------- */
/* out (3,) = ka·C·ambient + Σ over lights, in order, of the unshadowed
 * [kd·C·(N·L) + ks·max(0, R·V)^n]·light at one point, the same operations in the same order as
 * shading.local, shadow rays cast here (the same rays: spawned as shading.spawn, aimed at the
 * light, reach·(1 − SHADOW_BIAS)). N: the shading normal facing the ray D; G: the geometric
 * normal; prim: the analytic id the point lies on; off: its spawn offset (tracer/spawn.py).
 * Returns the number of shadow rays cast; *tests gets the exact analytic tests they ran added.
 * (pow is libm's: numpy's `**` may differ from it in the last bit, so this is not bit-identical
 * to shading.local_arrays.) */
int64_t kernel_shade1(const World *W, const Shading *S, const double *P, const double *G,
                      const double *N, const double *D, const double *C, int64_t m, int64_t prim,
                      double off, double *O, int64_t *tests) {
    Query q;
    int64_t shadows = 0;
    double kd = S->kd[m], ks = S->ks[m], ka = S->ka[m];
    for (int c = 0; c < 3; c++) O[c] = (ka * C[c]) * S->ambient[c];
    if (!(kd > 0.0 || ks > 0.0)) return 0;
    double ndv = -dot3(N, D);
    for (int64_t j = 0; j < S->n_lights; j++) {
        const double *LP = S->light_pos + 3 * j, *LC = S->light_color + 3 * j;
        double tl[3] = {LP[0] - P[0], LP[1] - P[1], LP[2] - P[2]};
        double len = sqrt(dot3(tl, tl));
        double lv[3] = {tl[0] / len, tl[1] / len, tl[2] / len};
        double nd = dot3(N, lv);
        if (!(nd > 0.0)) continue;
        int outward = dot3(G, lv) >= 0.0;
        double side = outward ? off : -off;
        double so[3] = {P[0] + side * G[0], P[1] + side * G[1], P[2] + side * G[2]};
        double reach[3] = {LP[0] - so[0], LP[1] - so[1], LP[2] - so[2]};
        double rd = sqrt(dot3(reach, reach));
        double aim[3] = {reach[0] / rd, reach[1] / rd, reach[2] / rd};
        begin_query(&q, W, so, aim, prim, outward);
        int blocked = kernel_occluded1(W, &q, rd * S->shadow_reach);
        *tests += q.tests;
        shadows++;
        if (blocked) continue;
        double diffuse = kd * nd;
        double term[3] = {diffuse * C[0], diffuse * C[1], diffuse * C[2]};
        if (ks > 0.0) {
            double rv = 2.0 * nd * ndv + dot3(lv, D);
            double base = isnan(rv) ? rv : (0.0 >= rv ? 0.0 : rv); /* np.maximum(0, rv) */
            double shine = ks * pow(base, S->shininess[m]);
            for (int c = 0; c < 3; c++) term[c] = term[c] + shine;
        }
        for (int c = 0; c < 3; c++) O[c] = O[c] + term[c] * LC[c];
    }
    return shadows;
}

/* out (k, 3): kernel_shade1 at each of k points p, ng, n, d, color (k, 3), mat, prim, off (k,).
 * Returns the number of shadow rays cast; *tests gets the exact analytic tests they ran. */
int64_t rf_local(const World *W, const Shading *S, int64_t k, const double *p, const double *ng,
                 const double *n, const double *d, const double *color, const int64_t *mat,
                 const int64_t *prim, const double *off, double *out, int64_t *tests) {
    int64_t shadows = 0;
    *tests = 0;
    for (int64_t i = 0; i < k; i++) {
        int64_t j = 3 * i;
        shadows += kernel_shade1(W, S, p + j, ng + j, n + j, d + j, color + j, mat[i], prim[i],
                                 off[i], out + j, tests);
    }
    return shadows;
}

/* kernel_shade1 at n <= 8 points at once, each light's shadow rays cast as one packet
 * (rtcOccluded8): the same rays, the same operations in the same order per point (the lights in
 * order), so the same results; p, g, nrm, d, color: (n, 3) rows; m, prim, off: (n,). */
int64_t kernel_shade8(const World *W, const Shading *S, int n, const double *p, const double *g,
                      const double *nrm, const double *d, const double *color, const int64_t *m,
                      const int64_t *prim, const double *off, double *out, int64_t *tests) {
    RTCQueryArguments args = {0, RTC_FEATURE_FLAG_ALL, NULL, NULL, NULL};
    Query q[8];
    RTCRay8 ray;
    _Alignas(32) int valid[8];
    double ndv[8], nd[8], lv[8][3];
    int lit[8], cast[8], blocked[8];
    int64_t shadows = 0;
    for (int l = 0; l < n; l++) {
        const double *C = color + 3 * l;
        double ka = S->ka[m[l]];
        for (int c = 0; c < 3; c++) out[3 * l + c] = (ka * C[c]) * S->ambient[c];
        lit[l] = S->kd[m[l]] > 0.0 || S->ks[m[l]] > 0.0;
        ndv[l] = -dot3(nrm + 3 * l, d + 3 * l);
    }
    for (int64_t j = 0; j < S->n_lights; j++) {
        const double *LP = S->light_pos + 3 * j, *LC = S->light_color + 3 * j;
        int any = 0;
        for (int l = 0; l < 8; l++) {
            valid[l] = 0;
            cast[l] = blocked[l] = 0;
            if (l >= n || !lit[l]) continue;
            const double *P = p + 3 * l, *G = g + 3 * l;
            double tl[3] = {LP[0] - P[0], LP[1] - P[1], LP[2] - P[2]};
            double len = sqrt(dot3(tl, tl));
            for (int c = 0; c < 3; c++) lv[l][c] = tl[c] / len;
            nd[l] = dot3(nrm + 3 * l, lv[l]);
            if (!(nd[l] > 0.0)) continue;
            int outward = dot3(G, lv[l]) >= 0.0;
            double side = outward ? off[l] : -off[l];
            double so[3] = {P[0] + side * G[0], P[1] + side * G[1], P[2] + side * G[2]};
            double reach[3] = {LP[0] - so[0], LP[1] - so[1], LP[2] - so[2]};
            double rd = sqrt(dot3(reach, reach));
            double aim[3] = {reach[0] / rd, reach[1] / rd, reach[2] / rd};
            double dist = rd * S->shadow_reach;
            begin_query(&q[l], W, so, aim, prim[l], outward);
            q[l].best = dist;
            cast[l] = 1;
            shadows++;
            for (int64_t k = 0; k < W->t.n_plane && !blocked[l]; k++)
                if (plane_t(&W->t, k, q[l].o, q[l].d) < dist) blocked[l] = 1;
            if (blocked[l]) continue;
            valid[l] = -1;
            any = 1;
            ray.org_x[l] = (float)q[l].o[0];
            ray.org_y[l] = (float)q[l].o[1];
            ray.org_z[l] = (float)q[l].o[2];
            ray.tnear[l] = 0.0f;
            ray.dir_x[l] = (float)q[l].d[0];
            ray.dir_y[l] = (float)q[l].d[1];
            ray.dir_z[l] = (float)q[l].d[2];
            ray.time[l] = 0.0f;
            ray.tfar[l] = f32_limit(dist);
            ray.mask[l] = 0xffffffffu;
            ray.id[l] = (unsigned int)l;
            ray.flags[l] = 0;
        }
        if (any) {
            args.context = &q[0];
            rtcOccluded8(valid, W->scene, &ray, &args);
        }
        for (int l = 0; l < n; l++) {
            if (!cast[l]) continue;
            *tests += q[l].tests;
            if (blocked[l] || ray.tfar[l] == -INFINITY) continue;
            const double *C = color + 3 * l, *D = d + 3 * l;
            double kd = S->kd[m[l]], ks = S->ks[m[l]];
            double diffuse = kd * nd[l];
            double term[3] = {diffuse * C[0], diffuse * C[1], diffuse * C[2]};
            if (ks > 0.0) {
                double rv = 2.0 * nd[l] * ndv[l] + dot3(lv[l], D);
                double base = isnan(rv) ? rv : (0.0 >= rv ? 0.0 : rv); /* np.maximum(0, rv) */
                double shine = ks * pow(base, S->shininess[m[l]]);
                for (int c = 0; c < 3; c++) term[c] = term[c] + shine;
            }
            for (int c = 0; c < 3; c++) out[3 * l + c] = out[3 * l + c] + term[c] * LC[c];
        }
    }
    return shadows;
}
