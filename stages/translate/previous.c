/* previous.c — the earlier pass a retry keeps its valid results from. */
#include "previous.h"

#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/tsv.h"
#include "nn/planeset.h"

static double num_at(char **row, int col, double dflt) {
    if (col < 0 || !row[col][0]) return dflt;
    char *end;
    double v = strtod(row[col], &end);
    return end == row[col] ? dflt : v;
}

/* the previous numbers of id, from its per_shape.tsv (its columns by name) */
static int read_row(const tsv_table *t, const char *path, const char *id, item_stats *r, ts_err *err) {
    char **row = tsv_find(t, id);
    if (!row) return ts_fail(err, TS_EINPUT, "%s: no row for %s", path, id);
    *r = (item_stats){num_at(row, tsv_col(t, "N"), 0), num_at(row, tsv_col(t, "S"), 0), num_at(row, tsv_col(t, "cls_rms_over_sqrt_beta"), 0),
                    num_at(row, tsv_col(t, "str_rms_over_sqrt_beta"), 0), num_at(row, tsv_col(t, "p_target"), 0), num_at(row, tsv_col(t, "p_judge"), 0),
                    num_at(row, tsv_col(t, "lowpass_rms"), 0), (int)num_at(row, tsv_col(t, "attempt"), 1)};
    return TS_OK;
}

/* verdict[i] = 1 (valid) / 0 for each id, from evaluate's per_shape.tsv */
static int read_verdicts(const char *path, char *const *ids, size_t n, int *keep, ts_err *err) {
    tsv_table t;
    int rc = tsv_read(&t, path, err);
    if (rc) return rc;
    static const char *const need[] = {"output", "valid"};
    rc = tsv_require(&t, path, need, 2, err);
    int co = tsv_col(&t, "output"), cv = tsv_col(&t, "valid");
    for (size_t i = 0; !rc && i < n; i++) {
        size_t r = 0;
        while (r < t.nrows && strcmp(t.rows[r][co], ids[i])) r++;
        if (r == t.nrows) {
            rc = ts_fail(err, TS_EINPUT, "%s: no verdict on %s (the verdicts must come from evaluating the previous translation's meshes)", path, ids[i]);
            break;
        }
        const char *v = t.rows[r][cv];
        if (strcmp(v, "yes") && strcmp(v, "no")) rc = ts_fail(err, TS_EINPUT, "%s: valid is '%s' for %s (yes or no)", path, v, ids[i]);
        keep[i] = !strcmp(v, "yes");
    }
    tsv_free(&t);
    return rc;
}

/* the previous planes in the order of ids */
static int read_planes(prev_pass *p, const char *path, char *const *ids, size_t n, int C, int R, ts_err *err) {
    planeset ps;
    int rc = planeset_read(path, &ps, err);
    if (rc) return rc;
    size_t per = 3 * (size_t)C * R * R;
    if (ps.C != C || ps.R != R)
        rc = ts_fail(err, TS_EINPUT, "%s holds triplanes [3, %d, %d, %d], the source planes [3, %d, %d, %d]", path, ps.C, ps.R, ps.R, C, R, R);
    if (!rc && ps.N != n) rc = ts_fail(err, TS_EINPUT, "%s holds %zu translations, this run makes %zu: it is not a translation of the same shapes", path, ps.N, n);
    if (!rc && !(p->planes = malloc(n * per * sizeof *p->planes))) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t i = 0; !rc && i < n; i++) {
        size_t j = 0;
        while (j < ps.N && strcmp(ps.ids[j], ids[i])) j++;
        if (j == ps.N) rc = ts_fail(err, TS_EINPUT, "%s has no translation %s: it is not a translation of the same shapes", path, ids[i]);
        else memcpy(p->planes + i * per, ps.planes + j * per, per * sizeof *p->planes);
    }
    planeset_free(&ps);
    return rc;
}

int prev_load(prev_pass *p, const char *prev_dir, const char *verdict_dir, char *const *ids, size_t n, int C, int R, ts_err *err) {
    memset(p, 0, sizeof *p);
    p->n = n;
    char path[PATH_MAX + 32];
    p->keep = calloc(n + 1, sizeof *p->keep), p->rows = calloc(n + 1, sizeof *p->rows);
    int rc = !p->keep || !p->rows ? ts_fail(err, TS_EINTERNAL, "out of memory") : TS_OK;
    snprintf(path, sizeof path, "%s/triplanes.h5", prev_dir);
    if (!rc) rc = read_planes(p, path, ids, n, C, R, err);
    snprintf(path, sizeof path, "%s/per_shape.tsv", prev_dir);
    tsv_table t;
    if (!rc && !(rc = tsv_read(&t, path, err))) {
        for (size_t i = 0; !rc && i < n; i++) rc = read_row(&t, path, ids[i], &p->rows[i], err);
        tsv_free(&t);
    }
    snprintf(path, sizeof path, "%s/per_shape.tsv", verdict_dir);
    if (!rc) rc = read_verdicts(path, ids, n, p->keep, err);
    for (size_t i = 0; !rc && i < n; i++) p->kept += (size_t)p->keep[i];
    if (rc) prev_free(p);
    return rc;
}

void prev_free(prev_pass *p) {
    free(p->planes), free(p->keep), free(p->rows);
    memset(p, 0, sizeof *p);
}
