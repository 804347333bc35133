/* trishift-evaluate — one method's (or baseline's) row of the paper's
 * tables: per-shape distances, set metrics against the target domain, the
 * judge's FPD and success rate, each mean with a bootstrap interval. The
 * formulas are in the README ("evaluate"). */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/parallel.h"
#include "core/stage.h"
#include "eval/bootstrap.h"
#include "eval/frechet.h"
#include "eval/setmetrics.h"
#include "geom/chamfer.h"
#include "geom/cloudset.h"
#include "geom/meshset.h"
#include "nn/gemm.h"
#include "nn/judge.h"
#include "nn/ops.h"

/* the params, bound once (bind_params) */
typedef struct {
    const char *method, *baseline, *target_domain, *source_domain, *source_split, *sweep;
    int points, bootstrap, generation;
    double sweep_value, level;
    uint64_t seed;
} eval_params;

static void bind_params(eval_params *P, const stage_ctx *ctx) {
    P->baseline = stage_str(ctx, "baseline");
    P->method = stage_str(ctx, "method")[0] ? stage_str(ctx, "method") : strcmp(P->baseline, "none") ? P->baseline : "outputs";
    P->target_domain = stage_str(ctx, "target_domain"), P->source_domain = stage_str(ctx, "source_domain");
    P->source_split = stage_str(ctx, "source_split");
    P->generation = !strcmp(stage_str(ctx, "mode"), "generation");
    P->sweep = stage_str(ctx, "sweep"), P->sweep_value = stage_float(ctx, "sweep_value");
    P->points = (int)stage_int(ctx, "points"), P->bootstrap = (int)stage_int(ctx, "bootstrap"), P->level = stage_float(ctx, "level");
    P->seed = (uint64_t)stage_int(ctx, "seed");
}

typedef struct {
    const eval_params *P;
    cloudset src, out, train, test, cp;
    const char *method, *baseline, *target_domain, *source_domain;
    size_t n;            /* scored shapes */
    size_t *src_of;      /* shape -> index in src */
    const float **oc;    /* shape -> its output cloud */
    char (*out_id)[128]; /* shape -> the output's id (or the retrieved shape's) */
    long *cp_of;         /* shape -> counterpart index or -1 */
    size_t missing;      /* sources without an output */
    double *out_vol, *out_whole, *src_vol; /* shape -> the output's volume and largest component's share, its source's volume */
    size_t *out_comp;    /* shape -> the output's components */
    int generation;      /* mode generation: the outputs are samples, scored against the target set alone */
    double train_vol;    /* the target training shapes' mean volume */
    char target_buf[64], source_buf[64];
} eval_set;

typedef struct {
    double cd_input, cd_two, mmd_cd, paired, p_target, vol_ratio;
    size_t nearest;
    int judged, whole, valid;
} shape_row;

/* A valid translation: judged target, whole (its largest part holds this share of the volume) and of about its source's volume. */
#define WHOLE_SHARE 0.9
#define VOLUME_RATIO_MIN 0.5
#define VOLUME_RATIO_MAX 2.0

/* A translation goes somewhere else: the sources' domain (the param, or the one every scored source has) must not be the target's. */
static int check_domains(const stage_ctx *S, eval_set *e, ts_err *err) {
    const char *sd = e->source_domain;
    if (!sd[0] && e->src.n) {
        sd = e->src.domain[0];
        for (size_t i = 1; i < e->src.n; i++)
            if (strcmp(e->src.domain[i], sd)) { sd = ""; break; }
        snprintf(e->source_buf, sizeof e->source_buf, "%s", sd);
    }
    if (sd[0] && !strcmp(sd, e->target_domain))
        return ts_fail(err, TS_EINPUT, "param target_domain: '%s' is also the source domain%s: a translation scores against another domain", e->target_domain,
                       e->source_domain[0] ? "" : " (every scored source has it)");
    (void)S;
    return TS_OK;
}

static int load_clouds(stage_ctx *S, eval_set *e, ts_err *err) {
    cloudset_opts o = {.points = e->P->points, .draws = 1, .threads = S->threads, .seed = e->P->seed, .progress = S->progress, .stage = "evaluate"};
    cloudset_opts os = o;
    os.split = e->P->source_split;
    os.domain = e->source_domain[0] ? e->source_domain : NULL;
    int rc = e->generation ? TS_OK : cloudset_add(&e->src, stage_in(S, "sources"), &os, err);
    if (!rc && !e->generation && !e->src.n)
        rc = ts_fail(err, TS_EINPUT, "%s: no source shape in split '%s'%s%s", stage_in(S, "sources"), os.split, os.domain ? " of domain " : "",
                     os.domain ? os.domain : "");
    cloudset_opts ot = o;
    ot.split = "train";
    if (!rc && !e->target_domain[0]) { /* the domain of the target's first training row, from its index alone */
        meshset ms;
        rc = meshset_open(&ms, stage_in(S, "target"), err);
        for (size_t i = 0; !rc && i < meshset_count(&ms) && !e->target_buf[0]; i++)
            if (!strcmp(meshset_split(&ms, i), "train")) snprintf(e->target_buf, sizeof e->target_buf, "%s", meshset_domain(&ms, i));
        if (!rc) meshset_close(&ms);
        e->target_domain = e->target_buf;
    }
    if (!rc && !e->generation) rc = check_domains(S, e, err);
    ot.domain = e->target_domain;
    if (!rc) rc = cloudset_add(&e->train, stage_in(S, "target"), &ot, err);
    if (!rc && e->train.n < 1)
        rc = ts_fail(err, TS_EINPUT, "%s: no training shape of the target domain '%s'", stage_in(S, "target"), e->target_domain[0] ? e->target_domain : "?");
    ot.split = "test";
    if (!rc) rc = cloudset_add(&e->test, stage_in(S, "target"), &ot, err);
    if (!rc && stage_in(S, "outputs") && !strcmp(e->baseline, "none")) {
        cloudset_opts oo = o;
        oo.split = "all";
        rc = cloudset_add(&e->out, stage_in(S, "outputs"), &oo, err);
    }
    if (!rc && stage_in(S, "counterparts")) {
        cloudset_opts oc = o;
        oc.split = "all";
        rc = cloudset_add(&e->cp, stage_in(S, "counterparts"), &oc, err);
    }
    return rc;
}

/* mode generation: every output is a sample of its own, its volume against the training shapes' mean.
 * Baseline training: the target's training shapes are the samples, what a model that gives back its
 * training set scores (against the test shapes; against the training shapes trivially MMD 0, COV 1, 1-NNA 0). */
static int take_samples(stage_ctx *S, eval_set *e, ts_err *err) {
    const cloudset *from = strcmp(e->baseline, "training") ? &e->out : &e->train;
    size_t n = from->n;
    if (from == &e->out && (!stage_in(S, "outputs") || !n))
        return ts_fail(err, TS_EINPUT, "mode generation: no samples to score (--in outputs=... with one mesh or more, or baseline training)");
    e->src_of = calloc(n + 1, sizeof *e->src_of), e->oc = calloc(n + 1, sizeof *e->oc), e->out_id = calloc(n + 1, sizeof *e->out_id);
    e->cp_of = calloc(n + 1, sizeof *e->cp_of), e->out_vol = calloc(n + 1, sizeof *e->out_vol), e->out_whole = calloc(n + 1, sizeof *e->out_whole);
    e->src_vol = calloc(n + 1, sizeof *e->src_vol), e->out_comp = calloc(n + 1, sizeof *e->out_comp);
    if (!e->src_of || !e->oc || !e->out_id || !e->cp_of || !e->out_vol || !e->out_whole || !e->src_vol || !e->out_comp)
        return ts_fail(err, TS_EINTERNAL, "out of memory");
    double tv = 0;
    for (size_t j = 0; j < e->train.n; j++) tv += e->train.volume[j];
    e->train_vol = tv / (double)e->train.n;
    for (size_t k = 0; k < n; k++) {
        e->oc[k] = cloudset_cloud(from, k, 0);
        snprintf(e->out_id[k], sizeof e->out_id[k], "%s", from->id[k]);
        e->cp_of[k] = -1;
        e->out_vol[k] = from->volume[k], e->out_whole[k] = from->largest_share[k], e->out_comp[k] = from->components[k];
        e->src_vol[k] = e->train_vol;
    }
    e->n = n;
    return TS_OK;
}

/* which output belongs to which source: the output row's source column, else its id */
static int pair_outputs(stage_ctx *S, eval_set *e, ts_err *err) {
    if (e->generation) return take_samples(S, e, err);
    size_t ns = e->src.n;
    e->src_of = calloc(ns + 1, sizeof *e->src_of);
    e->oc = calloc(ns + 1, sizeof *e->oc);
    e->out_id = calloc(ns + 1, sizeof *e->out_id);
    e->cp_of = calloc(ns + 1, sizeof *e->cp_of);
    e->out_vol = calloc(ns + 1, sizeof *e->out_vol), e->out_whole = calloc(ns + 1, sizeof *e->out_whole);
    e->src_vol = calloc(ns + 1, sizeof *e->src_vol), e->out_comp = calloc(ns + 1, sizeof *e->out_comp);
    if (!e->src_of || !e->oc || !e->out_id || !e->cp_of || !e->out_vol || !e->out_whole || !e->src_vol || !e->out_comp)
        return ts_fail(err, TS_EINTERNAL, "out of memory");
    size_t *nearest = NULL;
    if (!strcmp(e->baseline, "retrieval")) { /* each source's nearest target training shape */
        const float **q = malloc(ns * sizeof *q), **r = malloc(e->train.n * sizeof *r);
        nearest = malloc(ns * sizeof *nearest);
        double mmd;
        int rc = (!q || !r || !nearest) ? ts_fail(err, TS_EINTERNAL, "out of memory") : TS_OK;
        for (size_t i = 0; !rc && i < ns; i++) q[i] = cloudset_cloud(&e->src, i, 0);
        for (size_t j = 0; !rc && j < e->train.n; j++) r[j] = cloudset_cloud(&e->train, j, 0);
        if (!rc) rc = mmd_chamfer(q, ns, r, e->train.n, (size_t)e->train.points, &mmd, nearest, err);
        free(q), free(r);
        if (rc) { free(nearest); return rc; }
    } else if (strcmp(e->baseline, "identity") && !stage_in(S, "outputs")) {
        return ts_fail(err, TS_EINPUT, "no outputs input: give the translated meshes (--in outputs=...) or a baseline (identity, retrieval)");
    }
    for (size_t i = 0; i < ns; i++) {
        const char *id = e->src.id[i];
        const float *cloud = NULL;
        const char *oid = NULL;
        const cloudset *from = NULL; /* the output's set and row: its volume and parts */
        size_t row = 0;
        if (!strcmp(e->baseline, "identity")) from = &e->src, row = i;
        else if (nearest) from = &e->train, row = nearest[i];
        else /* the row naming this source first, then one with its id */
            for (int by_id = 0; by_id < 2 && !from; by_id++)
                for (size_t k = 0; k < e->out.n && !from; k++)
                    if (!strcmp(by_id ? e->out.id[k] : e->out.source[k], id)) from = &e->out, row = k;
        if (!from) { e->missing++; continue; }
        cloud = cloudset_cloud(from, row, 0), oid = from->id[row];
        size_t d = e->n++;
        e->out_vol[d] = from->volume[row], e->out_whole[d] = from->largest_share[row], e->out_comp[d] = from->components[row];
        e->src_vol[d] = e->src.volume[i];
        e->src_of[d] = i;
        e->oc[d] = cloud;
        snprintf(e->out_id[d], sizeof e->out_id[d], "%s", oid);
        e->cp_of[d] = strcmp(e->src.counterpart[i], "-") ? cloudset_find(&e->cp, e->src.counterpart[i]) : -1;
    }
    free(nearest);
    if (!e->n) return ts_fail(err, TS_EINPUT, "%s: none of its meshes is the translation of a source shape (%zu sources of split '%s')", stage_in(S, "outputs"),
                              ns, e->P->source_split);
    return TS_OK;
}

/* ---------------------------------------------------------------- distances */

typedef struct {
    const float *const *a, *const *b;
    size_t na, nb, npts;
    double *D;      /* [na][nb] two-sided Chamfer */
    int symmetric;  /* a == b: fill the upper half and mirror */
} pair_ctx;

static void pair_range(void *vc, size_t lo, size_t hi, int thread) {
    (void)thread;
    pair_ctx *c = vc;
    for (size_t i = lo; i < hi; i++)
        for (size_t j = c->symmetric ? i : 0; j < c->nb; j++) {
            double d = (c->symmetric && i == j) ? 0
                                                : chamfer_one_sided_brute(c->a[i], c->npts, c->b[j], c->npts) +
                                                      chamfer_one_sided_brute(c->b[j], c->npts, c->a[i], c->npts);
            c->D[i * c->nb + j] = d;
            if (c->symmetric) c->D[j * c->nb + i] = d;
        }
}

static double *pair_matrix(const float *const *a, size_t na, const float *const *b, size_t nb, size_t npts, int symmetric, int threads, ts_err *err) {
    double *D = ts_malloc((na * nb + 1) * sizeof *D, err);
    if (!D) return NULL;
    pair_ctx c = {.a = a, .b = b, .na = na, .nb = nb, .npts = npts, .D = D, .symmetric = symmetric};
    ts_parallel_for(na, threads, pair_range, &c);
    return D;
}

typedef struct {
    eval_set *e;
    shape_row *rows;
} row_ctx;

static void row_range(void *vc, size_t lo, size_t hi, int thread) {
    (void)thread;
    row_ctx *c = vc;
    eval_set *e = c->e;
    size_t np = (size_t)e->train.points;
    for (size_t s = lo; s < hi; s++) {
        shape_row *r = &c->rows[s];
        r->vol_ratio = e->src_vol[s] > 0 ? e->out_vol[s] / e->src_vol[s] : NAN;
        r->whole = e->out_whole[s] >= WHOLE_SHARE;
        r->paired = r->cd_input = r->cd_two = NAN;
        if (e->generation) continue;
        const float *in = cloudset_cloud(&e->src, e->src_of[s], 0), *out = e->oc[s];
        r->cd_input = chamfer_one_sided_brute(in, np, out, np);
        r->cd_two = r->cd_input + chamfer_one_sided_brute(out, np, in, np);
        r->paired = NAN;
        if (e->cp_of[s] >= 0) {
            const float *cp = cloudset_cloud(&e->cp, (size_t)e->cp_of[s], 0);
            r->paired = chamfer_one_sided_brute(out, np, cp, np) + chamfer_one_sided_brute(cp, np, out, np);
        }
    }
}

/* ---------------------------------------------------------------- summary */

typedef struct {
    FILE *f;
    ts_metrics *m;
    int resamples;
    double level;
    uint64_t seed;
} summary_out;

static int put_mean(summary_out *so, const char *name, const double *v, size_t n, const char *note, ts_err *err) {
    ci_mean ci;
    int rc = bootstrap_mean(v, n, so->resamples, so->level, so->seed ^ hash64_str(name), &ci, err);
    if (rc) return ts_wrap(err, "%s", name);
    fprintf(so->f, "%s\t%.6g\t%.6g\t%.6g\t%zu\t%s\n", name, ci.mean, ci.lo, ci.hi, n, note ? note : "");
    char k[96];
    metrics_num(so->m, name, ci.mean);
    snprintf(k, sizeof k, "%s_lo", name), metrics_num(so->m, k, ci.lo);
    snprintf(k, sizeof k, "%s_hi", name), metrics_num(so->m, k, ci.hi);
    snprintf(k, sizeof k, "%s_n", name), metrics_int(so->m, k, (long long)n);
    return TS_OK;
}

static void put_value(summary_out *so, const char *name, double v, size_t n, const char *note) {
    fprintf(so->f, "%s\t%.6g\t\t\t%zu\t%s\n", name, v, n, note ? note : "");
    char k[96];
    metrics_num(so->m, name, v);
    snprintf(k, sizeof k, "%s_n", name), metrics_int(so->m, k, (long long)n);
}

/* the judge's features and probabilities for outputs and the target training shapes */
static int judge_scores(const char *path, eval_set *e, shape_row *rows, double *fpd, char *fpd_note, size_t note_cap, size_t *nsucc, double *succ,
                        ts_err *err) {
    pointnet p;
    judge_cfg jc;
    int rc = judge_load(path, &p, &jc, err);
    int tc = rc ? -1 : judge_class(&jc, e->target_domain);
    if (!rc && tc < 0) rc = ts_fail(err, TS_EINPUT, "%s: the judge does not know the target domain '%s'", path, e->target_domain);
    if (!rc && jc.points != e->train.points)
        fprintf(stderr, "trishift-evaluate: the judge was trained on %d points per cloud; scoring with %d\n", jc.points, e->train.points);
    size_t per = (size_t)e->train.points * 3, d = (size_t)jc.mlp[2];
    float *clouds = malloc((e->n + e->train.n + 1) * per * sizeof *clouds), *feats = malloc((e->n + e->train.n + 1) * d * sizeof *feats);
    float *probs = malloc((e->n + e->train.n + 1) * (size_t)jc.classes * sizeof *probs);
    if (!rc && (!clouds || !feats || !probs)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) {
        for (size_t s = 0; s < e->n; s++) memcpy(clouds + s * per, e->oc[s], per * sizeof *clouds);
        for (size_t t = 0; t < e->train.n; t++) memcpy(clouds + (e->n + t) * per, cloudset_cloud(&e->train, t, 0), per * sizeof *clouds);
        judge_cfg run = jc;
        run.points = e->train.points;
        rc = judge_run(&p, &run, clouds, e->n + e->train.n, 8, feats, probs, err);
    }
    for (size_t s = 0; !rc && s < e->n; s++) {
        const float *pr = probs + s * jc.classes;
        int best = 0;
        for (int k = 1; k < jc.classes; k++) best = pr[k] > pr[best] ? k : best;
        rows[s].p_target = pr[tc];
        rows[s].judged = best == tc;
        succ[s] = best == tc;
        rows[s].valid = rows[s].judged && rows[s].whole && rows[s].vol_ratio >= VOLUME_RATIO_MIN && rows[s].vol_ratio <= VOLUME_RATIO_MAX;
    }
    *nsucc = rc ? 0 : e->n;
    *fpd = NAN;
    if (!rc && e->n >= 2 && e->train.n >= 2) {
        rc = frechet_distance(feats, e->n, feats + e->n * d, e->train.n, (int)d, fpd, err);
        if (e->n < d || e->train.n < d)
            snprintf(fpd_note, note_cap, "fewer shapes (%zu outputs, %zu targets) than feature dimensions (%zu): singular covariances, FPD is biased upward",
                     e->n, e->train.n, d);
    } else if (!rc) {
        snprintf(fpd_note, note_cap, "needs 2 or more outputs and targets");
    }
    free(clouds), free(feats), free(probs);
    pointnet_free(&p);
    return rc;
}

static int write_per_shape(const char *part, const eval_set *e, const shape_row *rows, int with_judge, ts_err *err) {
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/per_shape.tsv", part);
    fs_atomic fa;
    int rc = fs_atomic_open(&fa, p, err);
    if (rc) return rc;
    fprintf(fa.f, "id\toutput\tcd_input\tcd_two_sided\tmmd_cd\tnearest_train\tpaired_cd\tp_target\tjudged\tcomponents\tlargest_share\tvolume_ratio\tvalid\n");
    for (size_t s = 0; s < e->n; s++) {
        const shape_row *r = &rows[s];
        char paired[32] = "-", pt[32] = "-", ci[32] = "-", c2[32] = "-";
        if (!isnan(r->paired)) snprintf(paired, sizeof paired, "%.6g", r->paired);
        if (!isnan(r->cd_input)) snprintf(ci, sizeof ci, "%.6g", r->cd_input), snprintf(c2, sizeof c2, "%.6g", r->cd_two);
        if (with_judge) snprintf(pt, sizeof pt, "%.4f", r->p_target);
        fprintf(fa.f, "%s\t%s\t%s\t%s\t%.6g\t%s\t%s\t%s\t%s\t%zu\t%.4f\t%.4g\t%s\n", e->generation ? e->out_id[s] : e->src.id[e->src_of[s]], e->out_id[s], ci,
                c2, r->mmd_cd, e->train.id[r->nearest], paired, pt, with_judge ? (r->judged ? "target" : "other") : "-", e->out_comp[s], e->out_whole[s],
                r->vol_ratio, with_judge ? (r->valid ? "yes" : "no") : "-");
    }
    return fs_atomic_commit(&fa, err);
}

/* what the outputs came from, for the messages and metrics */
static const char *source_label(const eval_set *e) { return e->generation ? "noise" : e->source_domain[0] ? e->source_domain : e->src.domain[0]; }

/* the summary as a table on stdout: metric, value, interval, n */
static void print_summary(const char *part, const eval_set *e, size_t n) {
    char p[PATH_MAX + 32], line[1024];
    snprintf(p, sizeof p, "%s/summary.tsv", part);
    FILE *f = fopen(p, "r");
    if (!f) return;
    printf("evaluate %s: %zu shapes, %s -> %s%s\n", e->method, n, source_label(e), e->target_domain,
           e->missing ? " (some sources have no output)" : "");
    int first = 1;
    while (fgets(line, sizeof line, f)) {
        if (first) { first = 0; continue; }
        char *c[6] = {0}, *sv = NULL;
        int k = 0;
        for (char *t = strtok_r(line, "\t\n", &sv); t && k < 6; t = strtok_r(NULL, "\t\n", &sv)) c[k++] = t;
        if (k < 3) continue;
        if (k >= 5) printf("  %-14s %-10s [%s, %s]  n %s\n", c[0], c[1], c[2], c[3], c[4]);
        else printf("  %-14s %-10s n %s\n", c[0], c[1], c[2]);
    }
    fclose(f);
}

/* what was evaluated, into the metrics */
static void describe_run(stage_ctx *S, const eval_set *e) {
    metrics_str(&S->metrics, "method", e->method);
    metrics_str(&S->metrics, "baseline", e->baseline);
    if (e->P->sweep[0]) {
        metrics_str(&S->metrics, "sweep", e->P->sweep);
        metrics_num(&S->metrics, "sweep_value", e->P->sweep_value);
    }
    metrics_str(&S->metrics, "source_domain", source_label(e));
    metrics_str(&S->metrics, "mode", e->generation ? "generation" : "translation");
    metrics_str(&S->metrics, "target_domain", e->target_domain);
    metrics_int(&S->metrics, "shapes", (long long)e->n);
    metrics_int(&S->metrics, "missing_outputs", (long long)e->missing);
}

/* the set metrics against the target test shapes te[] (PointFlow's MMD, COV, 1-NNA) */
static int set_scores(summary_out *so, const eval_set *e, const float **te, size_t nr, const char *which, int threads, ts_err *err) {
    size_t n = e->n, np = (size_t)e->train.points;
    char mm[32], cv[32], nn_[32], nm[96], nc[96];
    snprintf(mm, sizeof mm, "mmd_%s", which), snprintf(cv, sizeof cv, "cov_%s", which), snprintf(nn_, sizeof nn_, "nna_%s", which);
    snprintf(nm, sizeof nm, "PointFlow MMD-CD: each target %s shape's nearest output", which);
    snprintf(nc, sizeof nc, "PointFlow COV: %s shapes that are some output's nearest", which);
    double *Dsr = pair_matrix(e->oc, n, te, nr, np, 0, threads, err);
    double *Dss = Dsr ? pair_matrix(e->oc, n, e->oc, n, np, 1, threads, err) : NULL;
    double *Drr = Dss ? pair_matrix(te, nr, te, nr, np, 1, threads, err) : NULL;
    double *w = malloc((n + nr + 1) * sizeof *w);
    int rc = !Drr || !w ? (err->code ? err->code : ts_fail(err, TS_EINTERNAL, "out of memory")) : TS_OK;
    if (!rc) set_mmd(Dsr, n, nr, w), rc = put_mean(so, mm, w, nr, nm, err);
    if (!rc) set_cov(Dsr, n, nr, w), rc = put_mean(so, cv, w, nr, nc, err);
    if (!rc && n + nr >= 2) set_1nna(Dss, Dsr, Drr, n, nr, w), rc = put_mean(so, nn_, w, n + nr, "PointFlow 1-NNA (0.5 ideal)", err);
    free(Dsr), free(Dss), free(Drr), free(w);
    return rc;
}

static int score(stage_ctx *S, eval_set *e, const char *part, ts_err *err) {
    size_t n = e->n, np = (size_t)e->train.points;
    int threads = S->threads > 0 ? S->threads : 1;
    shape_row *rows = calloc(n + 1, sizeof *rows);
    double *v = malloc((n + e->test.n + n + 1) * sizeof *v), *per = malloc((n + 1) * sizeof *per);
    size_t *match = malloc((n + 1) * sizeof *match);
    const float **tr = malloc((e->train.n + 1) * sizeof *tr), **te = malloc((e->test.n + 1) * sizeof *te);
    int rc = (!rows || !v || !per || !match || !tr || !te) ? ts_fail(err, TS_EINTERNAL, "out of memory") : TS_OK;
    for (size_t j = 0; !rc && j < e->train.n; j++) tr[j] = cloudset_cloud(&e->train, j, 0);
    for (size_t j = 0; !rc && j < e->test.n; j++) te[j] = cloudset_cloud(&e->test, j, 0);
    /* per shape: distances to the input, the counterpart, the nearest training shape */
    row_ctx rcx = {.e = e, .rows = rows};
    if (!rc) ts_parallel_for(n, threads, row_range, &rcx);
    double mmd_train = 0;
    if (!rc) rc = mmd_chamfer_each(e->oc, n, tr, e->train.n, np, &mmd_train, per, match, err);
    for (size_t s = 0; !rc && s < n; s++) rows[s].mmd_cd = per[s], rows[s].nearest = match[s];
    /* judge */
    double fpd = NAN, *succ = malloc((n + 1) * sizeof *succ);
    size_t nsucc = 0;
    char fpd_note[256] = "";
    if (!rc && !succ) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc && stage_in(S, "judge")) rc = judge_scores(stage_in(S, "judge"), e, rows, &fpd, fpd_note, sizeof fpd_note, &nsucc, succ, err);
    if (!rc) rc = write_per_shape(part, e, rows, stage_in(S, "judge") != NULL, err);
    /* summary */
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/summary.tsv", part);
    fs_atomic fa;
    if (!rc) rc = fs_atomic_open(&fa, p, err);
    summary_out so = {.f = rc ? NULL : fa.f, .m = &S->metrics, .resamples = e->P->bootstrap, .level = e->P->level,
                      .seed = e->P->seed};
    if (!rc) {
        fprintf(fa.f, "metric\tvalue\tlo\thi\tn\tnote\n");
        describe_run(S, e);
    }
#define MEAN(name, field, note)                                       \
    if (!rc) {                                                        \
        for (size_t s = 0; s < n; s++) v[s] = rows[s].field;          \
        rc = put_mean(&so, name, v, n, note, err);                    \
    }
    if (!e->generation) {
        MEAN("cd_input", cd_input, "one-sided CD input -> output (Table 1)");
        MEAN("cd_two_sided", cd_two, "CD between input and output");
    }
    MEAN("mmd_cd", mmd_cd, "CD of each output to its nearest target training shape, averaged (Table 2)");
    MEAN("whole", whole, "share of outputs whose largest component holds >= 90% of the volume");
    MEAN("volume_ratio", vol_ratio, e->generation ? "output volume / the target training shapes' mean" : "output volume / the source's");
    if (!rc) {
        for (size_t s = 0; s < n; s++) v[s] = (double)e->out_comp[s];
        rc = put_mean(&so, "components", v, n, "connected components per output mesh", err);
    }
#undef MEAN
    size_t np_ = 0;
    for (size_t s = 0; !rc && s < n; s++)
        if (!isnan(rows[s].paired)) v[np_++] = rows[s].paired;
    if (!rc && np_) rc = put_mean(&so, "paired_cd", v, np_, "CD to the source's synthetic counterpart", err);
    if (!rc && nsucc) rc = put_mean(&so, "success_rate", succ, nsucc, "share of outputs the judge puts in the target domain", err);
    if (!rc && nsucc && !e->generation) {
        for (size_t s = 0; s < n; s++) v[s] = rows[s].valid;
        rc = put_mean(&so, "valid_success", v, n, "judged target, whole (largest part >= 90% of the volume) and 0.5-2x the source's volume", err);
    }
    if (!rc && stage_in(S, "judge")) {
        for (size_t s = 0; s < n; s++) v[s] = rows[s].p_target;
        rc = put_mean(&so, "p_target", v, n, "the judge's mean probability of the target domain", err);
        if (!rc && !isnan(fpd)) put_value(&so, "fpd", fpd, n, fpd_note[0] ? fpd_note : "Fréchet distance of judge features to the target training set");
    }
    if (!rc && e->test.n) rc = set_scores(&so, e, te, e->test.n, "test", threads, err);
    if (!rc && e->generation && e->train.n) rc = set_scores(&so, e, tr, e->train.n, "train", threads, err);
    if (!rc) rc = fs_atomic_commit(&fa, err);
    else if (so.f) fs_atomic_abort(&fa);
    snprintf(p, sizeof p, "%s/metrics.yaml", part);
    if (!rc) rc = metrics_write(&S->metrics, p, err);
    if (!rc) print_summary(part, e, n);
    free(rows), free(v), free(per), free(match), free(tr), free(te), free(succ);
    return rc;
}

static int run(stage_ctx *S, ts_err *err) {
    eval_set e;
    memset(&e, 0, sizeof e);
    eval_params P;
    bind_params(&P, S);
    e.P = &P;
    e.baseline = P.baseline, e.method = P.method, e.target_domain = P.target_domain, e.source_domain = P.source_domain, e.generation = P.generation;
    int training = !strcmp(e.baseline, "training");
    if (e.generation && strcmp(e.baseline, "none") && !training)
        return ts_fail(err, TS_EINPUT, "param baseline: '%s' needs sources to translate; mode generation scores samples (none) or the training shapes (training)",
                       e.baseline);
    if (!e.generation && training)
        return ts_fail(err, TS_EINPUT, "param baseline: 'training' (the target's training shapes as samples) is a generation row: it needs mode generation");
    if (!e.generation && !stage_in(S, "sources")) return ts_fail(err, TS_EINPUT, "no sources input: a translation is scored against its sources (--in sources=...)");
    nn_set_threads(S->threads);
    int rc = load_clouds(S, &e, err);
    if (!rc) rc = pair_outputs(S, &e, err);
    const char *out = stage_out(S, "evaluation");
    char part[PATH_MAX];
    int resumed = 0;
    if (!rc) rc = stage_out_dir_begin(out, 0, part, sizeof part, &resumed, err);
    if (!rc) {
        rc = score(S, &e, part, err);
        if (!rc) rc = stage_out_dir_commit(out, part, err);
        else fs_rm_rf(part, NULL); /* not resumable: nothing of a failed run stays */
    }
    cloudset_free(&e.src), cloudset_free(&e.out), cloudset_free(&e.train), cloudset_free(&e.test), cloudset_free(&e.cp);
    free(e.src_of), free(e.oc), free(e.out_id), free(e.cp_of), free(e.out_vol), free(e.out_whole), free(e.src_vol), free(e.out_comp);
    return rc;
}

STAGE_MAIN("trishift-evaluate", run)
