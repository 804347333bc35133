/* trishift-pointnet — the judge of translations (paper §6.2): PointNet on
 * surface points of every domain's meshes, one class per domain, trained in
 * the loop train and classify use (nn/trainloop.h). Its global feature gives
 * evaluate's FPD, its labels the success rate. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/stage.h"
#include "geom/cloudset.h"
#include "io/plot.h"
#include "nn/dist.h"
#include "nn/gemm.h"
#include "nn/judge.h"
#include "nn/ops.h"
#include "nn/trainloop.h"

typedef struct {
    const cloudset *cs;
    const size_t *data; /* training item -> shape */
    const int *label;   /* per shape */
    pointnet *p;
    int classes;
    float *x, *dl;
    int *lab;
} pn_ctx;

static int pn_step(void *vc, const size_t *items, int B, ts_rng *r, double *loss, ts_err *err) {
    pn_ctx *c = vc;
    size_t per = (size_t)c->cs->points * 3;
    for (int b = 0; b < B; b++) {
        size_t k = c->data[items[b]];
        int draw = rng_int(&r[b], 0, c->cs->draws - 1);
        memcpy(c->x + (size_t)b * per, cloudset_cloud(c->cs, k, draw), per * sizeof(float));
        c->lab[b] = c->label[k];
    }
    const float *lg = pointnet_forward(c->p, c->x, B, c->cs->points);
    if (!lg) return nn_out_of_memory(err, "PointNet's forward");
    *loss = cross_entropy_forward(lg, c->lab, B, c->classes);
    memset(c->dl, 0, (size_t)B * c->classes * sizeof *c->dl);
    cross_entropy_backward(c->dl, lg, c->lab, B, c->classes, 1.0f);
    if (pointnet_backward(c->p, c->dl)) return nn_out_of_memory(err, "PointNet's backward");
    return TS_OK;
}

static const char *cloud_domain(const void *set, size_t i) { return ((const cloudset *)set)->domain[i]; }

/* the class list: the param, or every domain in order of first appearance */
/* the stage's own params, bound once (bind_params); the training loop's come through trainloop_from_stage */
typedef struct {
    const char *domains, *split, *eval_split, *mlp, *fc;
    int points, draws, nmlp, nfc, mlp_w[3], fc_w[2];
    uint64_t seed;
} judge_params;

static void bind_params(judge_params *P, const stage_ctx *ctx) {
    P->domains = stage_str(ctx, "domains"), P->split = stage_str(ctx, "split"), P->eval_split = stage_str(ctx, "eval_split");
    P->points = (int)stage_int(ctx, "points"), P->draws = (int)stage_int(ctx, "draws");
    P->mlp = stage_str(ctx, "mlp"), P->fc = stage_str(ctx, "fc");
    P->nmlp = stage_ints(ctx, "mlp", P->mlp_w, 3), P->nfc = stage_ints(ctx, "fc", P->fc_w, 2);
    P->seed = (uint64_t)stage_int(ctx, "seed");
}

static int pick_domains(const char *domains, const cloudset *cs, judge_cfg *jc, ts_err *err) {
    jc->classes = ts_class_names(domains, cloud_domain, cs, cs->n, jc->domains, JUDGE_MAX_CLASSES);
    if (jc->classes < 0) return ts_fail(err, TS_EINPUT, "domains: more than %d (the param or the meshsets)", JUDGE_MAX_CLASSES);
    if (jc->classes < 2) return ts_fail(err, TS_EINPUT, "a judge needs two or more domains; the meshsets hold %d", jc->classes);
    return TS_OK;
}

/* held-out accuracy and confusion with the EMA weights, on each shape's evaluation cloud */
static int judge_eval(pointnet *p, const judge_cfg *jc, const cloudset *cs, const size_t *eval, size_t ne, const int *label, long *confusion,
                      ts_err *err) {
    nn_arena *a = &p->arena;
    float *keep = malloc(a->total * sizeof(float)), *clouds = malloc((ne + 1) * (size_t)cs->points * 3 * sizeof(float));
    float *probs = malloc((ne + 1) * (size_t)jc->classes * sizeof(float));
    int rc = TS_OK;
    if (!keep || !clouds || !probs) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) {
        memcpy(keep, a->params, a->total * sizeof(float));
        memcpy(a->params, a->ema, a->total * sizeof(float));
        for (size_t s = 0; s < ne; s++) memcpy(clouds + s * cs->points * 3, cloudset_cloud(cs, eval[s], 0), (size_t)cs->points * 3 * sizeof(float));
        rc = judge_run(p, jc, clouds, ne, 8, NULL, probs, err);
        memcpy(a->params, keep, a->total * sizeof(float));
        memset(confusion, 0, (size_t)jc->classes * jc->classes * sizeof *confusion);
        for (size_t s = 0; !rc && s < ne; s++) {
            int best = 0;
            for (int k = 1; k < jc->classes; k++)
                if (probs[s * jc->classes + k] > probs[s * jc->classes + best]) best = k;
            confusion[label[eval[s]] * jc->classes + best]++;
        }
    }
    free(keep), free(clouds), free(probs);
    return rc;
}

static int write_outputs(const char *part, const trainloop *L, const char *cfg, const judge_cfg *jc, const long *conf, stage_ctx *S,
                         const char *eval_split, ts_err *err) {
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/judge.h5", part);
    int rc = arena_save(L->arena, p, 1, cfg, err);
    if (!rc) rc = trainloop_write_losses(L, part, err);
    snprintf(p, sizeof p, "%s/loss.png", part);
    if (!rc) rc = plot_loss_png(p, L->history, (size_t)L->steps, "judge training loss", err);
    int K = jc->classes;
    long right = 0, total = 0;
    fs_atomic fa;
    snprintf(p, sizeof p, "%s/accuracy.tsv", part);
    if (!rc && !(rc = fs_atomic_open(&fa, p, err))) {
        fprintf(fa.f, "domain\tshapes\tcorrect\taccuracy\n");
        for (int t = 0; t < K; t++) {
            long n = 0;
            for (int q = 0; q < K; q++) n += conf[t * K + q];
            right += conf[t * K + t], total += n;
            double acc = n ? (double)conf[t * K + t] / (double)n : NAN;
            fprintf(fa.f, "%s\t%ld\t%ld\t%.4f\n", jc->domains[t], n, conf[t * K + t], acc);
            char name[96];
            snprintf(name, sizeof name, "accuracy_%s", jc->domains[t]);
            if (n) metrics_num(&S->metrics, name, acc);
        }
        fprintf(fa.f, "all\t%ld\t%ld\t%.4f\n", total, right, total ? (double)right / (double)total : NAN);
        rc = fs_atomic_commit(&fa, err);
    }
    snprintf(p, sizeof p, "%s/confusion.tsv", part);
    if (!rc && !(rc = fs_atomic_open(&fa, p, err))) {
        fprintf(fa.f, "true\\predicted");
        for (int q = 0; q < K; q++) fprintf(fa.f, "\t%s", jc->domains[q]);
        fprintf(fa.f, "\n");
        for (int t = 0; t < K; t++) {
            fprintf(fa.f, "%s", jc->domains[t]);
            for (int q = 0; q < K; q++) fprintf(fa.f, "\t%ld", conf[t * K + q]);
            fprintf(fa.f, "\n");
        }
        rc = fs_atomic_commit(&fa, err);
    }
    if (!rc) {
        double acc = total ? (double)right / (double)total : NAN;
        metrics_num(&S->metrics, "accuracy", acc);
        metrics_int(&S->metrics, "eval_shapes", total);
        metrics_str(&S->metrics, "eval_split", eval_split);
        printf("pointnet: %d domains, held-out accuracy %.3f (%ld of %ld shapes, split %s)\n", K, acc, right, total, eval_split);
    }
    return rc;
}

static int load_clouds(stage_ctx *S, const judge_params *P, cloudset *cs, ts_err *err) {
    char *const *dirs;
    size_t nd = stage_in_list(S, "meshes", &dirs);
    cloudset_opts o = {.split = "all", .points = P->points, .draws = P->draws, .threads = S->threads, .seed = P->seed, .progress = S->progress,
                       .stage = "pointnet"};
    int rc = TS_OK;
    for (size_t i = 0; i < nd && !rc; i++) rc = cloudset_add(cs, dirs[i], &o, err);
    return rc;
}

static int train_judge(stage_ctx *S, const ts_dist *dist, ts_err *err) {
    cloudset cs = {0};
    judge_cfg jc = {0};
    judge_params P;
    bind_params(&P, S);
    int rc = load_clouds(S, &P, &cs, err);
    if (!rc) rc = pick_domains(P.domains, &cs, &jc, err);
    jc.points = P.points;
    memcpy(jc.mlp, P.mlp_w, sizeof P.mlp_w), memcpy(jc.fc, P.fc_w, sizeof P.fc_w);
    if (!rc && (P.nmlp != 3 || P.nfc != 2)) rc = ts_fail(err, TS_EINPUT, "mlp needs three widths and fc two (got '%s', '%s')", P.mlp, P.fc);
    int *label = malloc((cs.n + 1) * sizeof *label);
    size_t *data = malloc((cs.n + 1) * sizeof *data), *eval = malloc((cs.n + 1) * sizeof *eval), nd = 0, ne = 0;
    if (!rc && (!label || !data || !eval)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    const char *split = P.split, *eval_split = P.eval_split;
    for (size_t i = 0; !rc && i < cs.n; i++) {
        label[i] = judge_class(&jc, cs.domain[i]);
        if (label[i] < 0) continue;
        if (!strcmp(split, "all") || !strcmp(cs.split[i], split)) data[nd++] = i;
        if (!strcmp(eval_split, "all") || !strcmp(cs.split[i], eval_split)) eval[ne++] = i;
    }
    for (int k = 0; !rc && k < jc.classes; k++) {
        int have = 0;
        for (size_t i = 0; i < nd; i++) have |= label[data[i]] == k;
        if (!have) rc = ts_fail(err, TS_EINPUT, "no shape of domain '%s' in split '%s' of the meshsets", jc.domains[k], split);
    }
    if (!rc && !ne) {
        fprintf(stderr, "trishift-pointnet: no shape in split '%s': the accuracy is measured on the training split\n", eval_split);
        eval_split = split;
        memcpy(eval, data, nd * sizeof *eval), ne = nd;
    }
    pointnet p;
    memset(&p, 0, sizeof p);
    if (!rc) rc = pointnet_build(&p, jc.mlp, jc.fc, jc.classes, P.seed, err);
    nn_set_threads(S->threads);
    const char *out = stage_out(S, "judge");
    char part[PATH_MAX], ckpt[PATH_MAX + 32], cfg[2048];
    int resumed = 0;
    judge_cfg_yaml(&jc, cfg, sizeof cfg);
    if (!rc) rc = trainloop_output_begin_ranks(dist, out, S->resume, part, sizeof part, ckpt, sizeof ckpt, &resumed, err);
    trainloop L = {.arena = &p.arena, .nitems = nd, .stream = 0x706e6574ull, .checkpoint = ckpt, .config = cfg, .stage = "pointnet", .resume = resumed,
                   .dist = dist};
    trainloop_from_stage(&L, S);
    int B = L.batch;
    pn_ctx c = {.cs = &cs, .data = data, .label = label, .p = &p, .classes = jc.classes};
    c.x = malloc((size_t)B * cs.points * 3 * sizeof(float)), c.dl = malloc((size_t)B * jc.classes * sizeof(float)), c.lab = malloc((size_t)B * sizeof(int));
    if (!rc && (!c.x || !c.dl || !c.lab)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) rc = trainloop_run(&L, pn_step, &c, err);
    int writer = dist->rank == 0; /* the others only train */
    long conf[JUDGE_MAX_CLASSES * JUDGE_MAX_CLASSES];
    if (!rc && writer) rc = judge_eval(&p, &jc, &cs, eval, ne, label, conf, err);
    if (!rc && writer) rc = write_outputs(part, &L, cfg, &jc, conf, S, eval_split, err);
    if (!rc && writer) rc = trainloop_output_commit(out, part, ckpt, err);
    if (!rc && writer) {
        trainloop_metrics(&L, &S->metrics);
        metrics_int(&S->metrics, "shapes", (long long)nd);
    }
    trainloop_free(&L);
    free(c.x), free(c.dl), free(c.lab), free(label), free(data), free(eval);
    pointnet_free(&p);
    cloudset_free(&cs);
    return rc;
}

DIST_STAGE_MAIN("trishift-pointnet", train_judge)
