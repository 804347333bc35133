#include "geom/hiergrid.h"

#include <stdlib.h>
#include <string.h>

typedef struct {
    const hg_config *c;
    hg_grid *g;
    size_t n1;             /* points per side */
    float *pts, *out;
    size_t *idx, nq;       /* queued point indices */
} hg_run;

static inline size_t at(size_t n1, size_t i, size_t j, size_t k) { return (k * n1 + j) * n1 + i; }

static int flush(hg_run *h, ts_err *err) {
    if (!h->nq) return TS_OK;
    int rc = h->c->field(h->c->ctx, h->pts, h->nq, h->out, err);
    for (size_t q = 0; !rc && q < h->nq; q++) h->g->values[h->idx[q]] = h->out[q];
    h->g->evaluations += h->nq;
    h->nq = 0;
    return rc;
}

static int queue(hg_run *h, size_t i, size_t j, size_t k, ts_err *err) {
    const hg_config *c = h->c;
    double step = (c->hi - c->lo) / c->res;
    float *p = h->pts + 3 * h->nq;
    p[0] = (float)(c->lo + step * (double)i), p[1] = (float)(c->lo + step * (double)j), p[2] = (float)(c->lo + step * (double)k);
    h->idx[h->nq++] = at(h->n1, i, j, k);
    return h->nq == c->batch ? flush(h, err) : TS_OK;
}

static int side(const hg_config *c, float v) { return v > c->iso; }

/* cells at stride s whose 8 corners are not all on one side */
static uint8_t *straddling(const hg_run *h, size_t s, size_t m) {
    uint8_t *a = calloc(m * m * m, 1);
    if (!a) return NULL;
    const float *v = h->g->values;
    for (size_t ck = 0; ck < m; ck++)
        for (size_t cj = 0; cj < m; cj++)
            for (size_t ci = 0; ci < m; ci++) {
                int first = side(h->c, v[at(h->n1, ci * s, cj * s, ck * s)]), mixed = 0;
                for (int q = 1; q < 8 && !mixed; q++)
                    mixed = side(h->c, v[at(h->n1, (ci + (q & 1)) * s, (cj + (q >> 1 & 1)) * s, (ck + (q >> 2)) * s)]) != first;
                a[(ck * m + cj) * m + ci] = (uint8_t)mixed;
            }
    return a;
}

static uint8_t *dilate(const uint8_t *a, size_t m) {
    uint8_t *d = calloc(m * m * m, 1);
    if (!d) return NULL;
    for (size_t k = 0; k < m; k++)
        for (size_t j = 0; j < m; j++)
            for (size_t i = 0; i < m; i++) {
                if (!a[(k * m + j) * m + i]) continue;
                for (int dk = -1; dk <= 1; dk++)
                    for (int dj = -1; dj <= 1; dj++)
                        for (int di = -1; di <= 1; di++) {
                            long x = (long)i + di, y = (long)j + dj, z = (long)k + dk;
                            if (x < 0 || y < 0 || z < 0 || x >= (long)m || y >= (long)m || z >= (long)m) continue;
                            d[((size_t)z * m + (size_t)y) * m + (size_t)x] = 1;
                        }
            }
    return d;
}

/* the trilinear value at point (i, j, k) (stride s/2) from its stride-s cell's corners */
static float interpolate(const hg_run *h, size_t s, size_t i, size_t j, size_t k) {
    size_t i0 = i / s * s, j0 = j / s * s, k0 = k / s * s;
    size_t i1 = i0 + s < h->n1 ? i0 + s : i0, j1 = j0 + s < h->n1 ? j0 + s : j0, k1 = k0 + s < h->n1 ? k0 + s : k0;
    double fx = (double)(i - i0) / s, fy = (double)(j - j0) / s, fz = (double)(k - k0) / s;
    const float *v = h->g->values;
    double c00 = v[at(h->n1, i0, j0, k0)] * (1 - fx) + v[at(h->n1, i1, j0, k0)] * fx, c10 = v[at(h->n1, i0, j1, k0)] * (1 - fx) + v[at(h->n1, i1, j1, k0)] * fx;
    double c01 = v[at(h->n1, i0, j0, k1)] * (1 - fx) + v[at(h->n1, i1, j0, k1)] * fx, c11 = v[at(h->n1, i0, j1, k1)] * (1 - fx) + v[at(h->n1, i1, j1, k1)] * fx;
    return (float)((c00 * (1 - fy) + c10 * fy) * (1 - fz) + (c01 * (1 - fy) + c11 * fy) * fz);
}

/* from stride s to s/2: evaluate the points of the active cells, interpolate the rest */
static int refine(hg_run *h, size_t s, uint8_t *known, ts_err *err) {
    size_t m = (size_t)h->c->res / s, half = s / 2, n1 = h->n1;
    uint8_t *a = straddling(h, s, m), *d = a ? dilate(a, m) : NULL;
    free(a);
    if (!d) return ts_fail(err, TS_EINTERNAL, "out of memory for %zu^3 cells", m);
    int rc = TS_OK;
    for (size_t ck = 0; ck < m && !rc; ck++)
        for (size_t cj = 0; cj < m && !rc; cj++)
            for (size_t ci = 0; ci < m && !rc; ci++) {
                if (!d[(ck * m + cj) * m + ci]) continue;
                for (size_t k = ck * s; k <= (ck + 1) * s && !rc; k += half)
                    for (size_t j = cj * s; j <= (cj + 1) * s && !rc; j += half)
                        for (size_t i = ci * s; i <= (ci + 1) * s && !rc; i += half) {
                            size_t x = at(n1, i, j, k);
                            if (known[x]) continue;
                            known[x] = 1;
                            rc = queue(h, i, j, k, err);
                        }
            }
    if (!rc) rc = flush(h, err);
    for (size_t k = 0; k < n1 && !rc; k += half)
        for (size_t j = 0; j < n1; j += half)
            for (size_t i = 0; i < n1; i += half) {
                size_t x = at(n1, i, j, k);
                if (known[x]) continue;
                h->g->values[x] = interpolate(h, s, i, j, k);
                known[x] = 1;
            }
    free(d);
    return rc;
}

int hg_sample(const hg_config *c, hg_grid *g, ts_err *err) {
    memset(g, 0, sizeof *g);
    if (c->res0 < 1 || c->res < c->res0 || c->res % c->res0 || ((c->res / c->res0) & (c->res / c->res0 - 1)))
        return ts_fail(err, TS_EINPUT, "resolution %d must be res0 %d times a power of two", c->res, c->res0);
    hg_run h = {.c = c, .g = g, .n1 = (size_t)c->res + 1};
    size_t total = h.n1 * h.n1 * h.n1, batch = c->batch ? c->batch : 65536;
    hg_config cc = *c;
    cc.batch = batch;
    h.c = &cc;
    g->values = malloc(total * sizeof *g->values);
    uint8_t *known = calloc(total, 1);
    h.pts = malloc(batch * 3 * sizeof *h.pts), h.out = malloc(batch * sizeof *h.out), h.idx = malloc(batch * sizeof *h.idx);
    int rc = TS_OK;
    if (!g->values || !known || !h.pts || !h.out || !h.idx) rc = ts_fail(err, TS_EINTERNAL, "out of memory for a %d^3 grid", c->res);
    size_t s = c->dense ? 1 : (size_t)(c->res / c->res0);
    for (size_t k = 0; k < h.n1 && !rc; k += s)
        for (size_t j = 0; j < h.n1 && !rc; j += s)
            for (size_t i = 0; i < h.n1 && !rc; i += s) {
                known[at(h.n1, i, j, k)] = 1;
                rc = queue(&h, i, j, k, err);
            }
    if (!rc) rc = flush(&h, err);
    for (; s > 1 && !rc; s /= 2) rc = refine(&h, s, known, err);
    free(known), free(h.pts), free(h.out), free(h.idx);
    if (rc) hg_free(g);
    return rc;
}

void hg_free(hg_grid *g) {
    free(g->values);
    g->values = NULL;
}

int hg_bricks(const hg_config *c, const hg_grid *g, int brick, int32_t **coords, float **values, size_t *nbricks, ts_err *err) {
    size_t res = (size_t)c->res, n1 = res + 1, nb = (res + (size_t)brick - 1) / (size_t)brick, b1 = (size_t)brick + 1;
    hg_run h = {.c = c, .g = (hg_grid *)g, .n1 = n1};
    uint8_t *a = straddling(&h, 1, res), *use = calloc(nb * nb * nb, 1);
    *coords = NULL, *values = NULL, *nbricks = 0;
    if (!a || !use) { free(a), free(use); return ts_fail(err, TS_EINTERNAL, "out of memory"); }
    size_t count = 0;
    for (size_t k = 0; k < res; k++)
        for (size_t j = 0; j < res; j++)
            for (size_t i = 0; i < res; i++)
                if (a[(k * res + j) * res + i]) {
                    size_t b = ((k / brick) * nb + j / brick) * nb + i / brick;
                    count += !use[b];
                    use[b] = 1;
                }
    free(a);
    *coords = malloc((count + 1) * 3 * sizeof **coords);
    *values = malloc((count + 1) * b1 * b1 * b1 * sizeof **values);
    if (!*coords || !*values) { free(use), free(*coords), free(*values); *coords = NULL, *values = NULL; return ts_fail(err, TS_EINTERNAL, "out of memory"); }
    size_t q = 0;
    for (size_t bk = 0; bk < nb; bk++)
        for (size_t bj = 0; bj < nb; bj++)
            for (size_t bi = 0; bi < nb; bi++) {
                if (!use[(bk * nb + bj) * nb + bi]) continue;
                int32_t *co = *coords + 3 * q;
                co[0] = (int32_t)bi, co[1] = (int32_t)bj, co[2] = (int32_t)bk;
                float *v = *values + q * b1 * b1 * b1;
                /* samples past the grid's edge repeat the last one: no crossing there */
                for (size_t z = 0; z < b1; z++)
                    for (size_t y = 0; y < b1; y++)
                        for (size_t x = 0; x < b1; x++) {
                            size_t gi = bi * brick + x, gj = bj * brick + y, gk = bk * brick + z;
                            gi = gi < n1 ? gi : n1 - 1, gj = gj < n1 ? gj : n1 - 1, gk = gk < n1 ? gk : n1 - 1;
                            v[(z * b1 + y) * b1 + x] = g->values[at(n1, gi, gj, gk)];
                        }
                q++;
            }
    free(use);
    *nbricks = q;
    return TS_OK;
}
