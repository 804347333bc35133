/* trishift-train — a DDPM on one domain's normalized triplanes.
 *
 * Each step: a batch in a seeded per-epoch order, t uniform in [0, T)
 * (or, with probability focus_fraction, in [0, focus_t): where translation
 * runs),
 * x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps, the UNet predicts eps, MSE,
 * backward; the shared training loop (nn/trainloop.h) clips, steps Adam,
 * keeps the EMA and checkpoints, so a resumed run is the uninterrupted one,
 * bit for bit, at the same thread count. Samples from noise at the end go
 * through the diffusion library's sampler (diffusion/sample.h). */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "core/stage.h"
#include "diffusion/sample.h"
#include "diffusion/schedule.h"
#include "diffusion/selfcond.h"
#include "io/plot.h"
#include "nn/arena.h"
#include "nn/gemm.h"
#include "nn/h5.h"
#include "nn/modelcfg.h"
#include "nn/ops.h"
#include "nn/planeset.h"
#include "nn/dist.h"
#include "nn/trainloop.h"
#include "nn/triplane.h"
#include "nn/unet.h"
#include "occupancy.h"

typedef struct {
    const planeset *ps;
    const size_t *data;  /* training item -> shape index */
    unet *u;
    const dd_schedule *dd;
    size_t per;
    int planes_per, prediction, mirror;
    int curve_batch;       /* the denoising curve's draws a forward: the training batch, or fewer (TS_DENOISE_BATCH, a test hook) */
    int focus_t;           /* t in [0, focus_t) is drawn with probability focus_fraction (0: t uniform in [0, T) only) */
    double focus_fraction;
    double min_snr_gamma;
    float *x0, *eps, *xt, *dy, *tt, *tgt; /* [B][per] each, tt [B] */
    /* a class-conditional model (condition_on): each item's class, the null label's probability, the batch's labels */
    const int *item_class;
    int nclasses;
    double label_dropout;
    int *labels;
    /* the occupancy term (occupancy.h): its weight, the t it acts below (T: every t) */
    occ_term *occ;
    double occ_weight;
    int occ_t_max;
    int *mirrored; /* [B]: item b's x0 is mirrored */
    /* self-conditioning (diffusion/selfcond.h): the model's input with its estimate, the estimate [B][per] */
    dd_selfcond *sc;
    float *est;
    /* the samples' autoguidance: output = EMA's + guide_weight (EMA's - raw weights') at t >= guide_t_min;
     * raw [arena total] the trained weights, guide_out [B][per] the EMA's output while the raw ones run */
    double guide_weight;
    int guide_t_min;
    const float *raw;
    float *guide_out;
} train_ctx;

/* The model's clipped x0 estimate est[B][per] from its output at x[B][per], item b at t[b]. */
static void x0_estimate(const train_ctx *c, const float *x, const float *out, const float *t, int B, float *est) {
    for (int b = 0; b < B; b++) {
        size_t o = (size_t)b * c->per;
        dd_eps_of_output(c->dd, c->prediction, (int)t[b], x + o, out + o, est + o, c->per);
        dd_predict_x0(c->dd, (int)t[b], x + o, est + o, est + o, c->per, 1);
    }
}

/* Self-conditioning's input for the B items x at t[B] into c->sc->in: item b's estimate is zero unless
 * use[b], else the model's x0 estimate from a forward with a zero one, held (no gradient flows into it). */
static int self_condition_input(train_ctx *c, const float *x, const float *t, int B, const int *use, ts_err *err) {
    int images = B * c->planes_per, any = 0;
    size_t len = c->per / (size_t)c->planes_per;
    for (int b = 0; b < B; b++) any |= use[b];
    dd_selfcond_concat(c->sc->in, x, NULL, images, len);
    if (!any) return TS_OK;
    t4 in = {c->sc->in, images, c->u->cfg.in_channels, c->ps->R, c->ps->R};
    t4 y = unet_forward(c->u, in, t, NULL);
    if (!y.d) return nn_out_of_memory(err, "the UNet's forward (the self-conditioning estimate)");
    x0_estimate(c, x, y.d, t, B, c->est);
    for (int b = 0; b < B; b++)
        if (!use[b]) memset(c->est + (size_t)b * c->per, 0, c->per * sizeof *c->est);
    dd_selfcond_concat(c->sc->in, x, c->est, images, len);
    return TS_OK;
}

/* item b's clean planes, mirrored left-right with probability 1/2 when the augmentation is on; 1 when mirrored */
static int load_item(const train_ctx *c, size_t item, ts_rng *r, float *x0) {
    const float *src = c->ps->planes + c->data[item] * c->per;
    if (c->mirror && (rng_u64(r) & 1)) { triplane_mirror_x(x0, src, c->ps->C, c->ps->R); return 1; }
    memcpy(x0, src, c->per * sizeof *x0);
    return 0;
}

/* the occupancy term of every item with t below its bound: its weight times the batch's mean into *loss, its gradient into dy */
static int add_occupancy_term(train_ctx *c, const size_t *items, int B, const float *x0_hat, ts_rng *r, double *loss, ts_err *err) {
    for (int b = 0; b < B; b++) {
        if ((int)c->tt[b] >= c->occ_t_max) continue;
        size_t o = (size_t)b * c->per;
        double v = 0;
        if (occ_term_item(c->occ, c->data[items[b]], c->mirrored[b], c->x0 + o, x0_hat + o, c->dy + o, (float)(c->occ_weight / B), &r[b], &v))
            return nn_out_of_memory(err, "the decoder (the occupancy term)");
        *loss += c->occ_weight * v / B;
    }
    return TS_OK;
}

static int denoise_step(void *vc, const size_t *items, int B, ts_rng *r, double *loss, ts_err *err) {
    train_ctx *c = vc;
    size_t per = c->per, bn = (size_t)B * per;
    for (int b = 0; b < B; b++) {
        int t = dd_draw_t(c->dd, &r[b], c->focus_t, c->focus_fraction);
        c->tt[b] = (float)t;
        for (size_t i = 0; i < per; i++) c->eps[(size_t)b * per + i] = (float)rng_normal(&r[b]);
        c->mirrored[b] = load_item(c, items[b], &r[b], c->x0 + (size_t)b * per); /* its draw after the noise: without the mirror, the streams are as before */
        dd_q_sample(c->dd, t, c->x0 + (size_t)b * per, c->eps + (size_t)b * per, c->xt + (size_t)b * per, per);
        dd_target(c->dd, c->prediction, t, c->x0 + (size_t)b * per, c->eps + (size_t)b * per, c->tgt + (size_t)b * per, per);
        if (c->nclasses) /* drawn last: an unconditional model's streams are as before */
            c->labels[b] = rng_uniform(&r[b]) < c->label_dropout ? c->nclasses : c->item_class[items[b]];
    }
    c->u->labels = c->nclasses ? c->labels : NULL;
    if (c->sc) { /* half the items (a coin drawn last from each one's stream) get the held estimate */
        int use[B];
        for (int b = 0; b < B; b++) use[b] = (int)(rng_u64(&r[b]) & 1);
        int rc = self_condition_input(c, c->xt, c->tt, B, use, err);
        if (rc) return rc;
    }
    t4 in = {c->sc ? c->sc->in : c->xt, B * c->planes_per, c->u->cfg.in_channels, c->ps->R, c->ps->R};
    t4 y = unet_forward(c->u, in, c->tt, c->u->cfg.dropout > 0 ? &r[B] : NULL);
    if (!y.d) return nn_out_of_memory(err, "the UNet's forward");
    memset(c->dy, 0, bn * sizeof *c->dy);
    if (c->min_snr_gamma <= 0) { /* one mean over the batch */
        *loss = mse_forward(y.d, c->tgt, bn);
        mse_backward(c->dy, y.d, c->tgt, bn, 1.0f);
    } else { /* each item's MSE weighted, the batch's mean of those */
        *loss = 0;
        for (int b = 0; b < B; b++) {
            double w = dd_loss_weight(c->dd, c->prediction, (int)c->tt[b], c->min_snr_gamma);
            size_t o = (size_t)b * per;
            *loss += w * mse_forward(y.d + o, c->tgt + o, per) / B;
            mse_backward(c->dy + o, y.d + o, c->tgt + o, per, (float)(w / B));
        }
    }
    if (c->occ) { /* its points drawn after everything else: without the term, the streams are as before */
        int rc = add_occupancy_term(c, items, B, y.d, r, loss, err);
        if (rc) return rc;
    }
    t4 dyt = y;
    dyt.d = c->dy;
    if (!unet_backward(c->u, dyt).d) return nn_out_of_memory(err, "the UNet's backward");
    return TS_OK;
}

/* Autoguidance with the raw weights as the weaker model: out[n] (the EMA's output at in) <- out + w (out - raw's).
 * The arena's params are the EMA's again on return; the raw weights' output lands in the UNet's
 * buffer that out points into, so the EMA's is kept aside first. */
static int autoguide_output(train_ctx *c, t4 in, const float *tt, float *out, size_t n, ts_err *err) {
    nn_arena *a = &c->u->arena;
    memcpy(c->guide_out, out, n * sizeof *out);
    memcpy(a->params, c->raw, a->total * sizeof(float));
    t4 y = unet_forward(c->u, in, tt, NULL);
    memcpy(a->params, a->ema, a->total * sizeof(float));
    if (!y.d) return nn_out_of_memory(err, "the UNet's forward while sampling (the raw weights, autoguidance)");
    float w = (float)c->guide_weight;
    for (size_t i = 0; i < n; i++) out[i] = c->guide_out[i] + w * (c->guide_out[i] - y.d[i]);
    return TS_OK;
}

static int eps_of_model(void *vc, const float *x, int B, int t, float *eps, ts_err *err) {
    train_ctx *c = vc;
    if (stage_interrupted()) return ts_fail(err, TS_EINTR, "interrupted while sampling; the trained model is checkpointed, --resume samples again");
    ts_kill_point("train.sample"); /* the resume test: killed while sampling */
    float tt[B];
    for (int b = 0; b < B; b++) tt[b] = (float)t;
    t4 in = {c->sc ? (float *)dd_selfcond_input(c->sc, x, B, t) : (float *)x, B * c->planes_per, c->u->cfg.in_channels, c->ps->R, c->ps->R};
    t4 y = unet_forward(c->u, in, tt, NULL);
    if (!y.d) return nn_out_of_memory(err, "the UNet's forward while sampling");
    size_t n = (size_t)B * c->per;
    if (c->guide_weight > 0 && t >= c->guide_t_min) {
        int rc = autoguide_output(c, in, tt, y.d, n, err);
        if (rc) return rc;
    }
    dd_eps_of_output(c->dd, c->prediction, t, x, y.d, eps, n);
    if (c->sc) { /* the estimate for the steps after this one */
        dd_predict_x0(c->dd, t, x, eps, c->est, n, 1);
        dd_selfcond_record(c->sc, c->est, B, t);
    }
    return TS_OK;
}

/* Copies what makes a plane file readable (statistics and decoder) from src to f. */
static int copy_stats_and_decoder(const h5file *f, const char *planes_path, const planeset *ps, ts_err *err) {
    h5file src;
    int rc = h5_open_read(&src, planes_path, err);
    if (rc) return rc;
    const char *copy[] = {"stats/mean", "stats/std", "stats/lo", "stats/hi"};
    for (int i = 0; i < 4 && !rc; i++) {
        if (!h5_exists(&src, copy[i])) continue; /* a planes set without statistics: samples stay as they are */
        float *d = NULL;
        size_t n, dm[H5T_MAX_RANK];
        int rank;
        rc = h5_read_f32(&src, copy[i], &d, &n, &rank, dm, err);
        if (!rc) rc = h5_write_f32(f, copy[i], d, rank, dm, err);
        free(d);
    }
    int has_decoder = h5_exists(&src, "decoder/fc1.weight");
    h5_close(&src);
    if (!rc && has_decoder) {
        nn_arena da;
        rc = planeset_load_decoder(&da, planes_path, ps, err);
        if (!rc) rc = planeset_write_decoder(f, &da, da.total, err);
        arena_free(&da);
    }
    return rc;
}

typedef struct {
    const char *planes_path, *domain;
    const planeset *ps;
    const float *all;
    int count;
} sample_file;

static int fill_samples(h5file *f, const void *vctx, ts_err *err) {
    const sample_file *c = vctx;
    const planeset *ps = c->ps;
    int count = c->count;
    int rc = planeset_create_planes(f, (size_t)count, ps->C, ps->R, err);
    if (!rc) rc = h5_write_rows(f, "planes", 0, (size_t)count, c->all, err);
    char **ids = calloc((size_t)count + 1, sizeof *ids), **doms = calloc((size_t)count + 1, sizeof *doms),
         **splits = calloc((size_t)count + 1, sizeof *splits);
    for (int i = 0; ids && doms && splits && i < count; i++) {
        ids[i] = malloc(32);
        if (ids[i]) snprintf(ids[i], 32, "sample-%04d", i);
        doms[i] = (char *)c->domain, splits[i] = "sample";
    }
    planeset meta = *ps;
    meta.N = (size_t)count, meta.ids = ids, meta.domains = doms, meta.splits = splits;
    if (!ids || !doms || !splits) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) rc = planeset_write_meta(f, &meta, err);
    if (ids) h5_free_strings(ids, (size_t)count);
    free(doms), free(splits);
    if (!rc) rc = copy_stats_and_decoder(f, c->planes_path, ps, err);
    return rc;
}

/* EMA samples from pure noise, in the planes layout with the training set's statistics and decoder;
 * each starts from temperature x a standard normal draw (1: the sampler's own noise, bit for bit) */
static int write_samples(const char *path, const char *planes_path, train_ctx *c, const char *domain, int count, int batch, int ddim_steps,
                         double ddim_eta, double temperature, uint64_t seed, prog_mode pm, ts_err *err) {
    nn_arena *a = &c->u->arena;
    size_t per = c->per;
    float *keep = malloc(a->total * sizeof(float)), *all = malloc((size_t)count * per * sizeof(float));
    ts_rng *rngs = malloc((size_t)batch * sizeof *rngs);
    c->guide_out = c->guide_weight > 0 ? malloc((size_t)batch * per * sizeof(float)) : NULL;
    if (!keep || !all || !rngs || (c->guide_weight > 0 && !c->guide_out)) {
        free(keep), free(all), free(rngs), free(c->guide_out);
        return ts_fail(err, TS_EINTERNAL, "out of memory");
    }
    memcpy(keep, a->params, a->total * sizeof(float));
    c->raw = keep;
    memcpy(a->params, a->ema, a->total * sizeof(float));
    ts_progress pr;
    long done = 0;
    dd_sampler s = {.sched = c->dd, .sampler = ddim_steps > 0 ? DD_SAMPLER_DDIM : DD_SAMPLER_DDPM, .var_kind = DD_VAR_SMALL, .ddim_steps = ddim_steps, .ddim_eta = ddim_eta,
                    .eps = eps_of_model, .ctx = c, .progress = &pr, .progress_done = &done, .progress_extra = "samples"};
    int *ts = malloc(((size_t)c->dd->T + 1) * sizeof *ts), per_sample = ts ? dd_sampler_timesteps(&s, c->dd->T - 1, ts) : c->dd->T;
    free(ts);
    progress_begin(&pr, pm, "train", "sampling_step", (long)((count + batch - 1) / batch) * per_sample);
    int rc = TS_OK;
    for (int s0 = 0; s0 < count && !rc; s0 += batch) {
        int b = count - s0 < batch ? count - s0 : batch;
        float *x = all + (size_t)s0 * per;
        for (int i = 0; i < b; i++) {
            rng_stream(&rngs[i], seed, 0x73616d706c6573ull + (uint64_t)(s0 + i));
            for (size_t j = 0; j < per; j++) x[(size_t)i * per + j] = (float)(temperature * rng_normal(&rngs[i]));
        }
        if (c->sc) dd_selfcond_reset(c->sc); /* a new batch of trajectories */
        rc = dd_sample(&s, x, b, per, c->dd->T - 1, rngs, err);
    }
    progress_end(&pr, "samples");
    memcpy(a->params, keep, a->total * sizeof(float));
    free(c->guide_out), c->guide_out = NULL, c->raw = NULL;
    sample_file sf = {.planes_path = planes_path, .domain = domain, .ps = c->ps, .all = all, .count = count};
    if (!rc) rc = h5_write_atomic(path, fill_samples, &sf, err);
    free(keep), free(all), free(rngs);
    return rc;
}

/* ---- the denoising curve: how well the EMA model estimates x0 from x_t, per t bucket ----
 * For the domain's training shapes and its held-out (test) ones: `draws` noisy draws per shape and
 * bucket of [t0, t1), each shape's own stream (salt apart for each curve); the error is the RMS of
 * x0_hat - x0 (x0_hat as the sampler takes it: from the model's eps, clipped). It tells how far SDEdit
 * from N brings back a shape of the domain. input_out (may be NULL) gets the same for x_t / sqrt(abar),
 * the estimate that leaves x_t as it is: below where the two cross the model loses the input's detail. */
enum { DENOISE_BUCKETS = 10, DENOISE_DRAWS = 2, DENOISE_LOW_DRAWS = 1, DENOISE_LOW_SALT = 32 };

/* the first t of bucket k of [t0, t1) (k = DENOISE_BUCKETS: t1) */
static int bucket_start(int t0, int t1, int k) { return t0 + k * (t1 - t0) / DENOISE_BUCKETS; }

/* the curve's progress over both curves: draws done of total */
typedef struct {
    ts_progress pr;
    long done;
} curve_progress;

/* The model's x0 errors of the nb draws held in c->xt/c->x0 at c->tt, summed in draw order */
static int denoise_batch(train_ctx *c, int nb, float *hat, double *sum, long *cnt, curve_progress *cp, ts_err *err) {
    size_t per = c->per;
    t4 in = {c->xt, nb * c->planes_per, c->u->cfg.in_channels, c->ps->R, c->ps->R};
    if (c->sc) { /* as a self-conditioned model denoises: a first estimate from a zero one, then with it */
        int use[nb];
        for (int b = 0; b < nb; b++) use[b] = 1;
        int rc = self_condition_input(c, c->xt, c->tt, nb, use, err);
        if (rc) return rc;
        in.d = c->sc->in;
    }
    t4 y = unet_forward(c->u, in, c->tt, NULL);
    if (!y.d) return nn_out_of_memory(err, "the UNet's forward (the denoising curve)");
    for (int b = 0; b < nb; b++) {
        size_t o = (size_t)b * per;
        int t = (int)c->tt[b];
        dd_eps_of_output(c->dd, c->prediction, t, c->xt + o, y.d + o, hat, per);
        dd_predict_x0(c->dd, t, c->xt + o, hat, hat, per, 1);
        double e2 = 0;
        for (size_t i = 0; i < per; i++) e2 += ((double)hat[i] - c->x0[o + i]) * ((double)hat[i] - c->x0[o + i]);
        *sum += sqrt(e2 / (double)per), ++*cnt;
        progress_update(&cp->pr, ++cp->done, "denoising curve");
    }
    return TS_OK;
}

/* the curve's draws a forward: the training batch B, for which every buffer is sized, or fewer where
 * the test hook TS_DENOISE_BATCH asks */
static int curve_batch_of(int B) {
    const char *cb = getenv("TS_DENOISE_BATCH");
    int n = cb ? atoi(cb) : 0;
    return n > 0 && n < B ? n : B;
}

/* A bucket's draws go through the model in batches of the training batch's size (every buffer is
 * sized for it): each draw's t and noise come from its shape's stream in the order of one draw at a
 * time, and its error is summed in draw order; only the batched GEMMs' rounding differs from single
 * forwards (test_trainstage compares the two through TS_DENOISE_BATCH=1). */
static int denoise_error(train_ctx *c, const size_t *shapes, size_t n, uint64_t seed, int t0, int t1, int draws, uint64_t salt,
                         double err_out[DENOISE_BUCKETS], double input_out[DENOISE_BUCKETS], curve_progress *cp, ts_err *err) {
    size_t per = c->per;
    float *hat = malloc(per * sizeof *hat);
    int rc = hat ? TS_OK : ts_fail(err, TS_EINTERNAL, "out of memory");
    for (int k = 0; k < DENOISE_BUCKETS && !rc; k++) {
        double sum = 0, in_sum = 0;
        long cnt = 0;
        int nb = 0;
        for (size_t s = 0; s < n && !rc; s++) {
            ts_rng r;
            rng_stream(&r, seed, 0x64656e6f697365ull + shapes[s] * 64 + (uint64_t)k + salt);
            for (int d = 0; d < draws && !rc; d++) {
                int t = rng_int(&r, bucket_start(t0, t1, k), bucket_start(t0, t1, k + 1) - 1);
                float *x0 = c->x0 + (size_t)nb * per, *xt = c->xt + (size_t)nb * per, *eps = c->eps + (size_t)nb * per;
                memcpy(x0, c->ps->planes + shapes[s] * per, per * sizeof *x0);
                for (size_t i = 0; i < per; i++) eps[i] = (float)rng_normal(&r);
                dd_q_sample(c->dd, t, x0, eps, xt, per);
                if (input_out) {
                    double ra = c->dd->sqrt_recip_abar[t], e2 = 0;
                    for (size_t i = 0; i < per; i++) e2 += (ra * xt[i] - x0[i]) * (ra * xt[i] - x0[i]);
                    in_sum += sqrt(e2 / (double)per);
                }
                c->tt[nb++] = (float)t;
                if (nb == c->curve_batch) rc = denoise_batch(c, nb, hat, &sum, &cnt, cp, err), nb = 0;
            }
        }
        if (!rc && nb) rc = denoise_batch(c, nb, hat, &sum, &cnt, cp, err);
        err_out[k] = cnt ? sum / (double)cnt : NAN;
        if (input_out) input_out[k] = cnt ? in_sum / (double)cnt : NAN;
    }
    free(hat);
    return rc;
}

/* one curve: per bucket of [t0, t1) the training and held-out errors (and the input's, where given) */
typedef struct {
    int t0, t1;
    double tr[DENOISE_BUCKETS], te[DENOISE_BUCKETS], in[DENOISE_BUCKETS];
    int has_te, has_in;
} denoise_curve;

static int write_curve_files(const char *part, const char *name, const denoise_curve *cv, const char *title, ts_err *err) {
    char p[PATH_MAX + 64];
    snprintf(p, sizeof p, "%s/%s.tsv", part, name);
    fs_atomic fa;
    int rc = fs_atomic_open(&fa, p, err);
    if (rc) return rc;
    fprintf(fa.f, "t_lo\tt_hi\ttrain_x0_rms\theld_out_x0_rms%s\n", cv->has_in ? "\tinput_x0_rms" : "");
    double xs[DENOISE_BUCKETS];
    for (int k = 0; k < DENOISE_BUCKETS; k++) {
        fprintf(fa.f, "%d\t%d\t%.5f\t%.5f", bucket_start(cv->t0, cv->t1, k), bucket_start(cv->t0, cv->t1, k + 1) - 1, cv->tr[k], cv->te[k]);
        if (cv->has_in) fprintf(fa.f, "\t%.5f", cv->in[k]);
        fputc('\n', fa.f);
        xs[k] = cv->t0 + (k + 0.5) * (cv->t1 - cv->t0) / DENOISE_BUCKETS;
    }
    if ((rc = fs_atomic_commit(&fa, err))) return rc;
    plot_series ser[3] = {{.x = xs, .y = cv->tr, .n = DENOISE_BUCKETS, .label = "training shapes", .rgb = {0.1f, 0.3f, 0.7f}, .width = 2, .markers = 1},
                          {.x = xs, .y = cv->te, .n = cv->has_te ? DENOISE_BUCKETS : 0, .label = "held-out shapes", .rgb = {0.85f, 0.4f, 0.1f}, .width = 2, .markers = 1},
                          {.x = xs, .y = cv->in, .n = cv->has_in ? DENOISE_BUCKETS : 0, .label = "x_t / sqrt(abar), no model (training shapes)", .rgb = {0.4f, 0.4f, 0.4f}, .width = 1, .markers = 1}};
    plot_spec sp = plot_spec_default(title, "diffusion timestep t (bucket centre)", "RMS of x0 estimate - x0");
    sp.xmin = cv->t0, sp.xmax = cv->t1, sp.ymin = 0;
    snprintf(p, sizeof p, "%s/%s.png", part, name);
    return plot_png(p, &sp, ser, cv->has_in ? 3 : cv->has_te ? 2 : 1, err);
}

static int denoise_curve_of(train_ctx *c, const size_t *tr, size_t ntr, const size_t *te, size_t nte, uint64_t seed, int t0, int t1, int draws,
                            uint64_t salt, int with_input, curve_progress *cp, denoise_curve *cv, ts_err *err) {
    memset(cv, 0, sizeof *cv);
    cv->t0 = t0, cv->t1 = t1, cv->has_te = nte > 0, cv->has_in = with_input;
    int rc = denoise_error(c, tr, ntr, seed, t0, t1, draws, salt, cv->tr, with_input ? cv->in : NULL, cp, err);
    if (!rc && nte) rc = denoise_error(c, te, nte, seed, t0, t1, draws, salt, cv->te, NULL, cp, err);
    for (int k = 0; !nte && k < DENOISE_BUCKETS; k++) cv->te[k] = NAN;
    return rc;
}

/* denoise.tsv and denoise.png: the x0 error per t bucket of [0, T) for the training and the held-out
 * shapes; denoise_low_t.{tsv,png} the same over [0, T/10) in finer buckets, beside x_t's own error
 * (where T >= 100: a bucket per T/100) */
static int write_denoise_curve(const char *part, train_ctx *c, const char *domain, uint64_t seed, prog_mode pm, ts_metrics *m, ts_err *err) {
    size_t *tr = malloc((c->ps->N + 1) * sizeof *tr), *te = malloc((c->ps->N + 1) * sizeof *te), ntr = 0, nte = 0;
    if (!tr || !te) { free(tr), free(te); return ts_fail(err, TS_EINTERNAL, "out of memory"); }
    for (size_t i = 0; i < c->ps->N; i++)
        if (!strcmp(c->ps->domains[i], domain)) {
            if (!strcmp(c->ps->splits[i], "train")) tr[ntr++] = i;
            else if (!strcmp(c->ps->splits[i], "test")) te[nte++] = i;
        }
    nn_arena *a = &c->u->arena;
    float *keep = malloc(a->total * sizeof(float));
    int T = c->dd->T, low = T >= 10 * DENOISE_BUCKETS;
    denoise_curve all, fine;
    int rc = keep ? TS_OK : ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) {
        memcpy(keep, a->params, a->total * sizeof(float));
        memcpy(a->params, a->ema, a->total * sizeof(float));
        curve_progress cp = {.done = 0};
        progress_begin(&cp.pr, pm, "train", "denoise_draw", (long)DENOISE_BUCKETS * (long)(ntr + nte) * (DENOISE_DRAWS + (low ? DENOISE_LOW_DRAWS : 0)));
        rc = denoise_curve_of(c, tr, ntr, te, nte, seed, 0, T, DENOISE_DRAWS, 0, 0, &cp, &all, err);
        if (!rc && low) rc = denoise_curve_of(c, tr, ntr, te, nte, seed, 0, T / 10, DENOISE_LOW_DRAWS, DENOISE_LOW_SALT, 1, &cp, &fine, err);
        progress_end(&cp.pr, "denoising curve");
        memcpy(a->params, keep, a->total * sizeof(float));
    }
    if (!rc) rc = write_curve_files(part, "denoise", &all, "denoising: error of the EMA model's x0 estimate", err);
    if (!rc && low) rc = write_curve_files(part, "denoise_low_t", &fine, "denoising below T/10: the EMA model's x0 estimate against x_t's own", err);
    if (!rc) {
        metrics_num(m, "x0_rms_train_t_lt_10pct", all.tr[0]);
        if (nte) metrics_num(m, "x0_rms_held_out_t_lt_10pct", all.te[0]), metrics_num(m, "x0_rms_held_out_t_10_20pct", all.te[1]);
        if (low && nte) metrics_num(m, "x0_rms_held_out_t_lt_1pct", fine.te[0]);
        if (low) metrics_num(m, "input_x0_rms_t_lt_1pct", fine.in[0]);
    }
    free(tr), free(te), free(keep);
    return rc;
}

/* the stage's own params, bound once (bind_params); the model's and the
 * training loop's come through modelcfg_from_stage and trainloop_from_stage */
typedef struct {
    const char *split, *domain, *prediction; /* domain "": the planes' only one */
    long resolution, channels;               /* 0: the planes' */
    int focus_t, mirror, samples, sample_steps, occupancy_t_max, occupancy_grid, self_condition;
    double focus_fraction, min_snr_gamma, sample_eta, sample_temperature, label_dropout, occupancy_loss, sigma_data;
    double sample_guidance;
    int sample_guidance_t_min;
    long occupancy_points;
    const char *condition_on;
    uint64_t seed;
} train_params;

static void bind_params(train_params *P, const stage_ctx *ctx) {
    P->split = stage_str(ctx, "split"), P->domain = stage_str(ctx, "domain"), P->prediction = stage_str(ctx, "prediction");
    P->resolution = stage_int(ctx, "resolution"), P->channels = stage_int(ctx, "channels");
    P->focus_t = (int)stage_int(ctx, "focus_t"), P->focus_fraction = stage_float(ctx, "focus_fraction");
    P->mirror = stage_bool(ctx, "mirror"), P->min_snr_gamma = stage_float(ctx, "min_snr_gamma");
    P->sigma_data = stage_float(ctx, "sigma_data");
    P->samples = (int)stage_int(ctx, "samples"), P->sample_steps = (int)stage_int(ctx, "sample_steps");
    P->sample_eta = stage_float(ctx, "sample_eta"), P->sample_temperature = stage_float(ctx, "sample_temperature");
    P->sample_guidance = stage_float(ctx, "sample_guidance"), P->sample_guidance_t_min = (int)stage_int(ctx, "sample_guidance_t_min");
    P->condition_on = stage_str(ctx, "condition_on"), P->label_dropout = stage_float(ctx, "label_dropout");
    P->occupancy_loss = stage_float(ctx, "occupancy_loss"), P->occupancy_t_max = (int)stage_int(ctx, "occupancy_t_max");
    P->occupancy_points = stage_int(ctx, "occupancy_points"), P->occupancy_grid = (int)stage_int(ctx, "occupancy_grid");
    P->self_condition = stage_bool(ctx, "self_condition");
    P->seed = (uint64_t)stage_int(ctx, "seed");
}

/* shape i is of the domain and in the split ("all": any) */
static int in_domain_split(const planeset *ps, size_t i, const char *domain, const char *split) {
    return !strcmp(ps->domains[i], domain) && (!strcmp(split, "all") || !strcmp(ps->splits[i], split));
}

/* condition_on: the training shapes of every listed domain in the split, each item's class its domain's
 * place in the list; domain (whose curve and samples are drawn, with label *target) must be one of them */
static int select_classes(const train_params *P, const planeset *ps, const char *in_path, modelcfg *mc, size_t **data, int **cls, size_t *nd,
                          int *target_class, ts_err *err) {
    int n = ts_split_names(P->condition_on, mc->classes, MODELCFG_MAX_DOMAINS);
    if (n < 2) return ts_fail(err, TS_EINPUT, "param condition_on: '%s' names %s; a class-conditional model needs two domains or more", P->condition_on,
                              n < 0 ? "too many domains" : "fewer than two");
    mc->nclasses = n, mc->u.num_classes = n + 1;
    int target = -1;
    for (int k = 0; k < n; k++) target = !strcmp(mc->classes[k], P->domain) ? k : target;
    if (target < 0) return ts_fail(err, TS_EINPUT, "param domain: '%s' is not one of condition_on (%s): name the domain to sample", P->domain, P->condition_on);
    *target_class = target;
    *data = malloc((ps->N + 1) * sizeof **data), *cls = malloc((ps->N + 1) * sizeof **cls);
    if (!*data || !*cls) return ts_fail(err, TS_EINTERNAL, "out of memory");
    *nd = 0;
    for (int k = 0; k < n; k++) {
        size_t before = *nd;
        for (size_t i = 0; i < ps->N; i++)
            if (in_domain_split(ps, i, mc->classes[k], P->split)) (*cls)[*nd] = k, (*data)[(*nd)++] = i;
        if (*nd == before) {
            char have[1024];
            planeset_describe(ps, have, sizeof have);
            return ts_fail(err, TS_EINPUT, "%s: param condition_on: no shape of domain '%s' in split '%s' (it holds: %s)", in_path, mc->classes[k], P->split, have);
        }
    }
    return TS_OK;
}

/* the training shapes: domain (the only one, unless named) and split */
static int select_data(const train_params *P, const planeset *ps, const char *in_path, const char **domain, size_t **data, size_t *nd, ts_err *err) {
    const char *split = P->split;
    *domain = P->domain;
    if (!(*domain)[0]) {
        for (size_t i = 1; i < ps->N; i++)
            if (strcmp(ps->domains[i], ps->domains[0]))
                return ts_fail(err, TS_EINPUT, "%s: the planes hold domains %s and %s: set the param domain to the one to learn", in_path,
                               ps->domains[0], ps->domains[i]);
        *domain = ps->N ? ps->domains[0] : "";
    }
    *nd = 0;
    *data = malloc((ps->N + 1) * sizeof **data);
    if (!*data) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t i = 0; i < ps->N; i++)
        if (in_domain_split(ps, i, *domain, split)) (*data)[(*nd)++] = i;
    if (!*nd) {
        char have[1024];
        planeset_describe(ps, have, sizeof have);
        return ts_fail(err, TS_EINPUT, "%s: no shape of domain '%s' in split '%s' (it holds: %s)", in_path, *domain, split, have);
    }
    return TS_OK;
}

static int write_outputs(const char *part, const trainloop *L, const char *cfg, ts_err *err) {
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/model.h5", part);
    int rc = arena_save(L->arena, p, 1, cfg, err);
    if (!rc) rc = trainloop_write_losses(L, part, err);
    if (!rc) {
        snprintf(p, sizeof p, "%s/loss.png", part);
        rc = plot_loss_png(p, L->history, (size_t)L->steps, "diffusion training loss", err);
    }
    return rc;
}

static int train(stage_ctx *S, const ts_dist *dist, ts_err *err) {
    char in_path[PATH_MAX + 32];
    snprintf(in_path, sizeof in_path, "%s/planes.h5", stage_in(S, "planes"));
    planeset ps;
    int rc = planeset_read(in_path, &ps, err);
    if (rc) return rc;
    train_params P;
    bind_params(&P, S);
    int C = ps.C, R = ps.R;
    long want_r = P.resolution, want_c = P.channels;
    if ((want_r && want_r != R) || (want_c && want_c != C)) {
        rc = ts_fail(err, TS_EINPUT, "%s: planes are [3, %d, %d, %d], the model is set up for [3, %ld, %ld, %ld]", in_path, C, R, R, want_c ? want_c : C,
                     want_r ? want_r : R, want_r ? want_r : R);
        planeset_free(&ps);
        return rc;
    }
    const char *domain = NULL;
    size_t *data = NULL, nd = 0;
    modelcfg mc;
    unet u;
    memset(&u, 0, sizeof u);
    int *item_class = NULL, target_class = 0;
    rc = modelcfg_from_stage(&mc, S, C, R, 0, err);
    if (!rc) rc = planes_fingerprint(in_path, mc.fingerprint, err);
    if (!rc && stage_in(S, "extra")) rc = planes_append_extra(&ps, in_path, mc.fingerprint, stage_in(S, "extra"), err);
    if (!rc && P.condition_on[0]) {
        rc = select_classes(&P, &ps, in_path, &mc, &data, &item_class, &nd, &target_class, err);
        domain = P.domain;
    } else if (!rc) rc = select_data(&P, &ps, in_path, &domain, &data, &nd, err);
    if (!rc) mc.prediction = dd_prediction_of(P.prediction);
    if (!rc && P.sigma_data != 1 && mc.prediction != DD_PRED_V)
        rc = ts_fail(err, TS_EINPUT, "param sigma_data = %g is v's data deviation: it needs prediction v, not %s", P.sigma_data, P.prediction);
    if (!rc && P.sigma_data != 1 && P.min_snr_gamma > 0)
        rc = ts_fail(err, TS_EINPUT, "param sigma_data = %g with min_snr_gamma = %g: the Min-SNR weights are v's for data of deviation 1", P.sigma_data,
                     P.min_snr_gamma);
    if (!rc) mc.sigma_data = P.sigma_data;
    if (!rc && P.self_condition) rc = modelcfg_set_self_condition(&mc, 1, err);
    if (!rc && P.sample_guidance > 0 && P.sample_guidance_t_min >= mc.T)
        rc = ts_fail(err, TS_EINPUT, "param sample_guidance_t_min = %d is not below diffusion_steps = %d: the guidance would act at no step", P.sample_guidance_t_min, mc.T);
    if (!rc && P.focus_t > mc.T)
        rc = ts_fail(err, TS_EINPUT, "param focus_t = %d is above diffusion_steps = %d: the focus must lie inside [0, T)", P.focus_t, mc.T);
    if (!rc && P.occupancy_loss > 0 && mc.prediction != DD_PRED_X0)
        rc = ts_fail(err, TS_EINPUT, "param occupancy_loss = %g needs prediction x0 (it decodes the model's x0 estimate), not %s", P.occupancy_loss,
                     P.prediction);
    occ_term occ;
    int have_occ = 0;
    if (!rc && P.occupancy_loss > 0) {
        rc = occ_term_init(&occ, in_path, &ps, data, nd, (size_t)P.occupancy_points, P.occupancy_grid, err);
        have_occ = 1;
    }
    if (!rc) snprintf(mc.domains[0], sizeof mc.domains[0], "%s", domain);
    const char *out = stage_out(S, "model");
    if (!rc && dist->size > 1 && mc.u.dropout > 0 && dist->rank == 0)
        fprintf(stderr, "trishift-train: with dropout the masks depend on the rank count: %d ranks do not repeat a 1-process run\n", dist->size);
    model_training T = {0};
    if (!rc) rc = modelcfg_training_begin(&mc, &u, P.seed, S->threads, dist, out, S->resume, &T, err);
    if (rc && !T.built) {
        if (have_occ) occ_term_free(&occ);
        free(data), free(item_class);
        planeset_free(&ps);
        return rc;
    }
    char *part = T.part, *ckpt = T.ckpt, *cfg = T.cfg;
    dd_schedule dd = {0};
    if (!rc) rc = dd_schedule_init(&dd, mc.T, err);
    if (!rc) dd.sigma_data = mc.sigma_data;
    trainloop L = {.arena = &u.arena, .nitems = nd, .stream = 0x747261696eull, .checkpoint = ckpt, .config = cfg, .stage = "train",
                   .resume = T.resumed, .checkpoint_at_end = P.samples > 0, .dist = dist};
    trainloop_from_stage(&L, S);
    int B = L.batch;
    size_t per = 3 * (size_t)C * R * R, bn = (size_t)B * per;
    train_ctx c = {.ps = &ps, .data = data, .u = &u, .dd = &dd, .per = per, .planes_per = mc.cross ? 3 : 1, .curve_batch = curve_batch_of(B), .prediction = mc.prediction,
                   .mirror = P.mirror, .min_snr_gamma = P.min_snr_gamma, .focus_t = P.focus_t, .focus_fraction = P.focus_fraction,
                   .item_class = item_class, .nclasses = mc.nclasses, .label_dropout = P.label_dropout,
                   .occ = have_occ ? &occ : NULL, .occ_weight = P.occupancy_loss, .occ_t_max = P.occupancy_t_max > 0 ? P.occupancy_t_max : mc.T,
                   .guide_weight = P.sample_guidance, .guide_t_min = P.sample_guidance_t_min};
    c.x0 = malloc(bn * sizeof(float)), c.eps = malloc(bn * sizeof(float)), c.xt = malloc(bn * sizeof(float)), c.dy = malloc(bn * sizeof(float));
    c.tt = malloc((size_t)B * sizeof(float)), c.tgt = malloc(bn * sizeof(float)), c.mirrored = malloc((size_t)B * sizeof(int));
    if (mc.nclasses) c.labels = malloc((size_t)B * sizeof(int));
    dd_selfcond sc;
    if (!rc && mc.self_condition) {
        c.sc = &sc; /* its init frees what it got on failure */
        if (dd_selfcond_init(&sc, B, per, c.planes_per) || !(c.est = malloc(bn * sizeof(float)))) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    }
    if (!rc && (!c.x0 || !c.eps || !c.xt || !c.dy || !c.tt || !c.tgt || !c.mirrored || (mc.nclasses && !c.labels))) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) rc = unet_reserve(&u, B, R, 1, err); /* sampling runs batches of at most B too */
    if (!rc) rc = trainloop_run(&L, denoise_step, &c, err);
    int writer = dist->rank == 0; /* the others only train */
    if (!rc && mc.nclasses) { /* the curve and the samples are of domain: its label, conditionally (no guidance) */
        for (int b = 0; b < B; b++) c.labels[b] = target_class;
        u.labels = c.labels;
    }
    if (!rc && writer) rc = write_outputs(part, &L, cfg, err);
    if (!rc && writer) rc = write_denoise_curve(part, &c, domain, P.seed, S->progress, &S->metrics, err);
    int ns = writer ? P.samples : 0;
    if (!rc && ns > 0) {
        char p[PATH_MAX + 32];
        snprintf(p, sizeof p, "%s/samples.h5", part);
        rc = write_samples(p, in_path, &c, domain, ns, B, P.sample_steps, P.sample_eta, P.sample_temperature, P.seed, S->progress, err);
    }
    if (!rc && writer) rc = trainloop_output_commit(out, part, ckpt, err);
    if (!rc && writer) {
        size_t np = 0;
        for (size_t i = 0; i < u.arena.np; i++) np += u.arena.p[i].n;
        trainloop_metrics(&L, &S->metrics);
        metrics_num(&S->metrics, "loss_first", L.history[0]);
        metrics_int(&S->metrics, "parameters", (long long)np);
        metrics_int(&S->metrics, "shapes", (long long)nd);
        metrics_str(&S->metrics, "domain", domain);
        printf("train: %s, %zu shapes, %ld steps, loss %.4f -> %.4f, model in %s\n", domain, nd, L.steps, L.history[0], trainloop_final_loss(&L), out);
    }
    trainloop_free(&L);
    free(c.x0), free(c.eps), free(c.xt), free(c.dy), free(c.tt), free(c.tgt), free(c.labels), free(c.mirrored), free(data), free(item_class);
    if (c.sc) dd_selfcond_free(c.sc);
    free(c.est);
    if (have_occ) occ_term_free(&occ);
    dd_schedule_free(&dd);
    unet_free(&u);
    planeset_free(&ps);
    return rc;
}

DIST_STAGE_MAIN("trishift-train", train)
