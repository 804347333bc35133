#include "geom/bvh.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

enum { LEAF_TRIS = 4 };

typedef struct {
    float c[3];
} centroid;

/* qsort's comparator reads these; per thread, since shapes are built at once */
static _Thread_local const centroid *g_c;
static _Thread_local int g_axis;
static int cmp_axis(const void *a, const void *b) {
    float x = g_c[*(const int32_t *)a].c[g_axis], y = g_c[*(const int32_t *)b].c[g_axis];
    return x < y ? -1 : x > y;
}

static int32_t build(bvh *b, const centroid *cen, int32_t first, int32_t count) {
    int32_t id = (int32_t)b->nnodes++;
    bvh_node *n = &b->nodes[id];
    for (int k = 0; k < 3; k++) { n->lo[k] = FLT_MAX; n->hi[k] = -FLT_MAX; }
    float clo[3] = {FLT_MAX, FLT_MAX, FLT_MAX}, chi[3] = {-FLT_MAX, -FLT_MAX, -FLT_MAX};
    for (int32_t i = first; i < first + count; i++) {
        int32_t t = b->tri[i];
        for (int v = 0; v < 3; v++) {
            const float *p = b->m->v + 3 * b->m->f[3 * t + v];
            for (int k = 0; k < 3; k++) { if (p[k] < n->lo[k]) n->lo[k] = p[k]; if (p[k] > n->hi[k]) n->hi[k] = p[k]; }
        }
        for (int k = 0; k < 3; k++) { if (cen[t].c[k] < clo[k]) clo[k] = cen[t].c[k]; if (cen[t].c[k] > chi[k]) chi[k] = cen[t].c[k]; }
    }
    n->first = first;
    n->count = count;
    n->left = n->right = -1;
    if (count <= LEAF_TRIS) return id;
    int axis = 0;
    for (int k = 1; k < 3; k++) if (chi[k] - clo[k] > chi[axis] - clo[axis]) axis = k;
    g_c = cen;
    g_axis = axis;
    qsort(b->tri + first, (size_t)count, sizeof(int32_t), cmp_axis);
    int32_t half = count / 2;
    int32_t l = build(b, cen, first, half);
    int32_t r = build(b, cen, first + half, count - half);
    b->nodes[id].left = l;
    b->nodes[id].right = r;
    return id;
}

int bvh_build(bvh *b, const mesh *m, ts_err *err) {
    memset(b, 0, sizeof *b);
    b->m = m;
    if (!m->nf) return ts_fail(err, TS_EINPUT, "BVH of an empty mesh");
    b->tri = ts_malloc(m->nf * sizeof *b->tri, err);
    b->nodes = ts_malloc(2 * m->nf * sizeof *b->nodes, err);
    centroid *cen = ts_malloc(m->nf * sizeof *cen, err);
    if (!b->tri || !b->nodes || !cen) { free(cen); bvh_free(b); return TS_EINTERNAL; }
    for (size_t t = 0; t < m->nf; t++) {
        b->tri[t] = (int32_t)t;
        for (int k = 0; k < 3; k++)
            cen[t].c[k] = (m->v[3 * m->f[3 * t] + k] + m->v[3 * m->f[3 * t + 1] + k] + m->v[3 * m->f[3 * t + 2] + k]) / 3.0f;
    }
    build(b, cen, 0, (int32_t)m->nf);
    free(cen);
    return TS_OK;
}

void bvh_free(bvh *b) {
    free(b->tri);
    free(b->nodes);
    memset(b, 0, sizeof *b);
}

/* Closest point on triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5). */
static void closest_on_tri(const double p[3], const double a[3], const double b[3], const double c[3], double out[3]) {
    double ab[3], ac[3], ap[3];
    for (int k = 0; k < 3; k++) { ab[k] = b[k] - a[k]; ac[k] = c[k] - a[k]; ap[k] = p[k] - a[k]; }
#define DOT(u, v) ((u)[0] * (v)[0] + (u)[1] * (v)[1] + (u)[2] * (v)[2])
    double d1 = DOT(ab, ap), d2 = DOT(ac, ap);
    if (d1 <= 0 && d2 <= 0) { memcpy(out, a, 3 * sizeof(double)); return; }
    double bp[3];
    for (int k = 0; k < 3; k++) bp[k] = p[k] - b[k];
    double d3 = DOT(ab, bp), d4 = DOT(ac, bp);
    if (d3 >= 0 && d4 <= d3) { memcpy(out, b, 3 * sizeof(double)); return; }
    double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        double v = d1 / (d1 - d3);
        for (int k = 0; k < 3; k++) out[k] = a[k] + v * ab[k];
        return;
    }
    double cp[3];
    for (int k = 0; k < 3; k++) cp[k] = p[k] - c[k];
    double d5 = DOT(ab, cp), d6 = DOT(ac, cp);
    if (d6 >= 0 && d5 <= d6) { memcpy(out, c, 3 * sizeof(double)); return; }
    double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        double w = d2 / (d2 - d6);
        for (int k = 0; k < 3; k++) out[k] = a[k] + w * ac[k];
        return;
    }
    double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
        double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        for (int k = 0; k < 3; k++) out[k] = b[k] + w * (c[k] - b[k]);
        return;
    }
    double den = 1.0 / (va + vb + vc), v = vb * den, w = vc * den;
    for (int k = 0; k < 3; k++) out[k] = a[k] + ab[k] * v + ac[k] * w;
#undef DOT
}

static double box_d2(const bvh_node *n, const double p[3]) {
    double d = 0;
    for (int k = 0; k < 3; k++) {
        double e = p[k] < n->lo[k] ? n->lo[k] - p[k] : p[k] > n->hi[k] ? p[k] - n->hi[k] : 0;
        d += e * e;
    }
    return d;
}

static void tri_vertices(const bvh *b, int32_t t, double a[3], double bb[3], double c[3]) {
    const float *pa = b->m->v + 3 * b->m->f[3 * t], *pb = b->m->v + 3 * b->m->f[3 * t + 1], *pc = b->m->v + 3 * b->m->f[3 * t + 2];
    for (int k = 0; k < 3; k++) { a[k] = pa[k]; bb[k] = pb[k]; c[k] = pc[k]; }
}

double bvh_distance2(const bvh *b, const float pf[3], float cout[3]) {
    double p[3] = {pf[0], pf[1], pf[2]}, best = INFINITY, bc[3] = {0, 0, 0};
    int32_t stack[128];
    int sp = 0;
    stack[sp++] = 0;
    while (sp) {
        const bvh_node *n = &b->nodes[stack[--sp]];
        if (box_d2(n, p) >= best) continue;
        if (n->left < 0) {
            for (int32_t i = n->first; i < n->first + n->count; i++) {
                double a[3], bb[3], c[3], q[3];
                tri_vertices(b, b->tri[i], a, bb, c);
                closest_on_tri(p, a, bb, c, q);
                double d = (q[0] - p[0]) * (q[0] - p[0]) + (q[1] - p[1]) * (q[1] - p[1]) + (q[2] - p[2]) * (q[2] - p[2]);
                if (d < best) { best = d; memcpy(bc, q, sizeof bc); }
            }
            continue;
        }
        const bvh_node *l = &b->nodes[n->left], *r = &b->nodes[n->right];
        double dl = box_d2(l, p), dr = box_d2(r, p);
        if (sp + 2 > 128) continue;
        if (dl < dr) { stack[sp++] = n->right; stack[sp++] = n->left; }
        else { stack[sp++] = n->left; stack[sp++] = n->right; }
    }
    if (cout) for (int k = 0; k < 3; k++) cout[k] = (float)bc[k];
    return best;
}

static int ray_box(const bvh_node *n, const double o[3], const double inv[3]) {
    double t0 = 0, t1 = INFINITY;
    for (int k = 0; k < 3; k++) {
        double a = (n->lo[k] - o[k]) * inv[k], c = (n->hi[k] - o[k]) * inv[k];
        if (a > c) { double x = a; a = c; c = x; }
        if (a > t0) t0 = a;
        if (c < t1) t1 = c;
        if (t0 > t1) return 0;
    }
    return 1;
}

size_t bvh_crossings(const bvh *b, const double o[3], const double d[3]) {
    double inv[3] = {1 / d[0], 1 / d[1], 1 / d[2]};
    size_t hits = 0;
    int32_t stack[128];
    int sp = 0;
    stack[sp++] = 0;
    while (sp) {
        const bvh_node *n = &b->nodes[stack[--sp]];
        if (!ray_box(n, o, inv)) continue;
        if (n->left >= 0) {
            if (sp + 2 <= 128) { stack[sp++] = n->left; stack[sp++] = n->right; }
            continue;
        }
        for (int32_t i = n->first; i < n->first + n->count; i++) {
            double a[3], bb[3], c[3], e1[3], e2[3], pv[3], tv[3], qv[3];
            tri_vertices(b, b->tri[i], a, bb, c);
            for (int k = 0; k < 3; k++) { e1[k] = bb[k] - a[k]; e2[k] = c[k] - a[k]; tv[k] = o[k] - a[k]; }
            pv[0] = d[1] * e2[2] - d[2] * e2[1]; pv[1] = d[2] * e2[0] - d[0] * e2[2]; pv[2] = d[0] * e2[1] - d[1] * e2[0];
            double det = e1[0] * pv[0] + e1[1] * pv[1] + e1[2] * pv[2];
            if (det == 0) continue;
            double id = 1 / det, u = (tv[0] * pv[0] + tv[1] * pv[1] + tv[2] * pv[2]) * id;
            if (u < 0 || u > 1) continue;
            qv[0] = tv[1] * e1[2] - tv[2] * e1[1]; qv[1] = tv[2] * e1[0] - tv[0] * e1[2]; qv[2] = tv[0] * e1[1] - tv[1] * e1[0];
            double v = (d[0] * qv[0] + d[1] * qv[1] + d[2] * qv[2]) * id;
            if (v < 0 || u + v > 1) continue;
            double t = (e2[0] * qv[0] + e2[1] * qv[1] + e2[2] * qv[2]) * id;
            if (t > 0) hits++;
        }
    }
    return hits;
}

const double bvh_inside_rays[3][3] = {{0.5773502691896258, 0.5773502691896257, 0.5773502691896259},
                                      {-0.3162277660168379, 0.9486832980505138, 0.0000001},
                                      {0.1240347345892084, -0.2480694691784169, 0.9607689228305227}};

int bvh_inside(const bvh *b, const float p[3]) {
    double o[3] = {p[0], p[1], p[2]};
    /* a majority of three: when the first two rays agree the third cannot change it */
    int first = (int)(bvh_crossings(b, o, bvh_inside_rays[0]) & 1), second = (int)(bvh_crossings(b, o, bvh_inside_rays[1]) & 1);
    if (first == second) return first;
    return (int)(bvh_crossings(b, o, bvh_inside_rays[2]) & 1);
}
