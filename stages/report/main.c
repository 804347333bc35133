/* trishift-report — the paper's tables from evaluate steps, as Markdown,
 * CSV and one self-contained HTML page with the grid images. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/stage.h"
#include "core/ytree.h"
#include "io/plot.h"

enum { MAX_EVALS = 512, MAX_METRICS = 64 };

typedef struct {
    char method[96], base_method[64], direction[160], key[65], step[160], sweep[32];
    double sweep_value;
    char names[MAX_METRICS][48];
    double value[MAX_METRICS], lo[MAX_METRICS], hi[MAX_METRICS];
    long n[MAX_METRICS];
    int nm;
} eval_row;

static const struct { const char *metric, *title, *better; } TABLES[] = {
    {"valid_success", "Valid success: judged target, whole (largest part >= 90% of the volume), 0.5-2x the source's volume", "higher is better (the headline)"},
    {"cd_input", "Table 1: one-sided Chamfer distance, input -> output", "lower keeps more of the input"},
    {"mmd_cd", "Table 2: MMD-CD to the target training shapes", "lower is closer to the target domain"},
    {"paired_cd", "Paired CD to the ideal translation (synthetic counterparts)", "lower is better"},
    {"success_rate", "Success rate (the judge's verdict)", "higher is better"},
    {"fpd", "FPD: Fréchet distance of the judge's features (supplement Table 1)", "lower is better"},
};

static const char *FULL[] = {"valid_success", "cd_input", "cd_two_sided", "mmd_cd", "paired_cd", "success_rate", "p_target", "fpd", "mmd_test", "cov_test",
                             "nna_test", "mmd_train", "cov_train", "nna_train", "whole", "components", "volume_ratio"};

static int metric_index(const eval_row *r, const char *name) {
    for (int i = 0; i < r->nm; i++)
        if (!strcmp(r->names[i], name)) return i;
    return -1;
}

static int load_eval(const char *dir, eval_row *r, ts_err *err) {
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/metrics.yaml", dir);
    ytdoc d;
    int rc = yt_load_file(&d, p, err);
    if (rc) return rc;
    const ytnode *root = d.root, *n;
    if (!root || root->kind != YT_MAP) { yt_free(&d); return ts_fail(err, TS_EINPUT, "%s: not a metrics map", p); }
    memset(r, 0, sizeof *r);
    const char *m = (n = yt_get(root, "method")) ? n->str : "?";
    const ytnode *sw = yt_get(root, "sweep"), *sv = yt_get(root, "sweep_value");
    if (sw && sv) {
        snprintf(r->sweep, sizeof r->sweep, "%s", sw->str);
        r->sweep_value = atof(sv->str);
        snprintf(r->method, sizeof r->method, "%s (%s=%g)", m, r->sweep, r->sweep_value);
        snprintf(r->base_method, sizeof r->base_method, "%s", m);
    } else {
        snprintf(r->method, sizeof r->method, "%s", m);
        snprintf(r->base_method, sizeof r->base_method, "%s", m);
    }
    const ytnode *sd = yt_get(root, "source_domain"), *td = yt_get(root, "target_domain");
    snprintf(r->direction, sizeof r->direction, "%s -> %s", sd ? sd->str : "?", td ? td->str : "?");
    for (size_t k = 0; k < sizeof FULL / sizeof *FULL; k++) {
        const ytnode *v = yt_get(root, FULL[k]);
        if (!v || v->kind != YT_SCALAR || r->nm == MAX_METRICS) continue;
        char name[96];
        int i = r->nm++;
        snprintf(r->names[i], sizeof r->names[i], "%s", FULL[k]);
        r->value[i] = atof(v->str);
        snprintf(name, sizeof name, "%s_lo", FULL[k]);
        r->lo[i] = (n = yt_get(root, name)) ? atof(n->str) : NAN;
        snprintf(name, sizeof name, "%s_hi", FULL[k]);
        r->hi[i] = (n = yt_get(root, name)) ? atof(n->str) : NAN;
        snprintf(name, sizeof name, "%s_n", FULL[k]);
        r->n[i] = (n = yt_get(root, name)) ? atol(n->str) : 0;
    }
    yt_free(&d);
    if (!r->nm) return ts_fail(err, TS_EINPUT, "%s: no metric of an evaluation (is it evaluate's output?)", p);
    return TS_OK;
}

static void cell(char *out, size_t cap, const eval_row *r, int i) {
    if (i < 0) { snprintf(out, cap, "–"); return; }
    if (isnan(r->lo[i])) snprintf(out, cap, "%.4g (n %ld)", r->value[i], r->n[i]);
    else snprintf(out, cap, "%.4g [%.4g, %.4g] (n %ld)", r->value[i], r->lo[i], r->hi[i], r->n[i]);
}

typedef struct {
    FILE *md, *csv, *html;
} sinks;

static void csv_cell(FILE *f, const char *table, const eval_row *r, const char *metric) {
    int i = metric_index(r, metric);
    if (i < 0) return;
    fprintf(f, "\"%s\",\"%s\",\"%s\",%s,%.6g,", table, r->direction, r->method, metric, r->value[i]);
    if (isnan(r->lo[i])) fprintf(f, ",,");
    else fprintf(f, "%.6g,%.6g,", r->lo[i], r->hi[i]);
    fprintf(f, "%ld,\"%s\",%s\n", r->n[i], r->step, r->key);
}

/* a paper-shaped table: rows are methods, columns are directions */
static void method_table(sinks *s, const eval_row *rows, size_t n, const char *metric, const char *title, const char *better) {
    const char *dirs[MAX_EVALS], *methods[MAX_EVALS];
    size_t nd = 0, nmeth = 0;
    for (size_t i = 0; i < n; i++) {
        if (metric_index(&rows[i], metric) < 0) continue;
        int seen = 0;
        for (size_t k = 0; k < nd; k++) seen |= !strcmp(dirs[k], rows[i].direction);
        if (!seen) dirs[nd++] = rows[i].direction;
        seen = 0;
        for (size_t k = 0; k < nmeth; k++) seen |= !strcmp(methods[k], rows[i].method);
        if (!seen) methods[nmeth++] = rows[i].method;
    }
    if (!nd) return;
    fprintf(s->md, "\n## %s\n\n(%s; value [95%% interval] (n))\n\n| method |", title, better);
    fprintf(s->html, "<h2>%s</h2>\n<p class=\"note\">%s; value [95%% interval] (n)</p>\n<table>\n<tr><th>method</th>", title, better);
    for (size_t k = 0; k < nd; k++) fprintf(s->md, " %s |", dirs[k]), fprintf(s->html, "<th>%s</th>", dirs[k]);
    fprintf(s->md, "\n|---|");
    for (size_t k = 0; k < nd; k++) fprintf(s->md, "---|");
    fprintf(s->md, "\n");
    fprintf(s->html, "</tr>\n");
    for (size_t m = 0; m < nmeth; m++) {
        fprintf(s->md, "| %s |", methods[m]);
        fprintf(s->html, "<tr><td>%s</td>", methods[m]);
        for (size_t k = 0; k < nd; k++) {
            const eval_row *hit = NULL;
            for (size_t i = 0; i < n && !hit; i++)
                if (!strcmp(rows[i].method, methods[m]) && !strcmp(rows[i].direction, dirs[k])) hit = &rows[i];
            char c[128] = "–";
            if (hit) cell(c, sizeof c, hit, metric_index(hit, metric));
            fprintf(s->md, " %s |", c);
            if (hit) fprintf(s->html, "<td title=\"step %s, key %s\">%s</td>", hit->step[0] ? hit->step : "?", hit->key[0] ? hit->key : "?", c);
            else fprintf(s->html, "<td>–</td>");
            if (hit) csv_cell(s->csv, title, hit, metric);
        }
        fprintf(s->md, "\n");
        fprintf(s->html, "</tr>\n");
    }
    fprintf(s->html, "</table>\n");
}

/* Table 3: the full method with the cross-plane model against the concat one,
 * one-sided CD and MMD-CD per direction (rows "full" and "full (concat)") */
static void plane_mode_table(sinks *s, const eval_row *rows, size_t n) {
    const char *dirs[MAX_EVALS];
    size_t nd = 0;
    int any = 0;
    for (size_t i = 0; i < n; i++) any |= strstr(rows[i].method, "(concat)") != NULL;
    if (!any) return;
    for (size_t i = 0; i < n; i++) {
        if (strcmp(rows[i].method, "full (concat)")) continue;
        int seen = 0;
        for (size_t k = 0; k < nd; k++) seen |= !strcmp(dirs[k], rows[i].direction);
        if (!seen) dirs[nd++] = rows[i].direction;
    }
    const char *title = "Table 3: cross-plane against concat diffusion models (full method)";
    fprintf(s->md, "\n## %s\n\n| model |", title);
    fprintf(s->html, "<h2>%s</h2>\n<table>\n<tr><th>model</th>", title);
    for (size_t k = 0; k < nd; k++) {
        fprintf(s->md, " %s CD | %s MMD |", dirs[k], dirs[k]);
        fprintf(s->html, "<th>%s CD</th><th>%s MMD</th>", dirs[k], dirs[k]);
    }
    fprintf(s->md, "\n|---|");
    for (size_t k = 0; k < 2 * nd; k++) fprintf(s->md, "---|");
    fprintf(s->md, "\n");
    fprintf(s->html, "</tr>\n");
    const char *which[2] = {"full", "full (concat)"}, *label[2] = {"cross-plane", "concat"};
    for (int w = 0; w < 2; w++) {
        fprintf(s->md, "| %s |", label[w]);
        fprintf(s->html, "<tr><td>%s</td>", label[w]);
        for (size_t k = 0; k < nd; k++)
            for (int q = 0; q < 2; q++) {
                const char *metric = q ? "mmd_cd" : "cd_input";
                const eval_row *hit = NULL;
                for (size_t i = 0; i < n && !hit; i++)
                    if (!strcmp(rows[i].method, which[w]) && !strcmp(rows[i].direction, dirs[k])) hit = &rows[i];
                char c[128] = "–";
                if (hit) cell(c, sizeof c, hit, metric_index(hit, metric));
                fprintf(s->md, " %s |", c);
                fprintf(s->html, "<td>%s</td>", c);
                if (hit) csv_cell(s->csv, title, hit, metric);
            }
        fprintf(s->md, "\n");
        fprintf(s->html, "</tr>\n");
    }
    fprintf(s->html, "</table>\n");
}

/* every metric of every method of one direction, with the step that made each row */
static void direction_table(sinks *s, const eval_row *rows, size_t n, const char *dir) {
    fprintf(s->md, "\n## All metrics: %s\n\n| method |", dir);
    fprintf(s->html, "<h2>All metrics: %s</h2>\n<table>\n<tr><th>method</th>", dir);
    for (size_t k = 0; k < sizeof FULL / sizeof *FULL; k++) fprintf(s->md, " %s |", FULL[k]), fprintf(s->html, "<th>%s</th>", FULL[k]);
    fprintf(s->md, " step |\n|---|");
    fprintf(s->html, "<th>step</th></tr>\n");
    for (size_t k = 0; k <= sizeof FULL / sizeof *FULL; k++) fprintf(s->md, "---|");
    fprintf(s->md, "\n");
    for (size_t i = 0; i < n; i++) {
        if (strcmp(rows[i].direction, dir)) continue;
        fprintf(s->md, "| %s |", rows[i].method);
        fprintf(s->html, "<tr><td>%s</td>", rows[i].method);
        for (size_t k = 0; k < sizeof FULL / sizeof *FULL; k++) {
            char c[128];
            cell(c, sizeof c, &rows[i], metric_index(&rows[i], FULL[k]));
            fprintf(s->md, " %s |", c);
            fprintf(s->html, "<td>%s</td>", c);
        }
        fprintf(s->md, " %s `%.12s` |\n", rows[i].step[0] ? rows[i].step : "?", rows[i].key);
        fprintf(s->html, "<td>%s <code>%.12s</code></td></tr>\n", rows[i].step[0] ? rows[i].step : "?", rows[i].key);
    }
    fprintf(s->html, "</table>\n");
}

static const struct { const char *metric, *axis; } SWEPT[] = {
    {"cd_input", "one-sided CD input -> output"}, {"mmd_cd", "MMD-CD to the target"}, {"paired_cd", "paired CD"}, {"success_rate", "success rate"}};

/* Fig. 10: each metric against the swept setting, one line per method, per direction */
static int sweep_plots(sinks *s, const eval_row *rows, size_t n, const char *part, int *figure, ts_err *err) {
    static const float colors[6][3] = {{0.1f, 0.3f, 0.7f}, {0.85f, 0.4f, 0.1f}, {0.2f, 0.6f, 0.2f}, {0.6f, 0.2f, 0.6f}, {0.4f, 0.4f, 0.4f}, {0.8f, 0.1f, 0.2f}};
    for (size_t i = 0; i < n; i++) {
        if (!rows[i].sweep[0]) continue;
        int first = 1;
        for (size_t k = 0; k < i; k++)
            first &= !(!strcmp(rows[k].sweep, rows[i].sweep) && !strcmp(rows[k].direction, rows[i].direction));
        if (!first) continue;
        const char *methods[8];
        size_t nmeth = 0;
        for (size_t k = i; k < n; k++) {
            if (strcmp(rows[k].sweep, rows[i].sweep) || strcmp(rows[k].direction, rows[i].direction)) continue;
            int seen = 0;
            for (size_t q = 0; q < nmeth; q++) seen |= !strcmp(methods[q], rows[k].base_method);
            if (!seen && nmeth < 8) methods[nmeth++] = rows[k].base_method;
        }
        fprintf(s->md, "\n## Sweep over %s: %s\n\n", rows[i].sweep, rows[i].direction);
        fprintf(s->html, "<h2>Sweep over %s: %s</h2>\n<p>", rows[i].sweep, rows[i].direction);
        for (size_t q = 0; q < sizeof SWEPT / sizeof *SWEPT; q++) {
            double xs[8][MAX_EVALS], ys[8][MAX_EVALS];
            plot_series ser[8];
            size_t have = 0;
            for (size_t mth = 0; mth < nmeth; mth++) {
                size_t c = 0;
                for (size_t k = i; k < n; k++) {
                    if (strcmp(rows[k].sweep, rows[i].sweep) || strcmp(rows[k].direction, rows[i].direction) || strcmp(rows[k].base_method, methods[mth]))
                        continue;
                    int mi = metric_index(&rows[k], SWEPT[q].metric);
                    if (mi < 0) continue;
                    xs[mth][c] = rows[k].sweep_value, ys[mth][c++] = rows[k].value[mi];
                }
                for (size_t a = 1; a < c; a++) /* by the swept value */
                    for (size_t b = a; b > 0 && xs[mth][b - 1] > xs[mth][b]; b--) {
                        double t = xs[mth][b]; xs[mth][b] = xs[mth][b - 1]; xs[mth][b - 1] = t;
                        t = ys[mth][b]; ys[mth][b] = ys[mth][b - 1]; ys[mth][b - 1] = t;
                    }
                ser[mth] = (plot_series){.x = xs[mth], .y = ys[mth], .n = c, .label = methods[mth], .width = 2, .markers = 1};
                memcpy(ser[mth].rgb, colors[mth % 6], sizeof ser[mth].rgb);
                have += c;
            }
            if (!have) continue;
            char title[256], file[96], path[PATH_MAX + 128], d[PATH_MAX + 16];
            snprintf(title, sizeof title, "%s against %s (%s)", SWEPT[q].axis, rows[i].sweep, rows[i].direction);
            snprintf(d, sizeof d, "%s/images", part);
            int rc = fs_mkdir_p(d, err);
            snprintf(file, sizeof file, "sweep-%d.png", ++*figure);
            snprintf(path, sizeof path, "%s/images/%s", part, file);
            plot_spec sp = plot_spec_default(title, rows[i].sweep, SWEPT[q].axis);
            sp.width = 560, sp.height = 340;
            if (!rc) rc = plot_png(path, &sp, ser, nmeth, err);
            if (rc) return rc;
            fprintf(s->md, "![%s](images/%s)\n\n", title, file);
            fprintf(s->html, "<img src=\"images/%s\" alt=\"%s\"> ", file, title);
        }
        fprintf(s->html, "</p>\n");
    }
    return TS_OK;
}

/* one picture into the report's images/ folder under name */
static int copy_image(const char *src, const char *part, const char *name, ts_err *err) {
    char dst[PATH_MAX + 80];
    snprintf(dst, sizeof dst, "%s/images/%s", part, name);
    char *data = NULL;
    size_t len = 0;
    int rc = fs_read_all(src, (size_t)1 << 30, &data, &len, err);
    if (!rc) rc = fs_write_atomic(dst, data, len, err);
    free(data);
    return rc;
}

/* a list input's folders, with the report's images/ folder made for what they hold (n 0: none given) */
static size_t image_sources(stage_ctx *S, const char *input, const char *part, char *const **dirs, int *rc, ts_err *err) {
    size_t n = stage_in_list(S, input, dirs);
    *rc = TS_OK;
    if (!n) return 0;
    char d[PATH_MAX + 16];
    snprintf(d, sizeof d, "%s/images", part);
    *rc = fs_mkdir_p(d, err);
    return n;
}

static int copy_grids(stage_ctx *S, const char *part, FILE *md, FILE *html, ts_err *err) {
    char *const *dirs;
    int rc;
    size_t n = image_sources(S, "images", part, &dirs, &rc, err);
    if (!n) return TS_OK;
    fprintf(md, "\n## Pictures\n\n");
    fprintf(html, "<h2>Pictures</h2>\n");
    for (size_t i = 0; i < n && !rc; i++)
        for (int page = 1; page < 1000 && !rc; page++) {
            char src[PATH_MAX + 32], name[64];
            if (page == 1) snprintf(src, sizeof src, "%s/grid.png", dirs[i]);
            else snprintf(src, sizeof src, "%s/grid-%d.png", dirs[i], page);
            if (!fs_exists(src)) break;
            snprintf(name, sizeof name, "%zu-grid-%d.png", i + 1, page);
            rc = copy_image(src, part, name, err);
            fprintf(md, "![grid %zu, page %d](images/%s)\n\n", i + 1, page, name);
            fprintf(html, "<p><img src=\"images/%s\" alt=\"grid %zu, page %d\"></p>\n", name, i + 1, page);
        }
    return rc;
}

/* each diffusion model's plots (models input): the denoising curve and the training loss */
static int copy_model_plots(stage_ctx *S, const char *part, FILE *md, FILE *html, ts_err *err) {
    char *const *dirs;
    int rc;
    size_t n = image_sources(S, "models", part, &dirs, &rc, err);
    if (!n) return TS_OK;
    fprintf(md, "\n## Diffusion models\n\nThe denoising curve: the RMS error of the model's x0 estimate from x_t, per t bucket, on its training "
                "shapes and on held-out shapes of its domain (how far SDEdit from N brings a shape of the domain back); then the training loss; "
                "then the curve below T/10 in finer buckets beside the error of x_t itself (where the model's is above it, the last sampling steps lose detail).\n\n");
    fprintf(html, "<h2>Diffusion models</h2>\n<p class=\"note\">The denoising curve: the RMS error of the model's x0 estimate from x_t per t bucket, "
                  "on its training shapes and on held-out shapes of its domain; then the training loss.</p>\n");
    const char *plots[3] = {"denoise.png", "loss.png", "denoise_low_t.png"};
    for (size_t i = 0; i < n && !rc; i++)
        for (int k = 0; k < 3 && !rc; k++) {
            char src[PATH_MAX + 32], name[64];
            snprintf(src, sizeof src, "%s/%s", dirs[i], plots[k]);
            if (!fs_exists(src)) continue;
            snprintf(name, sizeof name, "model-%zu-%s", i + 1, plots[k]);
            rc = copy_image(src, part, name, err);
            fprintf(md, "![model %zu: %s](images/%s)\n\n", i + 1, plots[k], name);
            fprintf(html, "<img src=\"images/%s\" alt=\"model %zu: %s\"> ", name, i + 1, plots[k]);
        }
    return rc;
}

static int write_report(stage_ctx *S, const eval_row *rows, size_t n, const char *part, ts_err *err) {
    fs_atomic fm, fc, fh;
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/report.md", part);
    int rc = fs_atomic_open(&fm, p, err);
    snprintf(p, sizeof p, "%s/report.csv", part);
    if (!rc && (rc = fs_atomic_open(&fc, p, err))) fs_atomic_abort(&fm);
    snprintf(p, sizeof p, "%s/report.html", part);
    if (!rc && (rc = fs_atomic_open(&fh, p, err))) fs_atomic_abort(&fm), fs_atomic_abort(&fc);
    if (rc) return rc;
    sinks s = {fm.f, fc.f, fh.f};
    const char *title = stage_str(S, "title");
    fprintf(s.md, "# %s\n\n%zu evaluations. Each cell: value [bootstrap 95%% interval] (n shapes); the step and key that made it are in report.csv.\n", title, n);
    fprintf(s.csv, "table,direction,method,metric,value,lo,hi,n,step,key\n");
    fprintf(s.html,
            "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>%s</title>\n<style>body{font-family:sans-serif;margin:2em;color:#222}"
            "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}"
            "td:first-child,th:first-child{text-align:left}.note{color:#666}img{max-width:100%%}</style></head><body>\n<h1>%s</h1>\n"
            "<p class=\"note\">%zu evaluations. Hover a cell for the step and cache key that made it.</p>\n",
            title, title, n);
    for (size_t t = 0; t < sizeof TABLES / sizeof *TABLES; t++) method_table(&s, rows, n, TABLES[t].metric, TABLES[t].title, TABLES[t].better);
    plane_mode_table(&s, rows, n);
    for (size_t i = 0; i < n; i++) {
        int seen = 0;
        for (size_t k = 0; k < i; k++) seen |= !strcmp(rows[k].direction, rows[i].direction);
        if (!seen) direction_table(&s, rows, n, rows[i].direction);
    }
    int figure = 0;
    rc = sweep_plots(&s, rows, n, part, &figure, err);
    if (!rc) rc = copy_grids(S, part, s.md, s.html, err);
    if (!rc) rc = copy_model_plots(S, part, s.md, s.html, err);
    fprintf(s.html, "</body></html>\n");
    if (rc) { fs_atomic_abort(&fm), fs_atomic_abort(&fc), fs_atomic_abort(&fh); return rc; }
    rc = fs_atomic_commit(&fm, err);
    if (!rc) rc = fs_atomic_commit(&fc, err);
    else fs_atomic_abort(&fc);
    if (!rc) rc = fs_atomic_commit(&fh, err);
    else fs_atomic_abort(&fh);
    return rc;
}

static int run(stage_ctx *S, ts_err *err) {
    char *const *dirs;
    size_t n = stage_in_list(S, "evaluations", &dirs);
    if (n > MAX_EVALS) return ts_fail(err, TS_EINPUT, "report: %zu evaluations, at most %d", n, MAX_EVALS);
    eval_row *rows = calloc(n + 1, sizeof *rows);
    if (!rows) return ts_fail(err, TS_EINTERNAL, "out of memory");
    int rc = TS_OK;
    for (size_t i = 0; i < n && !rc; i++) {
        rc = load_eval(dirs[i], &rows[i], err);
        /* the step and key that made it, as the runner says (--in-step); by hand: none */
        if (!rc && !stage_in_step(S, "evaluations", i, rows[i].key, rows[i].step, sizeof rows[i].step)) rows[i].key[0] = rows[i].step[0] = 0;
    }
    const char *out = stage_out(S, "report");
    char part[PATH_MAX] = "";
    int resumed = 0;
    if (!rc) rc = stage_out_dir_begin(out, 0, part, sizeof part, &resumed, err);
    if (!rc) rc = write_report(S, rows, n, part, err);
    if (!rc) rc = stage_out_dir_commit(out, part, err);
    else if (part[0]) fs_rm_rf(part, NULL); /* not resumable: nothing of a failed run stays */
    if (!rc) {
        char md[PATH_MAX + 16];
        snprintf(md, sizeof md, "%s/report.md", out);
        FILE *f = fopen(md, "r");
        char line[4096];
        int lines = 0;
        while (f && fgets(line, sizeof line, f) && lines++ < 60) fputs(line, stdout);
        if (f) fclose(f);
        printf("\nreport: report.html, report.md and report.csv of %zu evaluations (the runner prints where the output is stored)\n", n);
        metrics_int(&S->metrics, "evaluations", (long long)n);
    }
    free(rows);
    return rc;
}

STAGE_MAIN("trishift-report", run)
