/* trishift-normalize — per-channel scaling of fitted triplanes to [-1, 1].
 *
 * Statistics (mean, std per channel over every plane, position and shape of
 * the chosen split) give bounds lo/hi = mean -+ k std; y = 2 (x - lo) /
 * (hi - lo) - 1. A value with |y| > threshold is replaced by the median (or
 * a Gaussian-weighted mean) of its 3x3 neighbourhood in its plane, and
 * clamped to +-threshold if still beyond, or (the default) clamped at once.
 * The neighbourhood replacements delete thin parts: a chair's leg or spindle
 * is a few extreme texels, and their median is the empty space around them.
 * With a `stats` input the statistics come from that set. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/stage.h"
#include "nn/arena.h"
#include "nn/h5.h"
#include "nn/planeset.h"


static int cmp_float(const void *a, const void *b) {
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

/* the replacement for an extreme value at (i, j) of one R x R plane */
static float neighbourhood(const float *pl, int R, int i, int j, int gaussian) {
    float v[9];
    int n = 0;
    double ws = 0, s = 0;
    for (int di = -1; di <= 1; di++)
        for (int dj = -1; dj <= 1; dj++) {
            int a = i + di, b = j + dj;
            if (a < 0 || a >= R || b < 0 || b >= R) continue;
            if (gaussian) {
                if (!di && !dj) continue;
                double w = exp(-0.5 * (di * di + dj * dj));
                ws += w, s += w * pl[a * R + b];
            } else {
                v[n++] = pl[a * R + b];
            }
        }
    if (gaussian) return (float)(s / ws);
    qsort(v, (size_t)n, sizeof *v, cmp_float);
    return n % 2 ? v[n / 2] : 0.5f * (v[n / 2 - 1] + v[n / 2]);
}

/* per-channel statistics and the bounds they give */
typedef struct {
    float *lo, *hi, *mean, *sd; /* [C] */
    size_t used;                /* shapes they were computed from */
} channel_stats;

static int stats_alloc(channel_stats *st, int C, ts_err *err) {
    st->lo = ts_malloc((size_t)C * sizeof(float), err), st->hi = ts_malloc((size_t)C * sizeof(float), err);
    st->mean = ts_malloc((size_t)C * sizeof(float), err), st->sd = ts_malloc((size_t)C * sizeof(float), err);
    return st->lo && st->hi && st->mean && st->sd ? TS_OK : TS_EINTERNAL;
}

static void stats_free(channel_stats *st) { free(st->lo), free(st->hi), free(st->mean), free(st->sd); }

/* another set's statistics and bounds, unchanged (the `stats` input) */
static int reuse_stats(const char *stats_in, int C, channel_stats *st, ts_err *err) {
    char sp[PATH_MAX + 32];
    snprintf(sp, sizeof sp, "%s/planes.h5", stats_in);
    h5file f;
    float *v[4] = {NULL};
    size_t nv[4] = {0};
    static const char *names[4] = {"stats/lo", "stats/hi", "stats/mean", "stats/std"};
    float *dst[4] = {st->lo, st->hi, st->mean, st->sd};
    double shapes = 0;
    int rc = h5_open_read(&f, sp, err);
    if (rc) return rc;
    for (int q = 0; q < 4 && !rc; q++) rc = h5_read_f32(&f, names[q], &v[q], &nv[q], NULL, NULL, err);
    if (!rc) rc = h5_get_attr_f64(&f, "stats_shapes", &shapes, err);
    h5_close(&f);
    for (int q = 0; q < 4 && !rc; q++)
        if (nv[q] != (size_t)C) rc = ts_fail(err, TS_EINPUT, "%s: statistics for %zu channels, the triplanes have %d", sp, nv[q], C);
    for (int q = 0; q < 4 && !rc; q++) memcpy(dst[q], v[q], (size_t)C * sizeof(float));
    st->used = (size_t)shapes;
    for (int q = 0; q < 4; q++) free(v[q]);
    return rc;
}

static int in_split(const planeset *ps, size_t n, const char *split) { return !strcmp(split, "all") || !strcmp(ps->splits[n], split); }

/* mean and std per channel over every plane and position of the split's
 * shapes (two passes, in double); bounds mean -+ k std */
static int compute_stats(const planeset *ps, const char *in_path, const char *split, double k, channel_stats *st, ts_err *err) {
    int C = ps->C;
    size_t RR = (size_t)ps->R * ps->R, per = 3 * (size_t)C * RR;
    double *mean = ts_calloc((size_t)C, sizeof *mean, err), *sd = ts_calloc((size_t)C, sizeof *sd, err), cnt = 0;
    int rc = mean && sd ? TS_OK : TS_EINTERNAL;
    st->used = 0;
    for (size_t n = 0; !rc && n < ps->N; n++) {
        if (!in_split(ps, n, split)) continue;
        st->used++, cnt += 3.0 * (double)RR;
        for (int p = 0; p < 3; p++)
            for (int c = 0; c < C; c++) {
                const float *x = ps->planes + n * per + ((size_t)p * C + c) * RR;
                for (size_t i = 0; i < RR; i++) mean[c] += x[i];
            }
    }
    if (!rc && !st->used) rc = ts_fail(err, TS_EINPUT, "%s: no shape of split '%s' to compute statistics from (split=all uses every shape)", in_path, split);
    for (int c = 0; !rc && c < C; c++) mean[c] /= cnt;
    for (size_t n = 0; !rc && n < ps->N; n++) {
        if (!in_split(ps, n, split)) continue;
        for (int p = 0; p < 3; p++)
            for (int c = 0; c < C; c++) {
                const float *x = ps->planes + n * per + ((size_t)p * C + c) * RR;
                for (size_t i = 0; i < RR; i++) sd[c] += (x[i] - mean[c]) * (x[i] - mean[c]);
            }
    }
    for (int c = 0; !rc && c < C; c++) {
        sd[c] = sqrt(sd[c] / cnt);
        if (!(sd[c] > 0)) sd[c] = 1e-12;
        st->mean[c] = (float)mean[c], st->sd[c] = (float)sd[c];
        st->lo[c] = (float)(mean[c] - k * sd[c]), st->hi[c] = (float)(mean[c] + k * sd[c]);
    }
    free(mean), free(sd);
    return rc;
}

/* scales every plane in place to [-1, 1] by the bounds and replaces the
 * values beyond the threshold (counted per shape in smoothed[]) */
static int scale_and_smooth(planeset *ps, const channel_stats *st, const char *smooth, double thr, float *smoothed, size_t *total, ts_err *err) {
    int C = ps->C, R = ps->R, gaussian = !strcmp(smooth, "gaussian");
    size_t RR = (size_t)R * R, per = 3 * (size_t)C * RR;
    float *tmp = ts_malloc(RR * sizeof *tmp, err);
    if (!tmp) return TS_EINTERNAL;
    *total = 0;
    for (size_t n = 0; n < ps->N; n++)
        for (int p = 0; p < 3; p++)
            for (int c = 0; c < C; c++) {
                float *x = ps->planes + n * per + ((size_t)p * C + c) * RR;
                double span = (double)st->hi[c] - st->lo[c];
                for (size_t i = 0; i < RR; i++) x[i] = (float)(2.0 * ((double)x[i] - st->lo[c]) / span - 1.0);
                if (!strcmp(smooth, "none")) continue;
                if (!strcmp(smooth, "clamp")) {
                    for (size_t i = 0; i < RR; i++) {
                        if (fabs(x[i]) <= thr) continue;
                        x[i] = x[i] > 0 ? (float)thr : (float)-thr;
                        smoothed[n] += 1;
                        (*total)++;
                    }
                    continue;
                }
                memcpy(tmp, x, RR * sizeof *tmp);
                for (int i = 0; i < R; i++)
                    for (int j = 0; j < R; j++) {
                        if (fabs(tmp[i * R + j]) <= thr) continue;
                        float r = neighbourhood(tmp, R, i, j, gaussian);
                        x[i * R + j] = r > thr ? (float)thr : r < -thr ? (float)-thr : r;
                        smoothed[n] += 1;
                        (*total)++;
                    }
            }
    free(tmp);
    return TS_OK;
}

/* the params, bound once (bind_params) */
typedef struct {
    const char *split, *smooth;
    double k, threshold;
} normalize_params;

static void bind_params(normalize_params *P, const stage_ctx *ctx) {
    P->split = stage_str(ctx, "split"), P->smooth = stage_str(ctx, "smooth");
    P->k = stage_float(ctx, "k"), P->threshold = stage_float(ctx, "threshold");
}

typedef struct {
    const planeset *ps;
    const channel_stats *st;
    const float *smoothed;
    const nn_arena *da;
    const normalize_params *P;
} planes_file;

/* planes.h5: the scaled planes, their metadata, the statistics, the
 * replaced counts, the decoder and the params */
static int fill_planes(h5file *f, const void *vctx, ts_err *err) {
    const planes_file *c = vctx;
    const planeset *ps = c->ps;
    const channel_stats *st = c->st;
    const normalize_params *P = c->P;
    size_t dc[1] = {(size_t)ps->C}, dn[1] = {ps->N};
    int rc = planeset_create_planes(f, ps->N, ps->C, ps->R, err);
    if (!rc && ps->N) rc = h5_write_rows(f, "planes", 0, ps->N, ps->planes, err);
    if (!rc) rc = planeset_write_meta(f, ps, err);
    if (!rc) rc = h5_write_f32(f, "stats/mean", st->mean, 1, dc, err);
    if (!rc) rc = h5_write_f32(f, "stats/std", st->sd, 1, dc, err);
    if (!rc) rc = h5_write_f32(f, "stats/lo", st->lo, 1, dc, err);
    if (!rc) rc = h5_write_f32(f, "stats/hi", st->hi, 1, dc, err);
    if (!rc) rc = h5_write_f32(f, "smoothed", c->smoothed, 1, dn, err);
    if (!rc) rc = planeset_write_decoder(f, c->da, c->da->total, err);
    if (!rc) rc = h5_set_attr_f64(f, "k", P->k, err);
    if (!rc) rc = h5_set_attr_f64(f, "threshold", P->threshold, err);
    if (!rc) rc = h5_set_attr(f, "smooth", P->smooth, err);
    if (!rc) rc = h5_set_attr_f64(f, "stats_shapes", (double)st->used, err);
    return rc;
}

static int run(stage_ctx *S, ts_err *err) {
    char in_path[PATH_MAX + 32];
    snprintf(in_path, sizeof in_path, "%s/triplanes.h5", stage_in(S, "triplanes"));
    planeset ps;
    int rc = planeset_read(in_path, &ps, err);
    if (rc) return rc;
    const char *stats_in = stage_in(S, "stats"), *out = stage_out(S, "planes");
    normalize_params P;
    bind_params(&P, S);
    channel_stats st = {0};
    float *smoothed = ts_calloc(ps.N + 1, sizeof *smoothed, err);
    size_t total_smoothed = 0;
    nn_arena da; /* the decoder goes along, so translated planes can be decoded */
    arena_init(&da);
    rc = smoothed ? stats_alloc(&st, ps.C, err) : TS_EINTERNAL;
    if (!rc) rc = stats_in ? reuse_stats(stats_in, ps.C, &st, err) : compute_stats(&ps, in_path, P.split, P.k, &st, err);
    if (!rc) rc = scale_and_smooth(&ps, &st, P.smooth, P.threshold, smoothed, &total_smoothed, err);
    if (!rc) rc = planeset_load_decoder(&da, in_path, &ps, err);
    char part[PATH_MAX];
    int resumed;
    if (!rc) rc = stage_out_dir_begin(out, 0, part, sizeof part, &resumed, err);
    char path[PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/planes.h5", part);
    planes_file pf = {.ps = &ps, .st = &st, .smoothed = smoothed, .da = &da, .P = &P};
    if (!rc) rc = h5_write_atomic(path, fill_planes, &pf, err);
    if (!rc) rc = stage_out_dir_commit(out, part, err);
    if (!rc) {
        size_t per = 3 * (size_t)ps.C * ps.R * ps.R;
        metrics_int(&S->metrics, "shapes", (long long)ps.N);
        metrics_str(&S->metrics, "stats", stats_in ? "reused" : "computed");
        metrics_int(&S->metrics, "stats_shapes", (long long)st.used);
        metrics_int(&S->metrics, "smoothed_values", (long long)total_smoothed);
        metrics_num(&S->metrics, "smoothed_fraction", ps.N ? (double)total_smoothed / ((double)ps.N * per) : 0);
        printf("normalize: %zu shapes, statistics %s from %zu shapes, %zu values smoothed, in %s\n", ps.N, stats_in ? "reused" : "computed", st.used,
               total_smoothed, out);
    }
    arena_free(&da);
    stats_free(&st);
    free(smoothed);
    planeset_free(&ps);
    return rc;
}

STAGE_MAIN("trishift-normalize", run)
