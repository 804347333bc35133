#include "geom/chamfer.h"

#include <float.h>
#include <immintrin.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Clouds up to this many point pairs go through the brute loop. */
#define BRUTE_PAIRS (1u << 23)

/* 16 lanes: one AVX-512 register, two AVX2 ones, four SSE ones. */
typedef float v16f __attribute__((vector_size(64)));
typedef int32_t v16i __attribute__((vector_size(64)));
#define LANES 16
#define ROWS 8 /* query points per pass over b: eight independent min chains hide vminps latency */

/* best[r] = lane-wise min over the vectors of b of |b - q[r]|^2. The
 * AVX-512 path uses vminps; the portable one a compare and a blend. */
__attribute__((target("avx512f"))) static void brute_rows_avx512(const v16f *vx, const v16f *vy, const v16f *vz, size_t nv, const v16f *qx,
                                                                 const v16f *qy, const v16f *qz, v16f *best) {
    __m512 b0 = (__m512)best[0], b1 = (__m512)best[1], b2 = (__m512)best[2], b3 = (__m512)best[3];
    __m512 b4 = (__m512)best[4], b5 = (__m512)best[5], b6 = (__m512)best[6], b7 = (__m512)best[7];
    for (size_t j = 0; j < nv; j++) {
        v16f x = vx[j], y = vy[j], z = vz[j];
#define ROW(r, acc)                                                         \
        {                                                                   \
            v16f dx = x - qx[r], dy = y - qy[r], dz = z - qz[r];            \
            acc = _mm512_min_ps(acc, (__m512)(dx * dx + dy * dy + dz * dz)); \
        }
        ROW(0, b0) ROW(1, b1) ROW(2, b2) ROW(3, b3) ROW(4, b4) ROW(5, b5) ROW(6, b6) ROW(7, b7)
#undef ROW
    }
    best[0] = (v16f)b0, best[1] = (v16f)b1, best[2] = (v16f)b2, best[3] = (v16f)b3;
    best[4] = (v16f)b4, best[5] = (v16f)b5, best[6] = (v16f)b6, best[7] = (v16f)b7;
}

/* ThreadSanitizer cannot run an ifunc resolver (it runs before the
 * sanitizer's runtime starts): one variant there */
#if defined(__SANITIZE_THREAD__)
#define CHAMFER_CLONES
#else
#define CHAMFER_CLONES __attribute__((target_clones("avx2", "default")))
#endif
CHAMFER_CLONES static void brute_rows_generic(const v16f *vx, const v16f *vy, const v16f *vz, size_t nv,
                                                                                 const v16f *qx, const v16f *qy, const v16f *qz, v16f *best) {
    for (size_t j = 0; j < nv; j++) {
        v16f x = vx[j], y = vy[j], z = vz[j];
        for (int r = 0; r < ROWS; r++) {
            v16f dx = x - qx[r], dy = y - qy[r], dz = z - qz[r];
            v16f d = dx * dx + dy * dy + dz * dz;
            v16i lt = d < best[r]; /* all ones where closer */
            best[r] = (v16f)(((v16i)d & lt) | ((v16i)best[r] & ~lt));
        }
    }
}

static void brute_rows(const v16f *vx, const v16f *vy, const v16f *vz, size_t nv, const v16f *qx, const v16f *qy, const v16f *qz, v16f *best) {
    if (__builtin_cpu_supports("avx512f")) brute_rows_avx512(vx, vy, vz, nv, qx, qy, qz, best);
    else brute_rows_generic(vx, vy, vz, nv, qx, qy, qz, best);
}

double chamfer_one_sided_brute(const float *a, size_t na, const float *b, size_t nb) {
    /* b as structure of arrays, padded to whole vectors with far-away points */
    size_t nbp = (nb + LANES - 1) / LANES * LANES;
    v16f *soa = aligned_alloc(64, 3 * (nbp ? nbp : LANES) * sizeof(float));
    if (!soa) return NAN;
    float *bx = (float *)soa, *by = bx + nbp, *bz = by + nbp;
    for (size_t j = 0; j < nbp; j++) {
        int real = j < nb;
        bx[j] = real ? b[3 * j] : 1e18f;
        by[j] = real ? b[3 * j + 1] : 1e18f;
        bz[j] = real ? b[3 * j + 2] : 1e18f;
    }
    const v16f *vx = (const v16f *)bx, *vy = (const v16f *)by, *vz = (const v16f *)bz;
    size_t nv = nbp / LANES;
    double sum = 0;
    for (size_t i0 = 0; i0 < na; i0 += ROWS) {
        v16f qx[ROWS], qy[ROWS], qz[ROWS], best[ROWS];
        for (int r = 0; r < ROWS; r++) {
            size_t i = i0 + r < na ? i0 + r : na - 1;
            for (int l = 0; l < LANES; l++) { qx[r][l] = a[3 * i]; qy[r][l] = a[3 * i + 1]; qz[r][l] = a[3 * i + 2]; best[r][l] = FLT_MAX; }
        }
        brute_rows(vx, vy, vz, nv, qx, qy, qz, best);
        for (int r = 0; r < ROWS && i0 + r < na; r++) {
            float m = best[r][0];
            for (int l = 1; l < LANES; l++) m = best[r][l] < m ? best[r][l] : m;
            sum += m;
        }
    }
    free(soa);
    return na ? sum / (double)na : 0;
}

double chamfer_one_sided_tree(const float *a, size_t na, const kdtree *b) {
    double sum = 0;
    for (size_t i = 0; i < na; i++) sum += kd_nearest(b, a + 3 * i, NULL);
    return na ? sum / (double)na : 0;
}

double chamfer_one_sided(const float *a, size_t na, const float *b, size_t nb, ts_err *err) {
    if (!nb) return ts_fail(err, TS_EINPUT, "Chamfer distance to an empty cloud"), NAN;
    if ((double)na * (double)nb <= BRUTE_PAIRS) return chamfer_one_sided_brute(a, na, b, nb);
    kdtree t;
    if (kd_build(&t, b, nb, err)) return NAN;
    double d = chamfer_one_sided_tree(a, na, &t);
    kd_free(&t);
    return d;
}

double chamfer(const float *a, size_t na, const float *b, size_t nb, ts_err *err) {
    return chamfer_one_sided(a, na, b, nb, err) + chamfer_one_sided(b, nb, a, na, err);
}

/* --- MMD ------------------------------------------------------------------ */

typedef struct {
    float lo[3], hi[3];
} box3;

static void cloud_box(const float *p, size_t n, box3 *b) {
    for (int k = 0; k < 3; k++) { b->lo[k] = FLT_MAX; b->hi[k] = -FLT_MAX; }
    for (size_t i = 0; i < n; i++)
        for (int k = 0; k < 3; k++) {
            if (p[3 * i + k] < b->lo[k]) b->lo[k] = p[3 * i + k];
            if (p[3 * i + k] > b->hi[k]) b->hi[k] = p[3 * i + k];
        }
}

/* mean over p of the squared distance to box b: never more than the mean
 * squared distance to the nearest point inside b */
static double box_bound(const float *p, size_t n, const box3 *b) {
    double s = 0;
    for (size_t i = 0; i < n; i++) {
        double d = 0;
        for (int k = 0; k < 3; k++) {
            double v = p[3 * i + k], e = v < b->lo[k] ? b->lo[k] - v : v > b->hi[k] ? v - b->hi[k] : 0;
            d += e * e;
        }
        s += d;
    }
    return s / (double)n;
}

typedef struct {
    double lb;
    size_t j;
} cand;

static int cmp_cand(const void *a, const void *b) {
    double x = ((const cand *)a)->lb, y = ((const cand *)b)->lb;
    return x < y ? -1 : x > y;
}

/* one-sided distance with an early exit once the running sum passes limit·n */
static double one_sided_limited(const float *a, size_t n, const kdtree *t, double limit) {
    double sum = 0, stop = limit * (double)n;
    for (size_t i = 0; i < n; i++) {
        sum += kd_nearest(t, a + 3 * i, NULL);
        if (sum > stop) return INFINITY;
    }
    return sum / (double)n;
}

int mmd_chamfer(const float *const *queries, size_t nq, const float *const *refs, size_t nr, size_t npts, double *mmd,
                size_t *match, ts_err *err) {
    return mmd_chamfer_each(queries, nq, refs, nr, npts, mmd, NULL, match, err);
}

int mmd_chamfer_each(const float *const *queries, size_t nq, const float *const *refs, size_t nr, size_t npts, double *mmd, double *per,
                     size_t *match, ts_err *err) {
    if (!nr || !nq || !npts) return ts_fail(err, TS_EINPUT, "MMD needs non-empty query and reference sets");
    box3 *qb = ts_malloc(nq * sizeof *qb, err), *rb = ts_malloc(nr * sizeof *rb, err);
    kdtree *qt = ts_calloc(nq, sizeof *qt, err), *rt = ts_calloc(nr, sizeof *rt, err);
    cand *c = ts_malloc(nr * sizeof *c, err);
    int rc = (!qb || !rb || !qt || !rt || !c) ? TS_EINTERNAL : TS_OK;
    for (size_t i = 0; !rc && i < nq; i++) { cloud_box(queries[i], npts, &qb[i]); rc = kd_build(&qt[i], queries[i], npts, err); }
    for (size_t j = 0; !rc && j < nr; j++) { cloud_box(refs[j], npts, &rb[j]); rc = kd_build(&rt[j], refs[j], npts, err); }
    double total = 0;
    for (size_t i = 0; !rc && i < nq; i++) {
        for (size_t j = 0; j < nr; j++) {
            c[j].j = j;
            c[j].lb = box_bound(queries[i], npts, &rb[j]) + box_bound(refs[j], npts, &qb[i]);
        }
        qsort(c, nr, sizeof *c, cmp_cand);
        double best = INFINITY;
        size_t bj = 0;
        for (size_t k = 0; k < nr && c[k].lb < best; k++) {
            size_t j = c[k].j;
            double ab = one_sided_limited(queries[i], npts, &rt[j], best);
            if (!(ab < best)) continue;
            double ba = one_sided_limited(refs[j], npts, &qt[i], best - ab);
            double d = ab + ba;
            if (d < best) { best = d; bj = j; }
        }
        total += best;
        if (per) per[i] = best;
        if (match) match[i] = bj;
    }
    if (!rc) *mmd = total / (double)nq;
    for (size_t i = 0; qt && i < nq; i++) kd_free(&qt[i]);
    for (size_t j = 0; rt && j < nr; j++) kd_free(&rt[j]);
    free(qb); free(rb); free(qt); free(rt); free(c);
    return rc;
}
