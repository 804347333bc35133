/* trishift-classify — the time-dependent domain classifier that guides
 * translation (paper §4.3): an EncoderUNet on noisy planes x_t of two or
 * more domains, t uniform in [0, t_max], cross-entropy, AdamW and EMA in the
 * training loop train uses (nn/trainloop.h). Held-out accuracy per t bucket
 * with the EMA weights. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "core/stage.h"
#include "diffusion/schedule.h"
#include "io/plot.h"
#include "nn/dist.h"
#include "nn/gemm.h"
#include "nn/modelcfg.h"
#include "nn/ops.h"
#include "nn/planeset.h"
#include "nn/trainloop.h"
#include "nn/triplane.h"
#include "nn/unet.h"

enum { NBUCKETS = 5 };
static const int BUCKET_LO[NBUCKETS] = {0, 100, 250, 500, 750}, BUCKET_HI[NBUCKETS] = {100, 250, 500, 750, INT_MAX};

typedef struct {
    const planeset *ps;
    const size_t *data;  /* training item -> shape */
    const int *label;    /* per shape of ps: its class, -1 if not used */
    unet *u;
    const dd_schedule *dd;
    int t_max, classes, planes_per, mirror;
    size_t per;
    float *xt, *eps, *dl, *tt, *x0;
    int *lab;
} cls_ctx;

static int cls_step(void *vc, const size_t *items, int B, ts_rng *r, double *loss, ts_err *err) {
    cls_ctx *c = vc;
    size_t per = c->per;
    for (int b = 0; b < B; b++) {
        size_t k = c->data[items[b]];
        int t = rng_int(&r[b], 0, c->t_max);
        c->tt[b] = (float)t;
        c->lab[b] = c->label[k];
        for (size_t i = 0; i < per; i++) c->eps[(size_t)b * per + i] = (float)rng_normal(&r[b]);
        const float *x0 = c->ps->planes + k * per;
        if (c->mirror && (rng_u64(&r[b]) & 1)) { /* a left-right mirrored shape keeps its domain */
            triplane_mirror_x(c->x0, x0, c->ps->C, c->ps->R);
            x0 = c->x0;
        }
        dd_q_sample(c->dd, t, x0, c->eps + (size_t)b * per, c->xt + (size_t)b * per, per);
    }
    t4 in = {c->xt, B * c->planes_per, c->u->cfg.in_channels, c->ps->R, c->ps->R};
    t4 lg = unet_forward(c->u, in, c->tt, c->u->cfg.dropout > 0 ? &r[B] : NULL);
    if (!lg.d) return nn_out_of_memory(err, "the classifier's forward");
    *loss = cross_entropy_forward(lg.d, c->lab, B, c->classes);
    memset(c->dl, 0, (size_t)B * c->classes * sizeof *c->dl);
    cross_entropy_backward(c->dl, lg.d, c->lab, B, c->classes, 1.0f);
    t4 dy = lg;
    dy.d = c->dl;
    if (!unet_backward(c->u, dy).d) return nn_out_of_memory(err, "the classifier's backward");
    return TS_OK;
}

static const char *plane_domain(const void *set, size_t i) { return ((const planeset *)set)->domains[i]; }

/* the class list: the param, or every domain in order of first appearance */
/* the stage's own params, bound once (bind_params); the model's and the
 * training loop's come through modelcfg_from_stage and trainloop_from_stage */
typedef struct {
    const char *domains, *split, *eval_split; /* domains "": every domain of the planes */
    int t_max, mirror, eval_draws;            /* t_max < 0: T - 1 */
    double weight_decay;
    uint64_t seed;
} cls_params;

static void bind_params(cls_params *P, const stage_ctx *ctx) {
    P->domains = stage_str(ctx, "domains"), P->split = stage_str(ctx, "split"), P->eval_split = stage_str(ctx, "eval_split");
    P->t_max = (int)stage_int(ctx, "t_max"), P->mirror = stage_bool(ctx, "mirror"), P->eval_draws = (int)stage_int(ctx, "eval_draws");
    P->weight_decay = stage_float(ctx, "weight_decay");
    P->seed = (uint64_t)stage_int(ctx, "seed");
}

static int pick_domains(const char *domains, const planeset *ps, const char *path, modelcfg *mc, ts_err *err) {
    mc->ndomains = ts_class_names(domains, plane_domain, ps, ps->N, mc->domains, MODELCFG_MAX_DOMAINS);
    if (mc->ndomains < 0) return ts_fail(err, TS_EINPUT, "domains: more than %d", MODELCFG_MAX_DOMAINS);
    if (mc->ndomains < 2) {
        char have[512] = "";
        size_t k = 0;
        for (size_t i = 0; i < ps->N && k < sizeof have - 70; i++)
            if (!strstr(have, ps->domains[i])) k += (size_t)snprintf(have + k, sizeof have - k, "%s%s", k ? ", " : "", ps->domains[i]);
        return ts_fail(err, TS_EINPUT, "%s: a classifier needs two or more domains; the planes hold: %s", path, have[0] ? have : "none");
    }
    return TS_OK;
}

/* shapes of a split with a class; labels per shape */
static size_t select_split(const planeset *ps, const modelcfg *mc, const char *split, int *label, size_t *out) {
    size_t n = 0;
    for (size_t i = 0; i < ps->N; i++) {
        label[i] = -1;
        for (int k = 0; k < mc->ndomains; k++)
            if (!strcmp(ps->domains[i], mc->domains[k])) label[i] = k;
        if (label[i] >= 0 && (!strcmp(split, "all") || !strcmp(ps->splits[i], split))) out[n++] = i;
    }
    return n;
}

/* held-out accuracy per bucket with the EMA weights: eval_draws (t, noise) per shape, seeded per shape */
static int evaluate(cls_ctx *c, const size_t *eval, size_t ne, int draws, uint64_t seed, double acc[NBUCKETS], long cnt[NBUCKETS], ts_err *err) {
    nn_arena *a = &c->u->arena;
    float *keep = malloc(a->total * sizeof(float)), *x = malloc(c->per * sizeof(float)), *eps = malloc(c->per * sizeof(float));
    if (!keep || !x || !eps) { free(keep), free(x), free(eps); return ts_fail(err, TS_EINTERNAL, "out of memory"); }
    memcpy(keep, a->params, a->total * sizeof(float));
    memcpy(a->params, a->ema, a->total * sizeof(float));
    for (int b = 0; b < NBUCKETS; b++) {
        long right = 0;
        cnt[b] = 0;
        int hi = BUCKET_HI[b] - 1 < c->t_max ? BUCKET_HI[b] - 1 : c->t_max;
        if (BUCKET_LO[b] > hi) { acc[b] = NAN; continue; }
        for (size_t s = 0; s < ne; s++) {
            ts_kill_point("classify.eval"); /* the resume test: killed while measuring */
            if (stage_interrupted()) { /* the trained weights are in the checkpoint; a rerun evaluates again */
                memcpy(a->params, keep, a->total * sizeof(float));
                free(keep), free(x), free(eps);
                return ts_fail(err, TS_EINTR, "interrupted while measuring the held-out accuracy; run again with --resume");
            }
            ts_rng r;
            rng_stream(&r, seed, 0x6576616cull * 131 + eval[s] * 8 + (uint64_t)b);
            for (int d = 0; d < draws; d++) {
                int t = rng_int(&r, BUCKET_LO[b], hi);
                for (size_t i = 0; i < c->per; i++) eps[i] = (float)rng_normal(&r);
                dd_q_sample(c->dd, t, c->ps->planes + eval[s] * c->per, eps, x, c->per);
                float tt = (float)t;
                t4 in = {x, c->planes_per, c->u->cfg.in_channels, c->ps->R, c->ps->R};
                t4 lg = unet_forward(c->u, in, &tt, NULL);
                if (!lg.d) {
                    memcpy(a->params, keep, a->total * sizeof(float));
                    free(keep), free(x), free(eps);
                    return nn_out_of_memory(err, "the classifier's held-out evaluation");
                }
                int best = 0;
                for (int k = 1; k < c->classes; k++)
                    if (lg.d[k] > lg.d[best]) best = k;
                right += best == c->label[eval[s]];
                cnt[b]++;
            }
        }
        acc[b] = cnt[b] ? (double)right / (double)cnt[b] : NAN;
    }
    memcpy(a->params, keep, a->total * sizeof(float));
    free(keep), free(x), free(eps);
    return TS_OK;
}

static int write_outputs(const char *part, const trainloop *L, const char *cfg, const double acc[NBUCKETS], const long cnt[NBUCKETS], size_t ne,
                         int t_max, ts_err *err) {
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/classifier.h5", part);
    int rc = arena_save(L->arena, p, 1, cfg, err);
    fs_atomic fa;
    if (!rc) rc = trainloop_write_losses(L, part, err);
    snprintf(p, sizeof p, "%s/loss.png", part);
    if (!rc) rc = plot_loss_png(p, L->history, (size_t)L->steps, "classifier training loss", err);
    snprintf(p, sizeof p, "%s/accuracy.tsv", part);
    double xs[NBUCKETS], ys[NBUCKETS];
    size_t np = 0;
    if (!rc && !(rc = fs_atomic_open(&fa, p, err))) {
        fprintf(fa.f, "bucket\tt_lo\tt_hi\tshapes\tdraws\taccuracy\n");
        for (int b = 0; b < NBUCKETS; b++) {
            if (!cnt[b]) continue;
            int hi = BUCKET_HI[b] - 1 < t_max ? BUCKET_HI[b] - 1 : t_max;
            fprintf(fa.f, "%d\t%d\t%d\t%zu\t%ld\t%.4f\n", b, BUCKET_LO[b], hi, ne, cnt[b], acc[b]);
            xs[np] = 0.5 * (BUCKET_LO[b] + hi), ys[np++] = acc[b];
        }
        rc = fs_atomic_commit(&fa, err);
    }
    snprintf(p, sizeof p, "%s/accuracy.png", part);
    plot_series ser = {.x = xs, .y = ys, .n = np, .label = "EMA weights", .rgb = {0.1f, 0.3f, 0.7f}, .width = 2, .markers = 1};
    plot_spec sp = plot_spec_default("classifier: held-out accuracy per timestep bucket", "diffusion timestep t (bucket centre)", "held-out accuracy");
    sp.xmin = 0, sp.xmax = t_max + 1, sp.ymin = 0, sp.ymax = 1;
    if (!rc) rc = plot_png(p, &sp, &ser, 1, err);
    return rc;
}

/* the training shapes and their labels, and the held-out shapes (the
 * training ones, said so, when the eval split has none) among the first
 * n_held, the planes input's own; every class must have a training shape */
static int select_data(const char *split, const planeset *ps, size_t n_held, const char *in_path, const modelcfg *mc, int *label, size_t *data,
                       size_t *nd, size_t *eval, size_t *ne, const char **eval_split, ts_err *err) {
    *nd = select_split(ps, mc, split, label, data);
    *ne = select_split(ps, mc, *eval_split, label, eval);
    while (*ne && eval[*ne - 1] >= n_held) --*ne; /* the extra shapes only train */
    int have[MODELCFG_MAX_DOMAINS] = {0};
    for (size_t i = 0; i < *nd; i++) have[label[data[i]]]++;
    for (int k = 0; k < mc->ndomains; k++)
        if (!have[k]) {
            char holds[1024];
            planeset_describe(ps, holds, sizeof holds);
            return ts_fail(err, TS_EINPUT, "%s: no shape of domain '%s' in split '%s' (it holds: %s)", in_path, mc->domains[k], split, holds);
        }
    if (!*ne) {
        fprintf(stderr, "trishift-classify: no shape in split '%s': the accuracy is measured on the training split\n", *eval_split);
        *eval_split = split;
        memcpy(eval, data, *nd * sizeof *eval), *ne = *nd;
    }
    return TS_OK;
}

/* the summary line and the metrics: losses and the accuracy per t bucket */
static void report(stage_ctx *S, const trainloop *L, int classes, size_t nd, size_t ne, const char *eval_split, const double acc[NBUCKETS],
                   const long cnt[NBUCKETS]) {
    const char *names[NBUCKETS] = {"accuracy_t_lt_100", "accuracy_t_100_250", "accuracy_t_250_500", "accuracy_t_500_750", "accuracy_t_ge_750"};
    printf("classify: %d domains, %zu training shapes, %ld steps, loss %.4f -> %.4f; held-out accuracy (%s, %zu shapes):", classes, nd, L->steps,
           L->history[0], trainloop_final_loss(L), eval_split, ne);
    for (int b = 0; b < NBUCKETS; b++)
        if (cnt[b]) {
            metrics_num(&S->metrics, names[b], acc[b]);
            printf(" t %d..: %.3f", BUCKET_LO[b], acc[b]);
        }
    printf("\n");
    trainloop_metrics(L, &S->metrics);
    metrics_int(&S->metrics, "shapes", (long long)nd);
    metrics_int(&S->metrics, "eval_shapes", (long long)ne);
    metrics_str(&S->metrics, "eval_split", eval_split);
}

static int train_classifier(stage_ctx *S, const ts_dist *dist, ts_err *err) {
    char in_path[PATH_MAX + 32];
    snprintf(in_path, sizeof in_path, "%s/planes.h5", stage_in(S, "planes"));
    planeset ps;
    int rc = planeset_read(in_path, &ps, err);
    if (rc) return rc;
    cls_params P;
    bind_params(&P, S);
    modelcfg mc;
    memset(&mc, 0, sizeof mc);
    rc = pick_domains(P.domains, &ps, in_path, &mc, err);
    int nd_keep = mc.ndomains;
    char keep_domains[MODELCFG_MAX_DOMAINS][64];
    memcpy(keep_domains, mc.domains, sizeof keep_domains);
    if (!rc) rc = modelcfg_from_stage(&mc, S, ps.C, ps.R, nd_keep, err);
    memcpy(mc.domains, keep_domains, sizeof keep_domains);
    if (!rc) rc = planes_fingerprint(in_path, mc.fingerprint, err);
    size_t n_held = ps.N;
    if (!rc && stage_in(S, "extra")) rc = planes_append_extra(&ps, in_path, mc.fingerprint, stage_in(S, "extra"), err);
    int *label = malloc((ps.N + 1) * sizeof *label);
    size_t *data = malloc((ps.N + 1) * sizeof *data), *eval = malloc((ps.N + 1) * sizeof *eval), nd = 0, ne = 0;
    if (!rc && (!label || !data || !eval)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    const char *eval_split = P.eval_split;
    if (!rc) rc = select_data(P.split, &ps, n_held, in_path, &mc, label, data, &nd, eval, &ne, &eval_split, err);
    int t_max = P.t_max;
    if (!rc && t_max < 0) t_max = mc.T - 1;
    if (!rc && t_max >= mc.T) rc = ts_fail(err, TS_EINPUT, "t_max %d: at most diffusion_steps - 1 = %d", t_max, mc.T - 1);
    unet u;
    memset(&u, 0, sizeof u);
    const char *out = stage_out(S, "classifier");
    model_training T = {0};
    if (!rc) rc = modelcfg_training_begin(&mc, &u, P.seed, S->threads, dist, out, S->resume, &T, err);
    if (rc && !T.built) { free(label), free(data), free(eval); planeset_free(&ps); return rc; }
    char *part = T.part, *ckpt = T.ckpt, *cfg = T.cfg;
    dd_schedule dd = {0};
    if (!rc) rc = dd_schedule_init(&dd, mc.T, err);
    /* checkpointed after the last step too: an interrupt while measuring keeps the training */
    trainloop L = {.arena = &u.arena, .nitems = nd, .stream = 0x636c617373ull, .checkpoint = ckpt, .config = cfg, .stage = "classify",
                   .resume = T.resumed, .checkpoint_at_end = 1, .dist = dist};
    trainloop_from_stage(&L, S);
    L.adam.decoupled = 1, L.adam.weight_decay = (float)P.weight_decay; /* AdamW */
    int B = L.batch;
    size_t per = 3 * (size_t)ps.C * ps.R * ps.R;
    cls_ctx c = {.ps = &ps, .data = data, .label = label, .u = &u, .dd = &dd, .t_max = t_max, .classes = mc.ndomains,
                 .planes_per = mc.cross ? 3 : 1, .per = per, .mirror = P.mirror};
    c.x0 = malloc(per * sizeof(float));
    c.xt = malloc((size_t)B * per * sizeof(float)), c.eps = malloc((size_t)B * per * sizeof(float));
    c.dl = malloc((size_t)B * mc.ndomains * sizeof(float)), c.tt = malloc((size_t)B * sizeof(float)), c.lab = malloc((size_t)B * sizeof(int));
    if (!rc && (!c.xt || !c.eps || !c.dl || !c.tt || !c.lab || !c.x0)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) rc = unet_reserve(&u, B, ps.R, 1, err); /* the held-out evaluation runs one shape at a time */
    if (!rc) rc = trainloop_run(&L, cls_step, &c, err);
    int writer = dist->rank == 0; /* the others only train */
    double acc[NBUCKETS];
    long cnt[NBUCKETS];
    if (!rc && writer) rc = evaluate(&c, eval, ne, P.eval_draws, P.seed, acc, cnt, err);
    if (!rc && writer) rc = write_outputs(part, &L, cfg, acc, cnt, ne, t_max, err);
    if (!rc && writer) rc = trainloop_output_commit(out, part, ckpt, err);
    if (!rc && writer) report(S, &L, mc.ndomains, nd, ne, eval_split, acc, cnt);
    trainloop_free(&L);
    free(c.xt), free(c.eps), free(c.dl), free(c.tt), free(c.lab), free(c.x0), free(label), free(data), free(eval);
    dd_schedule_free(&dd);
    unet_free(&u);
    planeset_free(&ps);
    return rc;
}

DIST_STAGE_MAIN("trishift-classify", train_classifier)
