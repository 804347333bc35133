#include "geom/kdtree.h"

#include <float.h>
#include <stdlib.h>
#include <string.h>

enum { KD_LEAF = 12 };

/* node k: range [lo,hi); children 2k+1 (left [lo,mid)) and 2k+2 ([mid+1,hi)), point mid is the split */
static void select_median(float *p, int32_t *ix, size_t lo, size_t hi, size_t k, int d) {
    while (hi - lo > 1) {
        float pivot = p[3 * ((lo + hi) / 2) + d];
        size_t i = lo, j = hi - 1;
        while (i <= j) {
            while (p[3 * i + d] < pivot) i++;
            while (p[3 * j + d] > pivot) j--;
            if (i <= j) {
                for (int c = 0; c < 3; c++) { float x = p[3 * i + c]; p[3 * i + c] = p[3 * j + c]; p[3 * j + c] = x; }
                int32_t x = ix[i]; ix[i] = ix[j]; ix[j] = x;
                i++;
                if (j == 0) break;
                j--;
            }
        }
        if (k <= j) hi = j + 1;
        else if (k >= i) lo = i;
        else return;
    }
}

static void build(kdtree *t, size_t node, size_t lo, size_t hi) {
    if (hi - lo <= KD_LEAF || node >= t->nnodes) return;
    float mn[3] = {FLT_MAX, FLT_MAX, FLT_MAX}, mx[3] = {-FLT_MAX, -FLT_MAX, -FLT_MAX};
    for (size_t i = lo; i < hi; i++)
        for (int c = 0; c < 3; c++) {
            float v = t->pts[3 * i + c];
            if (v < mn[c]) mn[c] = v;
            if (v > mx[c]) mx[c] = v;
        }
    int d = 0;
    for (int c = 1; c < 3; c++) if (mx[c] - mn[c] > mx[d] - mn[d]) d = c;
    t->dim[node] = (unsigned char)d;
    size_t mid = lo + (hi - lo) / 2;
    select_median(t->pts, t->index, lo, hi, mid, d);
    build(t, 2 * node + 1, lo, mid);
    build(t, 2 * node + 2, mid + 1, hi);
}

int kd_build(kdtree *t, const float *pts, size_t n, ts_err *err) {
    memset(t, 0, sizeof *t);
    t->n = n;
    t->pts = ts_malloc((n + 1) * 3 * sizeof(float), err);
    t->index = ts_malloc((n + 1) * sizeof(int32_t), err);
    size_t nodes = 1;
    while (nodes < 2 * (n / KD_LEAF + 1)) nodes <<= 1;
    t->nnodes = 2 * nodes;
    t->dim = ts_calloc(t->nnodes, 1, err);
    if (!t->pts || !t->index || !t->dim) { kd_free(t); return TS_EINTERNAL; }
    memcpy(t->pts, pts, n * 3 * sizeof(float));
    for (size_t i = 0; i < n; i++) t->index[i] = (int32_t)i;
    build(t, 0, 0, n);
    return TS_OK;
}

void kd_free(kdtree *t) {
    free(t->pts);
    free(t->index);
    free(t->dim);
    memset(t, 0, sizeof *t);
}

typedef struct {
    const kdtree *t;
    float q[3];
    float best;
    size_t best_i;
} query;

static inline float d2(const float *a, const float *b) {
    float x = a[0] - b[0], y = a[1] - b[1], z = a[2] - b[2];
    return x * x + y * y + z * z;
}

static void search(query *Q, size_t node, size_t lo, size_t hi) {
    const float *P = Q->t->pts;
    if (hi - lo <= KD_LEAF || node >= Q->t->nnodes) {
        for (size_t i = lo; i < hi; i++) {
            float d = d2(P + 3 * i, Q->q);
            if (d < Q->best) { Q->best = d; Q->best_i = i; }
        }
        return;
    }
    size_t mid = lo + (hi - lo) / 2;
    int d = Q->t->dim[node];
    float diff = Q->q[d] - P[3 * mid + d];
    float dm = d2(P + 3 * mid, Q->q);
    if (dm < Q->best) { Q->best = dm; Q->best_i = mid; }
    if (diff < 0) {
        search(Q, 2 * node + 1, lo, mid);
        if (diff * diff < Q->best) search(Q, 2 * node + 2, mid + 1, hi);
    } else {
        search(Q, 2 * node + 2, mid + 1, hi);
        if (diff * diff < Q->best) search(Q, 2 * node + 1, lo, mid);
    }
}

float kd_nearest(const kdtree *t, const float q[3], int32_t *idx) {
    query Q = {t, {q[0], q[1], q[2]}, FLT_MAX, 0};
    if (t->n) search(&Q, 0, 0, t->n);
    if (idx) *idx = t->n ? t->index[Q.best_i] : -1;
    return Q.best;
}

