/* The output: per-shape records, triplanes.h5, fits.tsv and publishing; the decoder read back for a share. */
#include "fit.h"

#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "nn/planeset.h"
#include "nn/triplane.h"

/* ------------------------------------------------------------ per-shape record */

void planes_path(char *out, size_t cap, const char *part, const char *id) { snprintf(out, cap, "%s/.planes/%s.f32", part, id); }

int record_shape(const char *part, const shape *s, const float *planes, const fit_cfg *c, const char *stage, double loss, double iou,
                        pthread_mutex_t *mu, ts_err *err) {
    char path[PATH_MAX + 300], line[512];
    planes_path(path, sizeof path, part, s->id);
    int rc = fs_write_atomic(path, planes, c->plane_len * sizeof(float), err);
    snprintf(line, sizeof line, "%s\t%s\t%s\t%s\t%.6g\t%.6f", s->id, s->domain, s->split, stage, loss, iou);
    char done[PATH_MAX + 32];
    snprintf(done, sizeof done, "%s/.done.tsv", part);
    if (mu) pthread_mutex_lock(mu);
    if (!rc) rc = tsv_log_append(done, FITS_HEADER, line, err);
    if (mu) pthread_mutex_unlock(mu);
    return rc;
}


/* ------------------------------------------------------------ output */

typedef struct {
    const char *part;
    const shape *sh;
    size_t n, dec_total;
    const decoder *dec;
    const fit_cfg *c;
} triplanes_file;

/* triplanes.h5: every kept shape's planes (from its record), the metadata and the decoder */
static int fill_triplanes(h5file *f, const void *vctx, ts_err *err) {
    const triplanes_file *t = vctx;
    const fit_cfg *c = t->c;
    const shape *sh = t->sh;
    size_t n = t->n;
    int rc = planeset_create_planes(f, n, c->C, c->R, err);
    char **ids = calloc(n + 1, sizeof *ids), **doms = calloc(n + 1, sizeof *doms), **splits = calloc(n + 1, sizeof *splits);
    if (!ids || !doms || !splits) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t k = 0; k < n && !rc; k++) {
        char pp[PATH_MAX + 300], *data = NULL;
        size_t len = 0;
        planes_path(pp, sizeof pp, t->part, sh[k].id);
        rc = fs_read_all(pp, c->plane_len * sizeof(float) + 1, &data, &len, err);
        if (!rc && len != c->plane_len * sizeof(float)) rc = ts_fail(err, TS_EINTERNAL, "%s: %zu bytes, expected %zu", pp, len, c->plane_len * sizeof(float));
        if (!rc) rc = h5_write_rows(f, "planes", k, 1, (const float *)data, err);
        free(data);
        ids[k] = (char *)sh[k].id, doms[k] = (char *)sh[k].domain, splits[k] = (char *)sh[k].split; /* only read */
    }
    planeset meta = {.N = n, .C = c->C, .R = c->R, .ids = ids, .domains = doms, .splits = splits, .M = c->M, .H = c->H, .bound = TRIPLANE_HALF,
                     .loss = c->bce ? "bce" : "l2"};
    if (!rc) rc = planeset_write_meta(f, &meta, err);
    /* stage A's planes live in the same arena, after the decoder */
    if (!rc) rc = planeset_write_decoder(f, t->dec->a, t->dec_total, err);
    free(ids), free(doms), free(splits);
    return rc;
}

static int write_triplanes(const char *part, const shape *sh, size_t n, const decoder *dec, size_t dec_total, const fit_cfg *c, ts_err *err) {
    char path[PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/triplanes.h5", part);
    triplanes_file t = {.part = part, .sh = sh, .n = n, .dec_total = dec_total, .dec = dec, .c = c};
    return h5_write_atomic(path, fill_triplanes, &t, err);
}

/* the decoder of an earlier fit: its size from the attributes, its weights by name */
int load_decoder(const char *dir, fit_cfg *c, decoder *dec, nn_arena *a, ts_err *err) {
    char path[PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/triplanes.h5", dir);
    h5file f;
    int rc = h5_open_read(&f, path, err);
    if (rc) return rc;
    double R, C, M, H;
    char *loss = NULL;
    rc = h5_get_attr_f64(&f, "R", &R, err);
    if (!rc) rc = h5_get_attr_f64(&f, "C", &C, err);
    if (!rc) rc = h5_get_attr_f64(&f, "fourier_features", &M, err);
    if (!rc) rc = h5_get_attr_f64(&f, "hidden", &H, err);
    if (!rc) rc = h5_get_attr(&f, "loss", &loss, err);
    h5_close(&f);
    if (rc) return rc;
    if ((int)R != c->R || (int)C != c->C)
        rc = ts_fail(err, TS_EINPUT, "%s: the decoder reads R=%d C=%d triplanes, but this fit asks for R=%d C=%d (set resolution and channels to match)",
                     path, (int)R, (int)C, c->R, c->C);
    if (!rc && strcmp(loss, c->bce ? "bce" : "l2"))
        rc = ts_fail(err, TS_EINPUT, "%s: the decoder was fitted with loss %s, this fit asks for %s", path, loss, c->bce ? "bce" : "l2");
    free(loss);
    if (rc) return rc;
    c->M = (int)M, c->H = (int)H;
    decoder_register(dec, a, c->C, c->R, c->M, c->H);
    if ((rc = arena_alloc(a, err))) return rc;
    return arena_load(a, path, "decoder", NULL, err);
}


static int write_fits(stage_ctx *S, const fit_cfg *c, const char *part, const char *out, const shape *sh, size_t n, const tsv_table *done,
                      size_t rejected, ts_err *err) {
    char fp[PATH_MAX + 16];
    snprintf(fp, sizeof fp, "%s/fits.tsv", part);
    fs_atomic fa;
    double sum = 0, worst = 2;
    const char *worst_id = "";
    size_t cnt = 0;
    const char *cols[] = {"id", "iou"};
    metrics_table(&S->metrics, "worst_fits", cols, 2);
    int rc = fs_atomic_open(&fa, fp, err);
    if (rc) return rc;
    fprintf(fa.f, "%s\n", FITS_HEADER);
    for (size_t k = 0; k < n; k++) {
        char **row = tsv_find(done, sh[k].id);
        if (!row) continue;
        fprintf(fa.f, "%s\t%s\t%s\t%s\t%s\t%s\n", row[0], row[1], row[2], row[3], row[4], row[5]);
        double iou = atof(row[5]);
        sum += iou, cnt++;
        if (iou < worst) worst = iou, worst_id = sh[k].id;
    }
    if ((rc = fs_atomic_commit(&fa, err))) return rc;
    /* the five worst, for the report */
    unsigned char *taken = calloc(n + 1, 1);
    for (int w = 0; w < 5 && taken; w++) {
        double best = 2;
        size_t bk = n;
        for (size_t k = 0; k < n; k++) {
            char **row = tsv_find(done, sh[k].id);
            if (!row || taken[k]) continue;
            double iou = atof(row[5]);
            if (iou < best) best = iou, bk = k;
        }
        if (bk == n) break;
        char v[32];
        snprintf(v, sizeof v, "%.4f", best);
        const char *cells[] = {sh[bk].id, v};
        metrics_row(&S->metrics, cells, 2);
        taken[bk] = 1;
    }
    free(taken);
    metrics_int(&S->metrics, "shapes", (long long)cnt);
    metrics_int(&S->metrics, "rejected", (long long)rejected);
    metrics_num(&S->metrics, "iou_mean", cnt ? sum / (double)cnt : 0);
    metrics_num(&S->metrics, "iou_min", cnt ? worst : 0);
    metrics_str(&S->metrics, "iou_worst_id", worst_id);
    metrics_str(&S->metrics, "loss", c->bce ? "bce" : "l2");
    if (cnt) printf("fit: %zu shapes, mean IoU %.4f (worst %.4f, %s) in %s\n", cnt, sum / (double)cnt, worst, worst_id, out);
    else printf("fit: no shapes in this share, %s\n", out);
    return TS_OK;
}

/* triplanes.h5 and fits.tsv from the per-shape records, the partial
 * output's scratch removed, and the output published */
int publish(stage_ctx *S, const fit_cfg *c, const char *part, const char *out, const shape *sh, size_t n, const decoder *dec,
                   size_t dec_total, size_t rejected, ts_err *err) {
    char donep[PATH_MAX + 32], p[PATH_MAX + 32];
    snprintf(donep, sizeof donep, "%s/.done.tsv", part);
    tsv_table done = {0};
    int rc = fs_exists(donep) ? tsv_log_load(donep, &done, err) : TS_OK;
    for (size_t k = 0; k < n && !rc; k++)
        if (!tsv_find(&done, sh[k].id)) rc = ts_fail(err, TS_EINTERNAL, "shape %s has no fit record", sh[k].id);
    if (!rc) rc = write_triplanes(part, sh, n, dec, dec_total, c, err);
    if (!rc) rc = write_fits(S, c, part, out, sh, n, &done, rejected, err);
    tsv_free(&done);
    if (rc) return rc;
    snprintf(p, sizeof p, "%s/.planes", part);
    if ((rc = fs_rm_rf(p, err))) return rc;
    const char *scratch[] = {".done.tsv", ".stage_a.h5", ".stage_a_done"};
    for (int i = 0; i < 3; i++) {
        snprintf(p, sizeof p, "%s/%s", part, scratch[i]);
        remove(p);
    }
    return stage_out_dir_commit(out, part, err);
}
