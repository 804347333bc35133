/* trishift-fit — triplanes from occupancy samples, and the decoder that reads them.
 *
 * Stage A: the decoder and the triplanes of a subset drawn round-robin from
 * every input domain are optimised together (Adam; the decoder at `lr`, the
 * planes at `lr_planes`), checkpointed every `checkpoint_every` steps and
 * on SIGINT/SIGTERM. Stage B: every other shape's triplane is fitted to the
 * frozen decoder, shapes in parallel, each with its own RNG stream, so the
 * result does not depend on the thread count; finished shapes are recorded,
 * so a kill loses only the shapes in flight. Every step draws a fresh batch
 * of points per shape; the last `holdout` of the uniform points is never
 * drawn and scores the fit (IoU of the decoded occupancy). */
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/parallel.h"
#include "core/rejects.h"
#include "core/rng.h"
#include "core/stage.h"
#include "core/tsv.h"
#include "io/vdb.h"
#include "nn/arena.h"
#include "nn/gemm.h"
#include "nn/h5.h"
#include "nn/mlp.h"
#include "nn/ops.h"
#include "nn/optim.h"
#include "nn/planeset.h"
#include "nn/triplane.h"


#define FITS_HEADER "id\tdomain\tsplit\tstage\tloss\tiou"
#define EVAL_POINTS 20000

typedef struct {
    char id[128], domain[64], split[16], file[PATH_MAX + 8];
    float *pts, *occ;
    size_t n, nu, nh; /* points, uniform ones (first), held out (the last nh of the uniform ones) */
    int in_subset;
} shape;

typedef struct {
    int C, R, M, H, P, bce;
    double tv, l2, lr, lr_planes, init_std, feature_noise;
    int cosine; /* both stages' rates fall along a half cosine to 0 at their last step */
    long steps_a, steps_b, checkpoint_every, max_rejects;
    size_t subset;    /* stage A's shapes */
    double holdout;   /* the share of each shape's uniform points held out of the fit */
    uint64_t seed;
    size_t plane_len; /* 3 C R R */
} fit_cfg;

/* ------------------------------------------------------------ samples in */

/* Loads the shapes of one sample set; with `only`, just the ids it lists
 * (a share of a sharded fit), the others skipped. */
static int load_set(const char *dir, const tsv_table *only, shape **shapes, size_t *n, size_t *cap, rejects *rej, ts_err *err) {
    char path[PATH_MAX + 16];
    snprintf(path, sizeof path, "%s/index.tsv", dir);
    tsv_table t;
    int rc = tsv_read(&t, path, err);
    if (rc) return rc;
    const char *need[] = {"id", "domain", "split", "file", "points", "uniform"};
    if ((rc = tsv_require(&t, path, need, 6, err))) { tsv_free(&t); return rc; }
    int ci = tsv_col(&t, "id"), cd = tsv_col(&t, "domain"), cs = tsv_col(&t, "split"), cf = tsv_col(&t, "file"), cu = tsv_col(&t, "uniform");
    for (size_t r = 0; r < t.nrows && !rc; r++) {
        for (size_t k = 0; k < *n; k++)
            if (!strcmp((*shapes)[k].id, t.rows[r][ci])) {
                rc = ts_fail(err, TS_EINPUT, "%s: shape id '%s' appears in two sample sets", path, t.rows[r][ci]);
                break;
            }
        if (rc) break;
        if (rejects_earlier(rej, t.rows[r][ci])) continue;
        if (only && !tsv_find(only, t.rows[r][ci])) continue;
        if (*n == *cap) {
            *cap = *cap ? 2 * *cap : 64;
            shape *s = realloc(*shapes, *cap * sizeof *s);
            if (!s) { rc = ts_fail(err, TS_EINTERNAL, "out of memory"); break; }
            *shapes = s;
        }
        shape *s = &(*shapes)[*n];
        memset(s, 0, sizeof *s);
        snprintf(s->id, sizeof s->id, "%s", t.rows[r][ci]);
        snprintf(s->domain, sizeof s->domain, "%s", t.rows[r][cd]);
        snprintf(s->split, sizeof s->split, "%s", t.rows[r][cs]);
        snprintf(s->file, sizeof s->file, "%s/%s", dir, t.rows[r][cf]);
        char msg[512];
        if (vdb_read_samples(s->file, &s->pts, &s->occ, &s->n, msg, sizeof msg)) {
            rc = rejects_add(rej, s->id, s->file, msg, err);
            continue;
        }
        long long nu = atoll(t.rows[r][cu]);
        s->nu = nu < 0 || (size_t)nu > s->n ? s->n : (size_t)nu;
        if (s->n < 16) {
            free(s->pts), free(s->occ);
            rc = rejects_add(rej, s->id, s->file, "fewer than 16 points", err);
            continue;
        }
        (*n)++;
    }
    tsv_free(&t);
    return rc;
}

/* ------------------------------------------------------------ the objective */

typedef struct {
    float *bp, *bo, *dy; /* batch points, occupancy, dloss/dout */
    size_t cap;
    float *noisy;        /* the planes plus feature noise (feature_noise > 0) */
} batch_buf;

static int batch_reserve(batch_buf *b, size_t n, ts_err *err) {
    if (n <= b->cap) return TS_OK;
    free(b->bp), free(b->bo), free(b->dy);
    b->cap = 0;
    b->bp = ts_malloc(3 * n * sizeof(float), err), b->bo = ts_malloc(n * sizeof(float), err), b->dy = ts_malloc(n * sizeof(float), err);
    if (!b->bp || !b->bo || !b->dy) return ts_wrap(err, "a batch of %zu points", n);
    b->cap = n;
    return TS_OK;
}

static void batch_free(batch_buf *b) { free(b->bp), free(b->bo), free(b->dy), free(b->noisy); }

/* P points drawn from the fitting pool: everything but the held-out uniform ones */
static void draw_batch(const shape *s, size_t P, ts_rng *r, batch_buf *b) {
    size_t pool = s->n - s->nh, cut = s->nu - s->nh;
    for (size_t i = 0; i < P; i++) {
        size_t k = (size_t)(rng_u64(r) % pool);
        if (k >= cut) k += s->nh;
        memcpy(b->bp + 3 * i, s->pts + 3 * k, 3 * sizeof(float));
        b->bo[i] = s->occ[k];
    }
}

/* data term of one shape's batch (mean, into *loss), adding scale * its
 * gradient to the decoder (unless frozen) and to dplanes */
static int data_term(decoder *d, const float *planes, float *dplanes, batch_buf *b, size_t P, const fit_cfg *c, float scale, double *loss,
                     ts_rng *r, ts_err *err) {
    if (c->feature_noise > 0) { /* decoded through noisy planes, so the decoder learns to tolerate the error a sampler leaves */
        if (!b->noisy && !(b->noisy = ts_malloc(c->plane_len * sizeof *b->noisy, err))) return ts_wrap(err, "the noisy planes");
        for (size_t i = 0; i < c->plane_len; i++) b->noisy[i] = planes[i] + (float)(c->feature_noise * rng_normal(r));
        planes = b->noisy;
    }
    float *y = decoder_forward(d, planes, b->bp, P);
    if (!y) return nn_out_of_memory(err, "the decoder's forward");
    memset(b->dy, 0, P * sizeof(float));
    if (c->bce) {
        *loss = bce_logits_forward(y, b->bo, P);
        bce_logits_backward(b->dy, y, b->bo, P, scale);
    } else {
        *loss = mse_forward(y, b->bo, P);
        mse_backward(b->dy, y, b->bo, P, scale);
    }
    if (decoder_backward(d, b->dy, dplanes)) return nn_out_of_memory(err, "the decoder's backward");
    return TS_OK;
}

static double plane_regs(const float *p, float *g, const fit_cfg *c, float scale) { return triplane_regs(p, g, c->C, c->R, c->tv, c->l2, scale); }

/* the rate of step `step` (from 0) of a stage of `total` steps */
static float scheduled_lr(const fit_cfg *c, float base, long step, long total) { return c->cosine ? lr_cosine_at(base, step, 0, total) : base; }

static void init_planes(float *p, const shape *s, const fit_cfg *c) {
    ts_rng r;
    rng_stream(&r, c->seed, hash64_str(s->id) ^ 0x706c616e6573ull);
    for (size_t i = 0; i < c->plane_len; i++) p[i] = (float)(c->init_std * rng_normal(&r));
}

/* Final scores: the data loss over (up to EVAL_POINTS of) the fitting pool
 * and the IoU of the decoded occupancy on the held-out uniform points. */
static int score(decoder *d, const float *planes, const shape *s, const fit_cfg *c, batch_buf *b, double *loss, double *iou, ts_err *err) {
    size_t pool = s->n - s->nh, P = pool < EVAL_POINTS ? pool : EVAL_POINTS, cut = s->nu - s->nh;
    int rc = batch_reserve(b, P > s->nh ? P : s->nh + 1, err);
    if (rc) return rc;
    for (size_t i = 0; i < P; i++) {
        size_t k = i * pool / P;
        if (k >= cut) k += s->nh;
        memcpy(b->bp + 3 * i, s->pts + 3 * k, 3 * sizeof(float));
        b->bo[i] = s->occ[k];
    }
    float *y = decoder_forward(d, planes, b->bp, P);
    if (!y) return nn_out_of_memory(err, "the decoder's final score");
    *loss = c->bce ? bce_logits_forward(y, b->bo, P) : mse_forward(y, b->bo, P);
    size_t inter = 0, uni = 0;
    if (s->nh) {
        y = decoder_forward(d, planes, s->pts + 3 * cut, s->nh);
        if (!y) return nn_out_of_memory(err, "the decoder's held-out IoU");
        for (size_t i = 0; i < s->nh; i++) {
            int pred = c->bce ? y[i] > 0 : y[i] > 0.5f, gt = s->occ[cut + i] > 0.5f;
            inter += pred && gt, uni += pred || gt;
        }
    }
    *iou = uni ? (double)inter / (double)uni : 1.0;
    return TS_OK;
}

/* ------------------------------------------------------------ per-shape record */

static void planes_path(char *out, size_t cap, const char *part, const char *id) { snprintf(out, cap, "%s/.planes/%s.f32", part, id); }

static int record_shape(const char *part, const shape *s, const float *planes, const fit_cfg *c, const char *stage, double loss, double iou,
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

/* ------------------------------------------------------------ stage A */

static int stage_a(stage_ctx *S, const fit_cfg *c, shape *sh, size_t *subset, size_t nsub, decoder *dec, nn_arena *a, const char *part,
                   size_t *dec_total, ts_err *err) {
    decoder_register(dec, a, c->C, c->R, c->M, c->H);
    *dec_total = a->total;
    size_t *off = malloc((nsub + 1) * sizeof *off);
    if (!off) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t k = 0; k < nsub; k++) {
        char name[160];
        snprintf(name, sizeof name, "planes/%s", sh[subset[k]].id);
        size_t dims[4] = {3, (size_t)c->C, (size_t)c->R, (size_t)c->R};
        off[k] = arena_add(a, name, 4, dims);
    }
    int rc = arena_alloc(a, err);
    if (rc) { free(off); return rc; }
    decoder_reset(dec, c->seed);
    nn_set_threads(S->threads); /* stage A's bytes depend on the thread count, as training's do */
    for (size_t k = 0; k < nsub; k++) init_planes(a->params + off[k], &sh[subset[k]], c);
    ts_rng r;
    rng_stream(&r, c->seed, 0x5354414745415ull);
    long step = 0;
    char ckpt[PATH_MAX + 32];
    snprintf(ckpt, sizeof ckpt, "%s/.stage_a.h5", part);
    if (S->resume && fs_exists(ckpt)) {
        long long st = 0;
        rc = arena_load_state(a, ckpt, &st, &r, NULL, NULL, err);
        if (rc && strstr(err->msg, ARENA_DAMAGED)) { /* nothing of it was taken: stage A starts again */
            fprintf(stderr, "trishift-fit: %s; stage A starts again from step 0\n", err->msg);
            ts_err_clear(err);
            rc = TS_OK, st = 0;
        } else if (rc) {
            free(off);
            return rc;
        } else {
            fprintf(stderr, "trishift-fit: resuming stage A at step %lld of %ld\n", st, c->steps_a);
        }
        step = (long)st;
    }
    adam_config ad = adam_defaults((float)c->lr), ap = adam_defaults((float)c->lr_planes);
    batch_buf b = {0};
    rc = batch_reserve(&b, (size_t)c->P, err);
    ts_progress pr;
    progress_begin(&pr, S->progress, "fit", "step", c->steps_a);
    float scale = 1.0f / (float)nsub;
    while (step < c->steps_a && !rc) {
        if (stage_interrupted()) {
            nn_train_state ts = {step, r, NULL, 0};
            rc = arena_save_state(a, ckpt, &ts, NULL, err);
            if (!rc) rc = ts_fail(err, TS_EINTR, "interrupted in stage A at step %ld; checkpoint saved", step);
            break;
        }
        arena_zero_grad(a);
        double loss = 0;
        for (size_t k = 0; k < nsub; k++) {
            const shape *s = &sh[subset[k]];
            draw_batch(s, (size_t)c->P, &r, &b);
            double data;
            rc = data_term(dec, a->params + off[k], a->grads + off[k], &b, (size_t)c->P, c, scale, &data, &r, err);
            if (rc) break;
            loss += scale * data;
            loss += scale * plane_regs(a->params + off[k], a->grads + off[k], c, scale);
        }
        if (rc) break;
        step++;
        adam_config sd = ad, sp = ap;
        sd.lr = scheduled_lr(c, ad.lr, step - 1, c->steps_a), sp.lr = scheduled_lr(c, ap.lr, step - 1, c->steps_a);
        adam_step(a->params, a->grads, a->m, a->v, *dec_total, &sd, step);
        adam_step(a->params + *dec_total, a->grads + *dec_total, a->m + *dec_total, a->v + *dec_total, a->total - *dec_total, &sp, step);
        if (step % 10 == 0 || step == c->steps_a) {
            char extra[96];
            snprintf(extra, sizeof extra, "stage=A loss=%.5f", loss);
            progress_update(&pr, step, extra);
        }
        if (step % c->checkpoint_every == 0 && step < c->steps_a) {
            nn_train_state ts = {step, r, NULL, 0};
            rc = arena_save_state(a, ckpt, &ts, NULL, err);
        }
        ts_kill_point("fit.stage_a.step"); /* the resume tests: an exact point to stop stage A at */
    }
    if (!rc) progress_end(&pr, "stage=A");
    for (size_t k = 0; k < nsub && !rc; k++) {
        double loss, iou;
        rc = score(dec, a->params + off[k], &sh[subset[k]], c, &b, &loss, &iou, err);
        if (!rc) rc = record_shape(part, &sh[subset[k]], a->params + off[k], c, "A", loss, iou, NULL, err);
    }
    batch_free(&b);
    free(off);
    return rc;
}

/* ------------------------------------------------------------ stage B */

typedef struct {
    const fit_cfg *c;
    shape *sh;
    const size_t *todo;
    decoder *views;
    const char *part;
    pthread_mutex_t mu;
    ts_progress *pr;
    long done;
    int rc;
    ts_err err;
} stage_b_job;

static void stage_b_range(void *ctx, size_t begin, size_t end, int thread) {
    stage_b_job *J = ctx;
    const fit_cfg *c = J->c;
    decoder *d = &J->views[thread];
    nn_set_threads(1); /* the shapes are the parallelism */
    float *p = malloc(c->plane_len * sizeof *p), *g = malloc(c->plane_len * sizeof *g), *m = calloc(c->plane_len, sizeof *m),
          *v = calloc(c->plane_len, sizeof *v);
    batch_buf b = {0};
    ts_err e = {0};
    int rc = p && g && m && v ? batch_reserve(&b, (size_t)c->P, &e) : ts_fail(&e, TS_EINTERNAL, "out of memory (a shape's planes)");
    adam_config ap = adam_defaults((float)c->lr_planes);
    for (size_t i = begin; i < end && !rc; i++) {
        pthread_mutex_lock(&J->mu);
        int stop = J->rc != 0;
        pthread_mutex_unlock(&J->mu);
        if (stop || stage_interrupted()) break;
        const shape *s = &J->sh[J->todo[i]];
        init_planes(p, s, c);
        memset(m, 0, c->plane_len * sizeof *m), memset(v, 0, c->plane_len * sizeof *v);
        ts_rng r;
        rng_stream(&r, c->seed, hash64_str(s->id));
        int cut = 0;
        for (long step = 1; step <= c->steps_b; step++) {
            if (stage_interrupted()) { cut = 1; break; }
            memset(g, 0, c->plane_len * sizeof *g);
            draw_batch(s, (size_t)c->P, &r, &b);
            double data;
            if ((rc = data_term(d, p, g, &b, (size_t)c->P, c, 1.0f, &data, &r, &e))) break;
            plane_regs(p, g, c, 1.0f);
            adam_config sp = ap;
            sp.lr = scheduled_lr(c, ap.lr, step - 1, c->steps_b);
            adam_step(p, g, m, v, c->plane_len, &sp, step);
        }
        if (cut || rc) break;
        double loss, iou;
        rc = score(d, p, s, c, &b, &loss, &iou, &e);
        if (!rc) rc = record_shape(J->part, s, p, c, "B", loss, iou, &J->mu, &e);
        if (rc) break;
        pthread_mutex_lock(&J->mu);
        J->done++;
        char extra[200];
        snprintf(extra, sizeof extra, "stage=B id=%s iou=%.3f", s->id, iou);
        progress_update(J->pr, J->done, extra);
        ts_kill_point("fit.stage_b.shape"); /* the resume test: killed with a shape recorded, others in flight */
        pthread_mutex_unlock(&J->mu);
    }
    if (rc) {
        pthread_mutex_lock(&J->mu);
        if (!J->rc) J->rc = rc, J->err = e;
        pthread_mutex_unlock(&J->mu);
    }
    free(p), free(g), free(m), free(v);
    batch_free(&b);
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
static int load_decoder(const char *dir, fit_cfg *c, decoder *dec, nn_arena *a, ts_err *err) {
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

/* ------------------------------------------------------------ run */

static int cmp_subset(const void *x, const void *y) {
    const uint64_t *a = x, *b = y;
    return a[0] < b[0] ? -1 : a[0] > b[0];
}

static void fit_cfg_from(const stage_ctx *S, fit_cfg *c) {
    memset(c, 0, sizeof *c);
    c->R = (int)stage_int(S, "resolution"), c->C = (int)stage_int(S, "channels"), c->M = (int)stage_int(S, "fourier_features");
    c->H = (int)stage_int(S, "hidden"), c->P = (int)stage_int(S, "points_per_step"), c->bce = !strcmp(stage_str(S, "loss"), "bce");
    c->tv = stage_float(S, "tv"), c->l2 = stage_float(S, "l2_planes"), c->lr = stage_float(S, "lr"), c->lr_planes = stage_float(S, "lr_planes");
    c->steps_a = stage_int(S, "steps_a"), c->steps_b = stage_int(S, "steps_b"), c->seed = (uint64_t)stage_int(S, "seed");
    c->checkpoint_every = stage_int(S, "checkpoint_every");
    c->init_std = stage_float(S, "init_std"), c->feature_noise = stage_float(S, "feature_noise");
    c->cosine = !strcmp(stage_str(S, "lr_schedule"), "cosine");
    c->subset = (size_t)stage_int(S, "subset"), c->max_rejects = stage_int(S, "max_rejects"), c->holdout = stage_float(S, "holdout");
    c->plane_len = 3 * (size_t)c->C * c->R * c->R;
}

/* Stage A's subset: round-robin over the domains (in order of first
 * appearance), each domain's shapes in a seeded order; pass p takes the
 * p-th shape of every domain. */
static int choose_subset(shape *sh, size_t n, const fit_cfg *c, size_t want, size_t *subset, size_t *nsub, ts_err *err) {
    uint64_t (*order)[2] = malloc((n + 1) * sizeof *order);
    if (!order) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t k = 0; k < n; k++) order[k][0] = hash64_str(sh[k].id) ^ (c->seed * 0x9E3779B97F4A7C15ull), order[k][1] = k;
    qsort(order, n, sizeof *order, cmp_subset);
    *nsub = 0;
    for (size_t pass = 0; *nsub < want && *nsub < n; pass++) {
        int added = 0;
        for (size_t k = 0; k < n && *nsub < want; k++) {
            int first = 1;
            for (size_t j = 0; j < k && first; j++) first = strcmp(sh[j].domain, sh[k].domain) != 0;
            if (!first) continue;
            size_t seen = 0;
            for (size_t q = 0; q < n; q++) {
                shape *t = &sh[order[q][1]];
                if (strcmp(t->domain, sh[k].domain)) continue;
                if (seen++ == pass) { t->in_subset = 1, subset[(*nsub)++] = order[q][1], added = 1; break; }
            }
        }
        if (!added) break;
    }
    free(order);
    return TS_OK;
}

/* The decoder: an input's, or stage A's (run now, or taken from the
 * checkpoint of an interrupted run that finished it). */
static int decoder_phase(stage_ctx *S, const fit_cfg *c, shape *sh, size_t n, int resumed, const char *part, decoder *dec, nn_arena *arena,
                         size_t *dec_total, ts_err *err) {
    fit_cfg cc = *c;
    if (stage_in(S, "decoder")) {
        int rc = load_decoder(stage_in(S, "decoder"), &cc, dec, arena, err);
        *dec_total = arena->total;
        return rc;
    }
    size_t *subset = malloc((n + 1) * sizeof *subset), nsub = 0;
    if (!subset) return ts_fail(err, TS_EINTERNAL, "out of memory");
    int rc = choose_subset(sh, n, c, c->subset, subset, &nsub, err);
    char marker[PATH_MAX + 32], ck[PATH_MAX + 32];
    snprintf(marker, sizeof marker, "%s/.stage_a_done", part);
    snprintf(ck, sizeof ck, "%s/.stage_a.h5", part);
    if (!rc && resumed && fs_exists(marker)) {
        /* stage A finished before the interruption: its decoder is in the checkpoint */
        decoder_register(dec, arena, c->C, c->R, c->M, c->H);
        *dec_total = arena->total;
        for (size_t k = 0; k < nsub; k++) {
            char name[160];
            snprintf(name, sizeof name, "planes/%s", sh[subset[k]].id);
            size_t dims[4] = {3, (size_t)c->C, (size_t)c->R, (size_t)c->R};
            arena_add(arena, name, 4, dims);
        }
        long long st;
        ts_rng rr;
        rc = arena_alloc(arena, err);
        if (!rc) rc = arena_load_state(arena, ck, &st, &rr, NULL, NULL, err);
    } else if (!rc) {
        rc = stage_a(S, c, sh, subset, nsub, dec, arena, part, dec_total, err);
        if (!rc) {
            nn_train_state ts = {c->steps_a, {{0}}, NULL, 0};
            rc = arena_save_state(arena, ck, &ts, NULL, err);
            if (!rc) rc = fs_write_atomic(marker, "done\n", 5, err);
        }
    }
    free(subset);
    return rc;
}

/* Stage B over every shape `done` does not hold yet. */
static int stage_b_phase(stage_ctx *S, const fit_cfg *c, shape *sh, size_t n, const tsv_table *done, decoder *dec, const char *part, ts_err *err) {
    dec->frozen = 1;
    size_t *todo = malloc((n + 1) * sizeof *todo), ntodo = 0;
    for (size_t k = 0; k < n && todo; k++)
        if (!tsv_find(done, sh[k].id)) todo[ntodo++] = k;
    int threads = S->threads < 1 ? 1 : S->threads, rc = TS_OK;
    decoder *views = calloc((size_t)threads, sizeof *views);
    if (!todo || !views) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc && ntodo) {
        for (int t = 0; t < threads; t++) decoder_view(&views[t], dec);
        ts_progress pr;
        progress_begin(&pr, S->progress, "fit", "shape", (long)ntodo);
        stage_b_job J = {c, sh, todo, views, part, PTHREAD_MUTEX_INITIALIZER, &pr, 0, 0, {0}};
        ts_parallel_for(ntodo, threads, stage_b_range, &J);
        if (J.rc) rc = J.rc, *err = J.err;
        else if (stage_interrupted()) rc = ts_fail(err, TS_EINTR, "interrupted in stage B after %ld of %zu shapes", J.done, ntodo);
        else progress_end(&pr, "stage=B");
        nn_set_threads(S->threads); /* share 0 ran on this thread, at one thread */
        for (int t = 0; t < threads; t++) decoder_free(&views[t]);
    }
    free(views);
    free(todo);
    return rc;
}

/* ------------------------------------------------------------ noise probe
 *
 * How much sampler error the decoder tolerates: each shape's held-out IoU
 * with Gaussian noise of sigma normalized units added to its planes, a
 * normalized unit being 3 std of the channel over the train split's planes
 * (what normalize's default k makes [-1, 1]). Metrics iou_noise_<sigma>. */

static const double PROBE_SIGMA[] = {0.02, 0.05, 0.1};
#define NPROBE (sizeof PROBE_SIGMA / sizeof *PROBE_SIGMA)

static int noise_probe(stage_ctx *S, const fit_cfg *c, const shape *sh, size_t n, const char *part, decoder *dec, ts_err *err) {
    size_t len = c->plane_len, RR = (size_t)c->R * c->R;
    float *all = malloc((n + 1) * len * sizeof *all), *noisy = malloc(len * sizeof *noisy);
    double *sum = calloc((size_t)c->C, sizeof *sum), *sq = calloc((size_t)c->C, sizeof *sq), *unit = calloc((size_t)c->C, sizeof *unit);
    int rc = all && noisy && sum && sq && unit ? TS_OK : ts_fail(err, TS_EINTERNAL, "out of memory for the noise probe");
    size_t used = 0;
    for (size_t k = 0; k < n && !rc; k++) {
        char p[PATH_MAX + 300], *data = NULL;
        size_t got = 0;
        planes_path(p, sizeof p, part, sh[k].id);
        if ((rc = fs_read_all(p, len * sizeof(float) + 1, &data, &got, err))) break;
        if (got != len * sizeof(float)) rc = ts_fail(err, TS_EINTERNAL, "%s: %zu bytes, not %zu", p, got, len * sizeof(float));
        if (!rc) memcpy(all + k * len, data, len * sizeof(float));
        free(data);
        if (rc || strcmp(sh[k].split, "train")) continue;
        for (size_t q = 0; q < 3 * (size_t)c->C; q++)
            for (size_t i = 0; i < RR; i++) {
                double v = all[k * len + q * RR + i];
                sum[q % c->C] += v, sq[q % c->C] += v * v;
            }
        used++;
    }
    double cnt = 3.0 * (double)RR * (double)(used ? used : 1);
    for (int ch = 0; ch < c->C; ch++) unit[ch] = 3 * sqrt(fmax(0, sq[ch] / cnt - (sum[ch] / cnt) * (sum[ch] / cnt)));
    batch_buf b = {0};
    for (size_t j = 0; j < NPROBE && !rc && used; j++) {
        double total = 0;
        for (size_t k = 0; k < n && !rc; k++) {
            ts_rng r;
            rng_stream(&r, c->seed, hash64_str(sh[k].id) ^ (0x70726f6265ull + j));
            for (size_t q = 0; q < 3 * (size_t)c->C; q++)
                for (size_t i = 0; i < RR; i++)
                    noisy[q * RR + i] = all[k * len + q * RR + i] + (float)(PROBE_SIGMA[j] * unit[q % c->C] * rng_normal(&r));
            double loss, iou;
            rc = score(dec, noisy, &sh[k], c, &b, &loss, &iou, err);
            total += iou;
        }
        char name[48];
        snprintf(name, sizeof name, "iou_noise_%g", PROBE_SIGMA[j]);
        if (!rc) metrics_num(&S->metrics, name, total / (double)n);
        if (!rc) printf("fit: planes with noise %g (normalized units): mean IoU %.4f\n", PROBE_SIGMA[j], total / (double)n);
    }
    batch_free(&b);
    free(all), free(noisy), free(sum), free(sq), free(unit);
    return rc;
}

/* fits.tsv in the shapes' order, and the summary */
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
static int publish(stage_ctx *S, const fit_cfg *c, const char *part, const char *out, const shape *sh, size_t n, const decoder *dec,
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

/* ------------------------------------------------------------ shards
 *
 * A sharded fit (--shard): the head job loads every shape, draws the subset,
 * runs stage A and writes the decoder with the subset's planes, plus
 * shapes.tsv, the order of every shape kept; share I of N fits the shapes
 * at positions k = I mod N of that order that stage A did not fit; the
 * merge writes the planes and records of the head and the shares in the
 * unsharded run's order, through the same code, so its triplanes.h5 and
 * fits.tsv equal the unsharded run's byte for byte. */

#define SHAPES_HEADER "id\tdomain\tsplit"

static int write_shape_order(const char *part, const shape *sh, size_t n, ts_err *err) {
    char p[PATH_MAX + 16];
    snprintf(p, sizeof p, "%s/shapes.tsv", part);
    fs_atomic fa;
    int rc = fs_atomic_open(&fa, p, err);
    if (rc) return rc;
    fprintf(fa.f, "%s\n", SHAPES_HEADER);
    for (size_t k = 0; k < n; k++) fprintf(fa.f, "%s\t%s\t%s\n", sh[k].id, sh[k].domain, sh[k].split);
    return fs_atomic_commit(&fa, err);
}

/* the head's shape order and (fits not NULL) its stage-A records */
static int read_head(const char *head, tsv_table *order, tsv_table *fits, ts_err *err) {
    char p[PATH_MAX + 16];
    memset(order, 0, sizeof *order);
    if (fits) memset(fits, 0, sizeof *fits);
    snprintf(p, sizeof p, "%s/shapes.tsv", head);
    int rc = tsv_read(order, p, err);
    const char *need[] = {"id", "domain", "split"};
    if (!rc) rc = tsv_require(order, p, need, 3, err);
    snprintf(p, sizeof p, "%s/fits.tsv", head);
    if (!rc && fits) rc = tsv_read(fits, p, err);
    return rc;
}

/* this share's ids: positions I mod N of the head's order, less stage A's */
static int share_ids(const stage_ctx *S, const tsv_table *order, const tsv_table *fits, tsv_table *mine, ts_err *err) {
    memset(mine, 0, sizeof *mine);
    size_t cap = 0;
    for (size_t k = 0; k < order->nrows; k++) {
        if (!stage_shard_takes(S, k) || tsv_find(fits, order->rows[k][0])) continue;
        if (mine->nrows == cap) {
            cap = cap ? 2 * cap : 64;
            char ***rows = realloc(mine->rows, cap * sizeof *rows);
            if (!rows) return ts_fail(err, TS_EINTERNAL, "out of memory");
            mine->rows = rows;
        }
        mine->rows[mine->nrows++] = order->rows[k];
    }
    mine->ncols = order->ncols;
    return TS_OK;
}

/* the merge: every record and plane of the head and the shares into the partial output */
static int gather_shares(const stage_ctx *S, const char *part, const fit_cfg *c, ts_err *err) {
    char *const *parts;
    size_t np = stage_shard_parts(S, "triplanes", &parts);
    char donep[PATH_MAX + 32];
    snprintf(donep, sizeof donep, "%s/.done.tsv", part);
    remove(donep);
    int rc = TS_OK;
    for (size_t k = 0; k <= np && !rc; k++) {
        const char *dir = k == 0 ? stage_shard_head(S, "triplanes") : parts[k - 1];
        char p[PATH_MAX + 32];
        snprintf(p, sizeof p, "%s/triplanes.h5", dir);
        planeset ps;
        if ((rc = planeset_read(p, &ps, err))) break;
        if (ps.C != c->C || ps.R != c->R) rc = ts_fail(err, TS_EINPUT, "%s: R=%d C=%d planes, this fit writes R=%d C=%d", p, ps.R, ps.C, c->R, c->C);
        tsv_table fits = {0};
        snprintf(p, sizeof p, "%s/fits.tsv", dir);
        if (!rc) rc = tsv_read(&fits, p, err);
        for (size_t r = 0; r < ps.N && !rc; r++) {
            char **row = tsv_find(&fits, ps.ids[r]);
            if (!row) { rc = ts_fail(err, TS_EINPUT, "%s: no record of shape %s", p, ps.ids[r]); break; }
            char pp[PATH_MAX + 300], line[1024];
            planes_path(pp, sizeof pp, part, ps.ids[r]);
            rc = fs_write_atomic(pp, ps.planes + r * c->plane_len, c->plane_len * sizeof(float), err);
            snprintf(line, sizeof line, "%s\t%s\t%s\t%s\t%s\t%s", row[0], row[1], row[2], row[3], row[4], row[5]);
            if (!rc) rc = tsv_log_append(donep, FITS_HEADER, line, err);
        }
        tsv_free(&fits);
        planeset_free(&ps);
    }
    return rc;
}

/* --shard merge/N: no samples are read; the shapes come from the head's order */
static int run_merge(stage_ctx *S, const fit_cfg *c0, const char *out, const char *part, ts_err *err) {
    fit_cfg c = *c0;
    const char *head = stage_shard_head(S, "triplanes");
    tsv_table order;
    int rc = read_head(head, &order, NULL, err); /* the records come with the planes, in gather_shares */
    shape *sh = rc ? NULL : calloc(order.nrows + 1, sizeof *sh);
    if (!rc && !sh) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t k = 0; !rc && k < order.nrows; k++) {
        snprintf(sh[k].id, sizeof sh[k].id, "%s", order.rows[k][0]);
        snprintf(sh[k].domain, sizeof sh[k].domain, "%s", order.rows[k][1]);
        snprintf(sh[k].split, sizeof sh[k].split, "%s", order.rows[k][2]);
    }
    char from[PATH_MAX + 16], to[PATH_MAX + 16];
    snprintf(from, sizeof from, "%s/rejects.tsv", head);
    snprintf(to, sizeof to, "%s/rejects.tsv", part);
    tsv_table rj = {0};
    if (!rc) rc = tsv_read(&rj, from, err);
    if (!rc) rc = fs_copy_file(from, to, (size_t)1 << 30, err);
    nn_arena arena;
    arena_init(&arena);
    decoder dec;
    memset(&dec, 0, sizeof dec);
    if (!rc) rc = load_decoder(head, &c, &dec, &arena, err);
    if (!rc) rc = gather_shares(S, part, &c, err);
    if (!rc) rc = publish(S, &c, part, out, sh, order.nrows, &dec, arena.total, rj.nrows, err);
    decoder_free(&dec);
    arena_free(&arena);
    free(sh);
    tsv_free(&rj);
    tsv_free(&order);
    return rc;
}

/* ------------------------------------------------------------ run */

static int run(stage_ctx *S, ts_err *err) {
    fit_cfg c;
    fit_cfg_from(S, &c);
    const char *out = stage_out(S, "triplanes");
    char part[PATH_MAX];
    int resumed = 0, rc = stage_out_dir_begin(out, S->resume, part, sizeof part, &resumed, err);
    if (rc) return rc;
    char dirp[PATH_MAX + 16];
    snprintf(dirp, sizeof dirp, "%s/.planes", part);
    if ((rc = fs_mkdir_p(dirp, err))) return rc;
    if (S->shard_role == SHARD_MERGE) return run_merge(S, &c, out, part, err);
    rejects rej;
    if ((rc = rejects_begin(&rej, "trishift-fit", part, resumed, c.max_rejects, err))) return rc;
    rej.empty_ok = S->shard_role == SHARD_PART; /* a share may hold no shape */

    /* a share loads only its shapes, and takes the decoder and the order from the head */
    tsv_table order = {0}, afits = {0}, mine = {0};
    const char *head = S->shard_role == SHARD_PART ? stage_shard_head(S, "triplanes") : NULL;
    if (head && !(rc = read_head(head, &order, &afits, err))) rc = share_ids(S, &order, &afits, &mine, err);

    shape *sh = NULL;
    size_t n = 0, cap = 0, total_rows = 0;
    char *const *sets;
    size_t nsets = stage_in_list(S, "samples", &sets);
    for (size_t k = 0; k < nsets && !rc; k++) rc = load_set(sets[k], head ? &mine : NULL, &sh, &n, &cap, &rej, err);
    total_rows = n + rej.n;
    for (size_t k = 0; k < n; k++) sh[k].nh = (size_t)(c.holdout * (double)sh[k].nu);
    if (head && !rc && n != mine.nrows) rc = ts_fail(err, TS_EINPUT, "share %d/%d: %zu of its %zu shapes are in the samples", S->shard_i, S->shard_n, n, mine.nrows);

    char donep[PATH_MAX + 32];
    snprintf(donep, sizeof donep, "%s/.done.tsv", part);
    tsv_table done = {0};
    if (!rc && resumed) rc = tsv_log_load(donep, &done, err);

    nn_arena arena;
    arena_init(&arena);
    decoder dec;
    memset(&dec, 0, sizeof dec);
    size_t dec_total = 0;
    if (!rc) rc = rejects_finish(&rej, n, total_rows, err);
    if (!rc && head) {
        rc = load_decoder(head, &c, &dec, &arena, err);
        dec_total = arena.total;
    } else if (!rc) {
        rc = decoder_phase(S, &c, sh, n, resumed, part, &dec, &arena, &dec_total, err);
    }
    if (!rc) { /* stage A's shapes are recorded now */
        tsv_free(&done);
        rc = fs_exists(donep) ? tsv_log_load(donep, &done, err) : TS_OK;
    }
    size_t keep = n;
    if (!rc && S->shard_role == SHARD_HEAD) {
        /* the head publishes the order, the decoder and stage A's shapes */
        rc = write_shape_order(part, sh, n, err);
        keep = 0;
        for (size_t k = 0; k < n; k++)
            if (tsv_find(&done, sh[k].id)) { shape t = sh[keep]; sh[keep++] = sh[k]; sh[k] = t; }
    } else if (!rc) {
        rc = stage_b_phase(S, &c, sh, n, &done, &dec, part, err);
        if (!rc && S->shard_role != SHARD_PART && n) rc = noise_probe(S, &c, sh, n, part, &dec, err); /* a share has too few shapes for the statistics */
    }
    if (!rc) rc = publish(S, &c, part, out, sh, keep, &dec, dec_total, rej.n, err);
    decoder_free(&dec);
    arena_free(&arena);
    for (size_t k = 0; k < n; k++) free(sh[k].pts), free(sh[k].occ);
    free(sh);
    tsv_free(&done);
    free(mine.rows);
    tsv_free(&order);
    tsv_free(&afits);
    rejects_free(&rej);
    return rc;
}

STAGE_MAIN("trishift-fit", run)
