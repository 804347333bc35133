#include "nn/planeset.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nn/h5.h"
#include "nn/mlp.h"

void planeset_free(planeset *p) {
    free(p->planes);
    h5_free_strings(p->ids, p->nids), h5_free_strings(p->domains, p->nids), h5_free_strings(p->splits, p->nids);
    free(p->loss), free(p->order);
    memset(p, 0, sizeof *p); /* freeing twice is harmless */
}

int planeset_read(const char *path, planeset *p, ts_err *err) {
    memset(p, 0, sizeof *p);
    h5file f;
    int rc = h5_open_read(&f, path, err);
    if (rc) return rc;
    size_t n, dims[H5T_MAX_RANK], nd = 0, ns = 0;
    int rank = 0;
    rc = h5_read_f32(&f, "planes", &p->planes, &n, &rank, dims, err);
    if (!rc && (rank != 5 || dims[1] != 3 || dims[3] != dims[4]))
        rc = ts_fail(err, TS_EINPUT, "%s: /planes has rank %d, expected [N, 3, C, R, R]", path, rank);
    if (!rc) p->N = dims[0], p->C = (int)dims[2], p->R = (int)dims[3];
    if (!rc) rc = h5_read_strings(&f, "ids", &p->ids, &p->nids, err);
    if (!rc) rc = h5_read_strings(&f, "domains", &p->domains, &nd, err);
    if (!rc) rc = h5_read_strings(&f, "splits", &p->splits, &ns, err);
    if (!rc && (p->nids != p->N || nd != p->N || ns != p->N))
        rc = ts_fail(err, TS_EINPUT, "%s: %zu planes but %zu ids, %zu domains, %zu splits", path, p->N, p->nids, nd, ns);
    if (!rc) rc = h5_get_attr_f64(&f, "fourier_features", &p->M, err);
    if (!rc) rc = h5_get_attr_f64(&f, "hidden", &p->H, err);
    if (!rc) rc = h5_get_attr_f64(&f, "bound", &p->bound, err);
    if (!rc) rc = h5_get_attr(&f, "loss", &p->loss, err);
    if (!rc) rc = h5_get_attr(&f, "plane_order", &p->order, err);
    h5_close(&f);
    /* a NaN or Inf would flow through every later stage into a published result */
    size_t per = rc ? 0 : 3 * (size_t)p->C * p->R * p->R;
    for (size_t s = 0; !rc && s < p->N; s++)
        for (size_t i = 0; i < per; i++)
            if (!isfinite(p->planes[s * per + i])) {
                rc = ts_fail(err, TS_EINPUT, "%s: shape %s (row %zu) has a non-finite value (%g) in /planes", path, p->ids[s], s, p->planes[s * per + i]);
                break;
            }
    if (rc) planeset_free(p);
    return rc;
}


/* the string lists grow by src's entries, copied; on failure dst is as it was */
static int append_strings(char ***dst, size_t n, char *const *src, size_t m) {
    char **v = realloc(*dst, (n + m + 1) * sizeof *v);
    if (!v) return -1;
    *dst = v;
    size_t k = 0;
    for (; k < m && (v[n + k] = strdup(src[k])); k++) {}
    if (k < m) {
        for (size_t i = 0; i < k; i++) free(v[n + i]);
        return -1;
    }
    v[n + m] = NULL;
    return 0;
}

int planeset_append(planeset *dst, const planeset *src, const char *dst_path, const char *src_path, ts_err *err) {
    if (src->C != dst->C || src->R != dst->R)
        return ts_fail(err, TS_EINPUT, "%s: planes of C %d, R %d, but %s has C %d, R %d", src_path, src->C, src->R, dst_path, dst->C, dst->R);
    size_t per = 3 * (size_t)dst->C * dst->R * dst->R, n = dst->N, m = src->N;
    float *planes = realloc(dst->planes, (n + m ? n + m : 1) * per * sizeof *planes);
    if (!planes) return ts_fail(err, TS_EINTERNAL, "out of memory");
    dst->planes = planes;
    memcpy(planes + n * per, src->planes, m * per * sizeof *planes);
    if (append_strings(&dst->ids, n, src->ids, m)) return ts_fail(err, TS_EINTERNAL, "out of memory");
    if (append_strings(&dst->domains, n, src->domains, m)) {
        for (size_t i = 0; i < m; i++) free(dst->ids[n + i]), dst->ids[n + i] = NULL;
        return ts_fail(err, TS_EINTERNAL, "out of memory");
    }
    if (append_strings(&dst->splits, n, src->splits, m)) {
        for (size_t i = 0; i < m; i++) free(dst->ids[n + i]), free(dst->domains[n + i]), dst->ids[n + i] = dst->domains[n + i] = NULL;
        return ts_fail(err, TS_EINTERNAL, "out of memory");
    }
    dst->N = dst->nids = n + m;
    return TS_OK;
}

int planeset_write_meta(const h5file *f, const planeset *p, ts_err *err) {
    int rc = h5_write_strings(f, "ids", (const char *const *)p->ids, p->N, err);
    if (!rc) rc = h5_write_strings(f, "domains", (const char *const *)p->domains, p->N, err);
    if (!rc) rc = h5_write_strings(f, "splits", (const char *const *)p->splits, p->N, err);
    if (!rc) rc = h5_set_attr_f64(f, "R", p->R, err);
    if (!rc) rc = h5_set_attr_f64(f, "C", p->C, err);
    if (!rc) rc = h5_set_attr_f64(f, "fourier_features", p->M, err);
    if (!rc) rc = h5_set_attr_f64(f, "hidden", p->H, err);
    if (!rc) rc = h5_set_attr_f64(f, "bound", p->bound, err);
    if (!rc) rc = h5_set_attr(f, "loss", p->loss ? p->loss : "l2", err);
    if (!rc) rc = h5_set_attr(f, "plane_order", p->order ? p->order : "xy,xz,yz", err);
    return rc;
}

int planeset_create_planes(const h5file *f, size_t N, int C, int R, ts_err *err) {
    size_t dims[5] = {N, 3, (size_t)C, (size_t)R, (size_t)R}, chunk[5] = {1, 3, (size_t)C, (size_t)R, (size_t)R};
    return h5_create_f32(f, "planes", 5, dims, chunk, err);
}

int planeset_write_decoder(const h5file *f, const nn_arena *a, size_t limit, ts_err *err) {
    int rc = TS_OK;
    for (size_t i = 0; i < a->np && !rc; i++) {
        const nn_param *q = &a->p[i];
        if (q->off >= limit) continue;
        char name[200];
        snprintf(name, sizeof name, "decoder/%s", q->name);
        rc = h5_write_f32(f, name, a->params + q->off, q->rank, q->dims, err);
    }
    return rc;
}

int planeset_load_decoder(nn_arena *a, const char *path, const planeset *p, ts_err *err) {
    arena_init(a);
    decoder d;
    decoder_register(&d, a, p->C, p->R, (int)p->M, (int)p->H);
    int rc = arena_alloc(a, err);
    if (!rc) rc = arena_load(a, path, "decoder", NULL, err);
    decoder_free(&d);
    return rc;
}

void planeset_describe(const planeset *p, char *out, size_t cap) {
    size_t used = 0;
    out[0] = 0;
    for (size_t i = 0; i < p->N && used < cap; i++) {
        int seen = 0;
        for (size_t j = 0; j < i && !seen; j++) seen = !strcmp(p->domains[j], p->domains[i]);
        if (seen) continue;
        used += (size_t)snprintf(out + used, cap - used, "%s%s (", used ? ", " : "", p->domains[i]);
        /* the domain's splits, in order of first appearance */
        int first = 1;
        for (size_t k = i; k < p->N && used < cap; k++) {
            if (strcmp(p->domains[k], p->domains[i])) continue;
            int dup = 0;
            for (size_t j = i; j < k && !dup; j++) dup = !strcmp(p->domains[j], p->domains[i]) && !strcmp(p->splits[j], p->splits[k]);
            if (dup) continue;
            size_t c = 0;
            for (size_t j = i; j < p->N; j++) c += !strcmp(p->domains[j], p->domains[i]) && !strcmp(p->splits[j], p->splits[k]);
            used += (size_t)snprintf(out + used, cap - used, "%s%zu %s", first ? "" : ", ", c, p->splits[k]);
            first = 0;
        }
        if (used < cap) used += (size_t)snprintf(out + used, cap - used, ")");
    }
    if (!p->N) snprintf(out, cap, "no shapes");
}

void planes_denormalize(float *x, size_t count, int C, int R, const float *lo, const float *hi) {
    size_t RR = (size_t)R * R, per = 3 * (size_t)C * RR;
    for (size_t s = 0; s < count; s++)
        for (int q = 0; q < 3 * C; q++) {
            int c = q % C;
            float *p = x + s * per + (size_t)q * RR;
            for (size_t i = 0; i < RR; i++) p[i] = lo[c] + (p[i] + 1) * 0.5f * (hi[c] - lo[c]);
        }
}

int planeset_read_bounds(const char *path, int C, float **lo, float **hi, int *had, ts_err *err) {
    h5file f;
    *lo = *hi = NULL, *had = 0;
    int rc = h5_open_read(&f, path, err);
    if (rc) return rc;
    int has = h5_exists(&f, "stats/lo") && h5_exists(&f, "stats/hi");
    size_t nl = 0, nh = 0;
    if (has) rc = h5_read_f32(&f, "stats/lo", lo, &nl, NULL, NULL, err);
    if (has && !rc) rc = h5_read_f32(&f, "stats/hi", hi, &nh, NULL, NULL, err);
    h5_close(&f);
    if (has && !rc && (nl != (size_t)C || nh != (size_t)C))
        rc = ts_fail(err, TS_EINPUT, "%s: /stats/lo and /stats/hi have %zu and %zu values for C = %d", path, nl, nh, C);
    if (rc) { free(*lo), free(*hi); *lo = *hi = NULL; return rc; }
    *had = has;
    return TS_OK;
}

int planeset_denormalize_file(const char *path, planeset *p, int *had, ts_err *err) {
    float *lo, *hi;
    int rc = planeset_read_bounds(path, p->C, &lo, &hi, had, err);
    if (!rc && *had) planes_denormalize(p->planes, p->N, p->C, p->R, lo, hi);
    free(lo), free(hi);
    return rc;
}
