/* trishift-normalize — per-channel scaling of fitted triplanes to [-1, 1].
 *
 * Statistics (mean, std per channel over every plane, position and shape of
 * the chosen split) give bounds lo/hi = mean -+ k std; y = 2 (x - lo) /
 * (hi - lo) - 1. A value with |y| > threshold is replaced by the median (or
 * a Gaussian-weighted mean) of its 3x3 neighbourhood in its plane, and
 * clamped to +-threshold if still beyond, instead of clipping everything to
 * the bound. With a `stats` input the statistics come from that set. */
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

static int run(stage_ctx *S, ts_err *err) {
    char in_path[PATH_MAX + 32];
    snprintf(in_path, sizeof in_path, "%s/triplanes.h5", stage_in(S, "triplanes"));
    planeset ps;
    int rc = planeset_read(in_path, &ps, err);
    if (rc) { planeset_free(&ps); return rc; }
    int C = ps.C, R = ps.R;
    size_t RR = (size_t)R * R, per = 3 * (size_t)C * RR;
    double k = stage_float(S, "k"), thr = stage_float(S, "threshold");
    const char *smooth = stage_str(S, "smooth"), *split = stage_str(S, "split");
    double *mean = calloc((size_t)C, sizeof *mean), *sd = calloc((size_t)C, sizeof *sd);
    float *lo = malloc((size_t)C * sizeof *lo), *hi = malloc((size_t)C * sizeof *hi), *fm = malloc((size_t)C * sizeof *fm),
          *fs = malloc((size_t)C * sizeof *fs);
    if (!mean || !sd || !lo || !hi || !fm || !fs) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    size_t used = 0;
    const char *stats_in = stage_in(S, "stats");
    if (!rc && stats_in) {
        /* reuse: the other set's bounds, unchanged */
        char sp[PATH_MAX + 32];
        snprintf(sp, sizeof sp, "%s/planes.h5", stats_in);
        h5file f;
        float *l = NULL, *h = NULL, *m = NULL, *s = NULL;
        size_t nl = 0, nh = 0, nm = 0, nsd = 0;
        double su = 0;
        if (!(rc = h5_open_read(&f, sp, err))) {
            rc = h5_read_f32(&f, "stats/lo", &l, &nl, NULL, NULL, err);
            if (!rc) rc = h5_read_f32(&f, "stats/hi", &h, &nh, NULL, NULL, err);
            if (!rc) rc = h5_read_f32(&f, "stats/mean", &m, &nm, NULL, NULL, err);
            if (!rc) rc = h5_read_f32(&f, "stats/std", &s, &nsd, NULL, NULL, err);
            if (!rc) rc = h5_get_attr_f64(&f, "stats_shapes", &su, err);
            h5_close(&f);
        }
        if (!rc && (nl != (size_t)C || nh != (size_t)C))
            rc = ts_fail(err, TS_EINPUT, "%s: statistics for %zu channels, the triplanes have %d", sp, nl, C);
        if (!rc) {
            memcpy(lo, l, (size_t)C * sizeof *lo), memcpy(hi, h, (size_t)C * sizeof *hi);
            memcpy(fm, m, (size_t)C * sizeof *fm), memcpy(fs, s, (size_t)C * sizeof *fs);
            used = (size_t)su;
        }
        free(l), free(h), free(m), free(s);
    } else if (!rc) {
        double *cnt = calloc((size_t)C, sizeof *cnt);
        for (size_t n = 0; n < ps.N; n++) {
            if (strcmp(split, "all") && strcmp(ps.splits[n], split)) continue;
            used++;
            for (int p = 0; p < 3; p++)
                for (int c = 0; c < C; c++) {
                    const float *x = ps.planes + n * per + ((size_t)p * C + c) * RR;
                    for (size_t i = 0; i < RR; i++) mean[c] += x[i];
                    cnt[c] += (double)RR;
                }
        }
        if (!used) rc = ts_fail(err, TS_EINPUT, "%s: no shape of split '%s' to compute statistics from (split=all uses every shape)", in_path, split);
        for (int c = 0; !rc && c < C; c++) mean[c] /= cnt[c];
        for (size_t n = 0; !rc && n < ps.N; n++) {
            if (strcmp(split, "all") && strcmp(ps.splits[n], split)) continue;
            for (int p = 0; p < 3; p++)
                for (int c = 0; c < C; c++) {
                    const float *x = ps.planes + n * per + ((size_t)p * C + c) * RR;
                    for (size_t i = 0; i < RR; i++) sd[c] += (x[i] - mean[c]) * (x[i] - mean[c]);
                }
        }
        for (int c = 0; !rc && c < C; c++) {
            sd[c] = sqrt(sd[c] / cnt[c]);
            if (!(sd[c] > 0)) sd[c] = 1e-12;
            fm[c] = (float)mean[c], fs[c] = (float)sd[c];
            lo[c] = (float)(mean[c] - k * sd[c]), hi[c] = (float)(mean[c] + k * sd[c]);
        }
        free(cnt);
    }
    /* scale and smooth */
    float *smoothed = calloc(ps.N + 1, sizeof *smoothed), *tmp = malloc(RR * sizeof *tmp);
    size_t total_smoothed = 0;
    if (!rc && (!smoothed || !tmp)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t n = 0; !rc && n < ps.N; n++)
        for (int p = 0; p < 3; p++)
            for (int c = 0; c < C; c++) {
                float *x = ps.planes + n * per + ((size_t)p * C + c) * RR;
                double span = (double)hi[c] - lo[c];
                for (size_t i = 0; i < RR; i++) x[i] = (float)(2.0 * ((double)x[i] - lo[c]) / span - 1.0);
                if (!strcmp(smooth, "none")) continue;
                memcpy(tmp, x, RR * sizeof *tmp);
                for (int i = 0; i < R; i++)
                    for (int j = 0; j < R; j++) {
                        float v = tmp[i * R + j];
                        if (fabs(v) <= thr) continue;
                        float r = neighbourhood(tmp, R, i, j, !strcmp(smooth, "gaussian"));
                        if (r > thr) r = (float)thr;
                        if (r < -thr) r = (float)-thr;
                        x[i * R + j] = r;
                        smoothed[n] += 1;
                        total_smoothed++;
                    }
            }
    free(tmp);
    /* the decoder goes along, so translated planes can be decoded */
    nn_arena da;
    arena_init(&da);
    if (!rc) rc = planeset_load_decoder(&da, in_path, &ps, err);
    const char *out = stage_out(S, "planes");
    char part[PATH_MAX];
    int resumed;
    if (!rc) rc = stage_out_dir_begin(out, 0, part, sizeof part, &resumed, err);
    if (!rc) {
        char path[PATH_MAX + 32], tmpp[PATH_MAX + 48];
        snprintf(path, sizeof path, "%s/planes.h5", part);
        snprintf(tmpp, sizeof tmpp, "%s.tmp.%ld", path, (long)getpid());
        h5file f;
        if (!(rc = h5_create(&f, tmpp, err))) {
            size_t dc[1] = {(size_t)C}, dn[1] = {ps.N};
            rc = planeset_create_planes(&f, ps.N, C, R, err);
            if (!rc && ps.N) rc = h5_write_rows(&f, "planes", 0, ps.N, ps.planes, err);
            if (!rc) rc = planeset_write_meta(&f, &ps, err);
            if (!rc) rc = h5_write_f32(&f, "stats/mean", fm, 1, dc, err);
            if (!rc) rc = h5_write_f32(&f, "stats/std", fs, 1, dc, err);
            if (!rc) rc = h5_write_f32(&f, "stats/lo", lo, 1, dc, err);
            if (!rc) rc = h5_write_f32(&f, "stats/hi", hi, 1, dc, err);
            if (!rc) rc = h5_write_f32(&f, "smoothed", smoothed, 1, dn, err);
            if (!rc) rc = planeset_write_decoder(&f, &da, da.total, err);
            if (!rc) rc = h5_set_attr_f64(&f, "k", k, err);
            if (!rc) rc = h5_set_attr_f64(&f, "threshold", thr, err);
            if (!rc) rc = h5_set_attr(&f, "smooth", smooth, err);
            if (!rc) rc = h5_set_attr_f64(&f, "stats_shapes", (double)used, err);
            h5_close(&f);
            if (!rc) rc = fs_rename_durable(tmpp, path, err);
            if (rc) unlink(tmpp);
        }
    }
    if (!rc) rc = stage_out_dir_commit(out, part, err);
    if (!rc) {
        metrics_int(&S->metrics, "shapes", (long long)ps.N);
        metrics_str(&S->metrics, "stats", stats_in ? "reused" : "computed");
        metrics_int(&S->metrics, "stats_shapes", (long long)used);
        metrics_int(&S->metrics, "smoothed_values", (long long)total_smoothed);
        metrics_num(&S->metrics, "smoothed_fraction", ps.N ? (double)total_smoothed / ((double)ps.N * per) : 0);
        printf("normalize: %zu shapes, statistics %s from %zu shapes, %zu values smoothed, in %s\n", ps.N, stats_in ? "reused" : "computed", used,
               total_smoothed, out);
    }
    arena_free(&da);
    free(mean), free(sd), free(lo), free(hi), free(fm), free(fs), free(smoothed);
    planeset_free(&ps);
    return rc;
}

STAGE_MAIN("trishift-normalize", run)
