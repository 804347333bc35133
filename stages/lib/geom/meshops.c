#include "geom/meshops.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* --- union-find --- */
static int32_t uf_find(int32_t *p, int32_t x) {
    while (p[x] != x) { p[x] = p[p[x]]; x = p[x]; }
    return x;
}
static void uf_union(int32_t *p, int32_t a, int32_t b) {
    a = uf_find(p, a);
    b = uf_find(p, b);
    if (a != b) { if (a < b) p[b] = a; else p[a] = b; }
}

static const float *g_sort_v;
static int cmp_vertex(const void *a, const void *b) {
    const float *p = g_sort_v + 3 * *(const int32_t *)a, *q = g_sort_v + 3 * *(const int32_t *)b;
    for (int k = 0; k < 3; k++) if (p[k] != q[k]) return p[k] < q[k] ? -1 : 1;
    return *(const int32_t *)a - *(const int32_t *)b;
}

/* Keeps the vertices with remap[i] == i, renumbers faces; remap[i] points at the kept one. */
static void compact(mesh *m, int32_t *remap) {
    int32_t *newidx = malloc((m->nv + 1) * sizeof *newidx);
    unsigned char *used = calloc(m->nv + 1, 1);
    if (!newidx || !used) { free(newidx); free(used); m->oom = 1; return; }
    for (size_t t = 0; t < 3 * m->nf; t++) used[remap[m->f[t]]] = 1;
    size_t n = 0;
    for (size_t i = 0; i < m->nv; i++) {
        if (remap[i] == (int32_t)i && used[i]) {
            newidx[i] = (int32_t)n;
            memmove(m->v + 3 * n, m->v + 3 * i, 3 * sizeof(float));
            n++;
        } else newidx[i] = -1;
    }
    for (size_t t = 0; t < 3 * m->nf; t++) m->f[t] = newidx[remap[m->f[t]]];
    m->nv = n;
    free(newidx);
    free(used);
}

size_t mesh_drop_unused(mesh *m) {
    int32_t *remap = malloc((m->nv + 1) * sizeof *remap);
    if (!remap) { m->oom = 1; return 0; }
    for (size_t i = 0; i < m->nv; i++) remap[i] = (int32_t)i;
    size_t before = m->nv;
    compact(m, remap);
    free(remap);
    return before - m->nv;
}

size_t mesh_weld(mesh *m, double tol) {
    size_t n = m->nv;
    if (!n) return 0;
    int32_t *remap = malloc(n * sizeof *remap), *order = malloc(n * sizeof *order);
    if (!remap || !order) { free(remap); free(order); m->oom = 1; return 0; }
    for (size_t i = 0; i < n; i++) remap[i] = order[i] = (int32_t)i;
    if (tol <= 0) {
        g_sort_v = m->v;
        qsort(order, n, sizeof *order, cmp_vertex);
        for (size_t i = 1; i < n; i++) {
            const float *p = m->v + 3 * order[i], *q = m->v + 3 * order[i - 1];
            if (p[0] == q[0] && p[1] == q[1] && p[2] == q[2]) remap[order[i]] = remap[order[i - 1]];
        }
    } else {
        /* grid of cell tol: a vertex merges into the first earlier vertex within tol */
        size_t cap = 1;
        while (cap < 2 * n) cap <<= 1;
        int64_t *keys = malloc(cap * sizeof *keys);
        int32_t *head = malloc(cap * sizeof *head), *next = malloc(n * sizeof *next);
        if (!keys || !head || !next) { free(keys); free(head); free(next); free(remap); free(order); m->oom = 1; return 0; }
        for (size_t i = 0; i < cap; i++) { keys[i] = INT64_MIN; head[i] = -1; }
        double t2 = tol * tol;
        for (size_t i = 0; i < n; i++) {
            const float *p = m->v + 3 * i;
            int64_t c[3];
            for (int k = 0; k < 3; k++) c[k] = (int64_t)floor(p[k] / tol);
            int32_t found = -1;
            for (int dx = -1; dx <= 1 && found < 0; dx++)
                for (int dy = -1; dy <= 1 && found < 0; dy++)
                    for (int dz = -1; dz <= 1 && found < 0; dz++) {
                        int64_t key = ((c[0] + dx) * 73856093) ^ ((c[1] + dy) * 19349663) ^ ((c[2] + dz) * 83492791);
                        size_t h = (size_t)((uint64_t)key * 0x9e3779b97f4a7c15ULL >> 20) & (cap - 1);
                        while (keys[h] != INT64_MIN && keys[h] != key) h = (h + 1) & (cap - 1);
                        for (int32_t j = keys[h] == key ? head[h] : -1; j >= 0; j = next[j]) {
                            const float *q = m->v + 3 * j;
                            double d = 0;
                            for (int k = 0; k < 3; k++) d += ((double)p[k] - q[k]) * ((double)p[k] - q[k]);
                            if (d <= t2) { found = j; break; }
                        }
                    }
            if (found >= 0) { remap[i] = found; continue; }
            int64_t key = (c[0] * 73856093) ^ (c[1] * 19349663) ^ (c[2] * 83492791);
            size_t h = (size_t)((uint64_t)key * 0x9e3779b97f4a7c15ULL >> 20) & (cap - 1);
            while (keys[h] != INT64_MIN && keys[h] != key) h = (h + 1) & (cap - 1);
            if (keys[h] == INT64_MIN) { keys[h] = key; head[h] = -1; }
            next[i] = head[h];
            head[h] = (int32_t)i;
        }
        free(keys);
        free(head);
        free(next);
    }
    size_t merged = 0;
    for (size_t i = 0; i < n; i++) merged += remap[i] != (int32_t)i;
    size_t before = m->nv;
    compact(m, remap);
    free(remap);
    free(order);
    (void)before;
    return merged;
}

static int cmp_tri(const void *a, const void *b) {
    const int32_t *p = a, *q = b;
    for (int k = 0; k < 4; k++) if (p[k] != q[k]) return p[k] < q[k] ? -1 : 1;
    return 0;
}

size_t mesh_drop_collapsed(mesh *m) {
    size_t n = 0;
    for (size_t t = 0; t < m->nf; t++) {
        const int32_t *f = m->f + 3 * t;
        if (f[0] == f[1] || f[1] == f[2] || f[0] == f[2]) continue;
        memmove(m->f + 3 * n, f, 3 * sizeof(int32_t));
        n++;
    }
    size_t dropped = m->nf - n;
    m->nf = n;
    return dropped;
}

size_t mesh_drop_degenerate(mesh *m) {
    /* rows: sorted vertex triple + original index, to find repeats */
    int32_t (*rows)[4] = malloc((m->nf + 1) * sizeof *rows);
    unsigned char *drop = calloc(m->nf + 1, 1);
    if (!rows || !drop) { free(rows); free(drop); m->oom = 1; return 0; }
    for (size_t t = 0; t < m->nf; t++) {
        int32_t a = m->f[3 * t], b = m->f[3 * t + 1], c = m->f[3 * t + 2];
        const float *pa = m->v + 3 * a, *pb = m->v + 3 * b, *pc = m->v + 3 * c;
        double u[3], w[3];
        for (int k = 0; k < 3; k++) { u[k] = (double)pb[k] - pa[k]; w[k] = (double)pc[k] - pa[k]; }
        double cx = u[1] * w[2] - u[2] * w[1], cy = u[2] * w[0] - u[0] * w[2], cz = u[0] * w[1] - u[1] * w[0];
        if (a == b || b == c || a == c || cx * cx + cy * cy + cz * cz == 0) drop[t] = 1;
        int32_t s[3] = {a, b, c};
        for (int i = 1; i < 3; i++) for (int j = i; j > 0 && s[j - 1] > s[j]; j--) { int32_t x = s[j]; s[j] = s[j - 1]; s[j - 1] = x; }
        rows[t][0] = s[0]; rows[t][1] = s[1]; rows[t][2] = s[2]; rows[t][3] = (int32_t)t;
    }
    qsort(rows, m->nf, sizeof *rows, cmp_tri);
    for (size_t i = 1; i < m->nf; i++)
        if (!memcmp(rows[i], rows[i - 1], 3 * sizeof(int32_t))) drop[rows[i][3]] = 1;
    size_t n = 0, dropped = 0;
    for (size_t t = 0; t < m->nf; t++) {
        if (drop[t]) { dropped++; continue; }
        memmove(m->f + 3 * n, m->f + 3 * t, 3 * sizeof(int32_t));
        n++;
    }
    m->nf = n;
    free(rows);
    free(drop);
    return dropped;
}

size_t mesh_components(const mesh *m, int32_t *face_label) {
    int32_t *p = malloc((m->nv + 1) * sizeof *p), *lab = malloc((m->nv + 1) * sizeof *lab);
    if (!p || !lab) { free(p); free(lab); return 0; }
    for (size_t i = 0; i < m->nv; i++) { p[i] = (int32_t)i; lab[i] = -1; }
    for (size_t t = 0; t < m->nf; t++) {
        uf_union(p, m->f[3 * t], m->f[3 * t + 1]);
        uf_union(p, m->f[3 * t], m->f[3 * t + 2]);
    }
    size_t n = 0;
    for (size_t t = 0; t < m->nf; t++) {
        int32_t r = uf_find(p, m->f[3 * t]);
        if (lab[r] < 0) lab[r] = (int32_t)n++;
        if (face_label) face_label[t] = lab[r];
    }
    free(p);
    free(lab);
    return n;
}

size_t mesh_component_volumes(const mesh *m, int32_t *face_label, double **vol) {
    int32_t *lab = face_label ? face_label : malloc((m->nf + 1) * sizeof *lab);
    *vol = NULL;
    if (!lab) return 0;
    size_t nc = mesh_components(m, lab);
    *vol = calloc(nc + 1, sizeof **vol);
    for (size_t f = 0; *vol && f < m->nf; f++) {
        const float *a = m->v + 3 * m->f[3 * f], *b = m->v + 3 * m->f[3 * f + 1], *c = m->v + 3 * m->f[3 * f + 2];
        (*vol)[lab[f]] += (a[0] * ((double)b[1] * c[2] - (double)b[2] * c[1]) - a[1] * ((double)b[0] * c[2] - (double)b[2] * c[0]) +
                           a[2] * ((double)b[0] * c[1] - (double)b[1] * c[0])) / 6.0;
    }
    if (lab != face_label) free(lab);
    return nc;
}

int mesh_parts(const mesh *m, double *volume, double *largest_share, size_t *components) {
    double *vol = NULL;
    size_t nc = mesh_component_volumes(m, NULL, &vol);
    if (!vol) return -1;
    double total = 0, big = 0;
    for (size_t k = 0; k < nc; k++) total += vol[k], big = vol[k] > big ? vol[k] : big;
    free(vol);
    *volume = total, *largest_share = total > 0 ? big / total : 1, *components = nc;
    return 0;
}

static int cmp_u64(const void *a, const void *b) {
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return x < y ? -1 : x > y;
}

void mesh_topology_of(const mesh *m, mesh_topology *t) {
    memset(t, 0, sizeof *t);
    t->faces = m->nf;
    t->area = mesh_area(m);
    t->volume = mesh_signed_volume(m);
    size_t ne = 3 * m->nf;
    /* key: undirected edge (lo, hi) in the high bits, direction in bit 0 */
    uint64_t *e = malloc((ne + 1) * sizeof *e);
    unsigned char *used = calloc(m->nv + 1, 1);
    if (!e || !used) { free(e); free(used); t->genus = -1; return; }
    for (size_t f = 0; f < m->nf; f++)
        for (int k = 0; k < 3; k++) {
            uint32_t a = (uint32_t)m->f[3 * f + k], b = (uint32_t)m->f[3 * f + (k + 1) % 3];
            uint32_t lo = a < b ? a : b, hi = a < b ? b : a;
            e[3 * f + k] = ((uint64_t)lo << 33) | ((uint64_t)hi << 1) | (a < b);
            used[a] = 1;
        }
    qsort(e, ne, sizeof *e, cmp_u64);
    for (size_t i = 0; i < ne;) {
        size_t j = i, fwd = 0;
        while (j < ne && (e[j] >> 1) == (e[i] >> 1)) { fwd += e[j] & 1; j++; }
        size_t cnt = j - i;
        t->edges++;
        if (cnt == 1) t->boundary_edges++;
        else if (cnt > 2) t->nonmanifold_edges++;
        else if (fwd != 1) t->misoriented_edges++;
        i = j;
    }
    for (size_t v = 0; v < m->nv; v++) t->vertices += used[v];
    t->components = mesh_components(m, NULL);
    t->euler = (long)t->vertices - (long)t->edges + (long)t->faces;
    t->closed = t->boundary_edges == 0;
    t->manifold = t->nonmanifold_edges == 0;
    t->oriented = t->misoriented_edges == 0;
    t->genus = (t->closed && t->manifold) ? (2 * (long)t->components - t->euler) / 2 : -1;
    free(e);
    free(used);
}
