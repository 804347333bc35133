/* trishift-translate — source planes -> target-domain triplanes by guided
 * diffusion (paper §4.2-§4.3, eq. 12). One item is (source shape, sample
 * k); items run in batches through one UNet forward per reverse step. Each
 * item draws all its noise from a stream of its own (seed, id, k, N), so
 * its result does not depend on its batch-mates, the batch size or a
 * resume. Finished items are recorded in the partial output, so an
 * interrupt keeps them and --resume skips them. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "core/sha256.h"
#include "core/stage.h"
#include "diffusion/guidance.h"
#include "diffusion/mirror.h"
#include "diffusion/sample.h"
#include "diffusion/schedule.h"
#include "diffusion/selfcond.h"
#include "nn/gemm.h"
#include "nn/h5.h"
#include "nn/modelcfg.h"
#include "nn/planeset.h"
#include "nn/unet.h"
#include "previous.h"

#define MAX_GRID 32
#define MAX_TRAJ 64

typedef struct {
    int shape, k;
    int attempt; /* the pass this item's noise belongs to (the stream of attempt 1 is the first pass's) */
    int kept;    /* a retry kept the previous pass's result (its planes are raw already) */
} item;

/* the params, bound once at the start (bind_params); each name is the schema's */
typedef struct {
    const char *source_domain, *target_domain, *split; /* "" domain: found from the planes / the model */
    int N, S, automatic, grid[MAX_GRID], ngrid;        /* N auto: the grid tried in turn, S = s_fraction * N */
    int reduction, form, ilvr, chain, spg, clsg, samples, batch_size;
    int filter_factor, bilinear;                       /* the structure term's low-pass */
    int cls_x0;                                        /* the classifier reads the model's x0 estimate at t 0, not y_t at t */
    int mirror_avg;                                    /* the model's prediction averaged with its mirror image's (diffusion/mirror.h) */
    int zero_estimate;                                 /* a self-conditioned model reads zeros as its estimate (estimate_input zero) */
    int cfg;                                           /* method cfg: classifier-free guidance by the class-conditional model */
    double cfg_scale;
    int sampler, var_kind, ddim_steps;
    double eta_str, eta_cls, confidence, s_fraction, ddim_eta;
    int traj[MAX_TRAJ], ntraj;
    uint64_t seed;
} tr_params;

typedef struct {
    /* inputs */
    planeset ps;
    char planes_path[PATH_MAX + 32];
    float *lo, *hi;            /* [C] the normalization bounds */
    unet model, cls, judge;
    modelcfg mcfg, ccfg, jcfg;
    int has_cls, has_judge, target_label, judge_label;
    int *model_labels;         /* a class-conditional model's labels for a forward of up to 2B: the target's */
    dd_schedule dd;
    dd_lowpass lp;
    tr_params p;
    dd_sampler sampler;        /* the reverse process every batch runs, prepared once (a batch adds its context) */
    prog_mode progress_mode;   /* the stage contract's --progress */
    const char *source, *target; /* the domains: the params', or found from the planes and the model */
    size_t per, nlo; /* floats per triplane, per low-passed triplane */
    long model_forwards; /* batched forwards of the diffusion model, in the metrics */
    int no_eps_reuse;    /* TS_NO_EPS_REUSE set: every eps by a forward (the test's reference for the reuse) */
    dd_selfcond sc;      /* a self-conditioned model (mcfg.self_condition): its input and estimates, reset per batch */
    float *sc_est;       /* [B][per] the estimate of the last forward */
    /* the items */
    item *items;
    size_t nitems;
    prev_pass prev;      /* a retry: the previous pass and its verdicts (prev.n 0: none) */
} tr_job;

/* one batch in flight */
typedef struct {
    tr_job *J;
    int B, N, S;
    const item *it;
    float *ref_lo;   /* chain: [B][N - S][nlo] the low-passed f_t for t = S..N-1; same_noise: [B][2][nlo] down(f0), down(eps) */
    float *g1, *work;
    float *eps, *x0; /* [B][per] the model's eps at y_t and the x0 estimate the classifier reads (cls_input x0) */
    int eps_held_t;  /* the variance form: eps holds the model's output at this step's y_t, which the sampler asks for next; -1: none */
    float *mirror_out, *mirror_work; /* mirror_average: the averaged prediction [B][per] and its forward's inputs */
    float *cfg_in;   /* method cfg: [2B][per] the forward's input, then the combined prediction in its first B */
    double *sum_cls, *sum_str; /* per item: sum over active steps of RMS(applied shift) / sqrt(beta_t) */
    long *n_cls, *n_str;
    float *traj;     /* [B][ntraj][per] */
} tr_batch;

static size_t nlo_of(const tr_job *J) { return 3 * (size_t)J->ps.C * dd_lowpass_r(&J->lp) * dd_lowpass_r(&J->lp); }
static int images_of(int B, int cross) { return cross ? 3 * B : B; }

/* ---- setup: inputs, their agreement, the items ---- */

static int load_bounds(tr_job *J, ts_err *err) {
    int had = 0, rc = planeset_read_bounds(J->planes_path, J->ps.C, &J->lo, &J->hi, &had, err);
    if (!rc && !had) rc = ts_fail(err, TS_EINPUT, "%s: no /stats/lo and /stats/hi: these planes are not normalized (run normalize first)", J->planes_path);
    return rc;
}

/* a model or classifier of the same planes: same C, R, T and normalization */
static int check_agrees(const tr_job *J, const modelcfg *m, const char *path, const char *planes_fp, ts_err *err) {
    if (m->C != J->ps.C || m->R != J->ps.R)
        return ts_fail(err, TS_EINPUT, "%s is for planes [3, %d, %d, %d], %s holds [3, %d, %d, %d]", path, m->C, m->R, m->R, J->planes_path, J->ps.C,
                       J->ps.R, J->ps.R);
    if (m->T != J->mcfg.T) return ts_fail(err, TS_EINPUT, "%s has T = %d, the diffusion model T = %d", path, m->T, J->mcfg.T);
    if (m->fingerprint[0] && strcmp(m->fingerprint, planes_fp))
        return ts_fail(err, TS_EINPUT,
                       "%s was trained on planes normalized with other statistics or another decoder than %s (planes fingerprint %.12s, "
                       "the source planes' %.12s): normalize the source shapes with the stats input of the target's planes",
                       path, J->planes_path, m->fingerprint, planes_fp);
    return TS_OK;
}

static int label_of(const modelcfg *m, const char *domain, const char *path, int *label, ts_err *err) {
    char list[MODELCFG_MAX_DOMAINS * 66] = "";
    size_t k = 0;
    for (int i = 0; i < m->ndomains; i++) {
        if (!strcmp(m->domains[i], domain)) { *label = i; return TS_OK; }
        k += (size_t)snprintf(list + k, sizeof list - k, "%s%s", i ? ", " : "", m->domains[i]);
    }
    return ts_fail(err, TS_EINPUT, "%s does not know the target domain '%s' (its domains: %s)", path, domain, list);
}

static int load_classifier(const char *dir, const char *file, unet *u, modelcfg *m, tr_job *J, const char *fp, int *label, ts_err *err) {
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/%s", dir, file);
    int rc = modelcfg_load(m, p, err);
    if (!rc && !m->u.encoder) rc = ts_fail(err, TS_EINPUT, "%s is a diffusion model, not a classifier", p);
    if (!rc) rc = check_agrees(J, m, p, fp, err);
    if (!rc) rc = label_of(m, J->target, p, label, err);
    if (!rc) rc = modelcfg_build_ema(u, m, p, err);
    if (!rc) u->arena.input_grads_only = 1; /* guidance needs d/d(input) alone: no weight gradient is ever computed */
    return rc;
}

/* Every param, read once here: the rest of the stage sees only tr_params. */
static int bind_params(tr_params *P, const stage_ctx *ctx, ts_err *err) {
    const char *n = stage_str(ctx, "N");
    P->automatic = !strcmp(n, "auto");
    if (!P->automatic) {
        char *end;
        long v = strtol(n, &end, 10);
        if (end == n || *end || v < 0 || v > 100000) return ts_fail(err, TS_EINPUT, "param N: '%s' is neither an integer from 0 nor auto", n);
        P->N = (int)v;
    }
    P->S = (int)stage_int(ctx, "S");
    P->eta_str = stage_float(ctx, "eta_str"), P->eta_cls = stage_float(ctx, "eta_cls");
    const char *method = stage_str(ctx, "method");
    int no_spg = stage_bool(ctx, "no_spg") || !strcmp(method, "no_spg") || !strcmp(method, "sdedit");
    P->cfg = !strcmp(method, "cfg"), P->cfg_scale = stage_float(ctx, "cfg_scale");
    int no_cls = stage_bool(ctx, "no_cls") || !strcmp(method, "no_cls") || !strcmp(method, "sdedit") || P->cfg;
    P->spg = !no_spg && P->eta_str > 0;
    P->clsg = !no_cls && P->eta_cls > 0;
    P->reduction = !strcmp(stage_str(ctx, "reduction"), "mean") ? DD_REDUCE_MEAN : DD_REDUCE_SUM;
    const char *form = stage_str(ctx, "guidance_form");
    P->ilvr = !strcmp(form, "ilvr"); /* the structure term as a projection after each step; the classifier's as the paper's */
    P->form = !strcmp(form, "variance") ? DD_GUIDE_VARIANCE : DD_GUIDE_PAPER;
    P->chain = !strcmp(stage_str(ctx, "reference"), "chain");
    P->samples = (int)stage_int(ctx, "samples_per_input");
    P->batch_size = (int)stage_int(ctx, "batch_size");
    P->seed = (uint64_t)stage_int(ctx, "seed");
    P->confidence = stage_float(ctx, "auto_confidence"), P->s_fraction = stage_float(ctx, "auto_s_fraction");
    P->ngrid = stage_ints(ctx, "auto_grid", P->grid, MAX_GRID);
    P->ntraj = stage_ints(ctx, "trajectory", P->traj, MAX_TRAJ);
    P->source_domain = stage_str(ctx, "source_domain");
    P->target_domain = stage_str(ctx, "target_domain");
    P->split = stage_str(ctx, "split");
    P->filter_factor = (int)stage_int(ctx, "filter_factor");
    P->cls_x0 = !strcmp(stage_str(ctx, "cls_input"), "x0");
    P->mirror_avg = stage_bool(ctx, "mirror_average");
    P->zero_estimate = !strcmp(stage_str(ctx, "estimate_input"), "zero");
    P->bilinear = !strcmp(stage_str(ctx, "filter"), "bilinear");
    P->sampler = !strcmp(stage_str(ctx, "sampler"), "ddim") ? DD_SAMPLER_DDIM : DD_SAMPLER_DDPM;
    P->var_kind = !strcmp(stage_str(ctx, "variance"), "large") ? DD_VAR_LARGE : DD_VAR_SMALL;
    P->ddim_eta = stage_float(ctx, "ddim_eta");
    P->ddim_steps = (int)stage_int(ctx, "steps");
    if (P->automatic && !P->ngrid) return ts_fail(err, TS_EINPUT, "param auto_grid: N auto needs at least one N");
    return TS_OK;
}

static int select_items(tr_job *J, ts_err *err) {
    const char *split = J->p.split;
    J->source = J->p.source_domain;
    if (!J->source[0]) {
        J->source = NULL;
        for (size_t i = 0; i < J->ps.N; i++) {
            if (!strcmp(J->ps.domains[i], J->target)) continue;
            if (J->source && strcmp(J->source, J->ps.domains[i]))
                return ts_fail(err, TS_EINPUT, "%s: the planes hold domains %s and %s besides the target: set the param source_domain", J->planes_path,
                               J->source, J->ps.domains[i]);
            J->source = J->ps.domains[i];
        }
        if (!J->source) return ts_fail(err, TS_EINPUT, "%s: every shape is of the target domain '%s': set source_domain", J->planes_path, J->target);
    }
    J->items = malloc((J->ps.N * (size_t)J->p.samples + 1) * sizeof *J->items);
    if (!J->items) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t i = 0; i < J->ps.N; i++)
        if (!strcmp(J->ps.domains[i], J->source) && (!strcmp(split, "all") || !strcmp(J->ps.splits[i], split)))
            for (int k = 0; k < J->p.samples; k++) J->items[J->nitems++] = (item){(int)i, k, 1, 0};
    if (!J->nitems) return ts_fail(err, TS_EINPUT, "%s: no shape of domain '%s' in split '%s'", J->planes_path, J->source, split);
    return TS_OK;
}

/* the output id of item i: the source's id, with ~k when each source has several */
static void item_id(const tr_job *J, size_t i, char *out, size_t cap) {
    const char *sid = J->ps.ids[J->items[i].shape];
    if (J->p.samples > 1) snprintf(out, cap, "%s~%d", sid, J->items[i].k);
    else snprintf(out, cap, "%s", sid);
}

/* A retry: the items the verdicts call valid keep the previous pass's result, the rest run again as its next attempt. */
static int load_previous(tr_job *J, const stage_ctx *ctx, ts_err *err) {
    const char *prev = stage_in(ctx, "previous"), *verd = stage_in(ctx, "verdicts");
    if (!prev && !verd) return TS_OK;
    if (!prev || !verd)
        return ts_fail(err, TS_EINPUT, "input %s: a retry needs both previous (the earlier translation) and verdicts (the evaluation of its meshes)",
                       prev ? "verdicts" : "previous");
    if (J->p.ntraj) return ts_fail(err, TS_EINPUT, "param trajectory: not with a previous translation (the results it keeps have none)");
    char **ids = calloc(J->nitems + 1, sizeof *ids);
    int rc = ids ? TS_OK : ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t i = 0; !rc && i < J->nitems; i++) {
        if (!(ids[i] = malloc(160))) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
        else item_id(J, i, ids[i], 160);
    }
    if (!rc) rc = prev_load(&J->prev, prev, verd, ids, J->nitems, J->ps.C, J->ps.R, err);
    for (size_t i = 0; !rc && i < J->nitems; i++) {
        J->items[i].kept = J->prev.keep[i];
        J->items[i].attempt = J->prev.rows[i].attempt + !J->prev.keep[i];
    }
    for (size_t i = 0; ids && i < J->nitems; i++) free(ids[i]);
    free(ids);
    return rc;
}

/* A class-conditional model denoises with the target's label (method cfg: beside the null label's,
 * the last); method cfg needs one, conditioned on the target domain. */
static int setup_conditional(tr_job *J, const char *model_path, ts_err *err) {
    const modelcfg *m = &J->mcfg;
    if (J->p.cfg && !m->nclasses)
        return ts_fail(err, TS_EINPUT, "param method: cfg needs a class-conditional model (train with condition_on); %s is unconditional", model_path);
    if (J->p.cfg && J->p.mirror_avg) return ts_fail(err, TS_EINPUT, "param mirror_average: not with method cfg (one forward holds both labels)");
    if (!m->nclasses) return TS_OK;
    int label = -1;
    for (int k = 0; k < m->nclasses; k++) label = !strcmp(m->classes[k], J->target) ? k : label;
    if (label < 0) return ts_fail(err, TS_EINPUT, "%s is conditioned on %s%s, not on the target domain '%s'", model_path, m->classes[0],
                                  m->nclasses > 1 ? " and others" : "", J->target);
    int B = J->p.batch_size;
    J->model_labels = malloc((size_t)(2 * B + 1) * sizeof *J->model_labels);
    if (!J->model_labels) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (int b = 0; b < 2 * B; b++) J->model_labels[b] = label; /* a mirror-averaged forward of 2B reads them all; cfg_forward its own */
    J->model.labels = J->model_labels;
    return TS_OK;
}

static int setup(tr_job *J, const stage_ctx *ctx, ts_err *err) {
    snprintf(J->planes_path, sizeof J->planes_path, "%s/planes.h5", stage_in(ctx, "planes"));
    int rc = planeset_read(J->planes_path, &J->ps, err);
    if (!rc) rc = load_bounds(J, err);
    if (!rc) rc = bind_params(&J->p, ctx, err);
    char fp[65] = "", p[PATH_MAX + 32];
    if (!rc) rc = planes_fingerprint(J->planes_path, fp, err);
    snprintf(p, sizeof p, "%s/model.h5", stage_in(ctx, "model"));
    if (!rc) rc = modelcfg_load(&J->mcfg, p, err);
    if (!rc && J->mcfg.u.encoder) rc = ts_fail(err, TS_EINPUT, "%s is a classifier, not a diffusion model", p);
    if (!rc) rc = check_agrees(J, &J->mcfg, p, fp, err);
    if (!rc) rc = modelcfg_build_ema(&J->model, &J->mcfg, p, err);
    if (!rc) {
        J->target = J->p.target_domain;
        if (!J->target[0]) J->target = J->mcfg.domains[0];
    }
    if (!rc) rc = setup_conditional(J, p, err);
    if (!rc && J->mcfg.self_condition && (J->p.mirror_avg || J->p.cfg))
        rc = ts_fail(err, TS_EINPUT, "param %s: not with a self-conditioned model (%s): its estimate is not mirrored or split by label",
                     J->p.cfg ? "method cfg" : "mirror_average", p);
    if (!rc && !J->p.automatic && J->p.N > J->mcfg.T) rc = ts_fail(err, TS_EINPUT, "param N: %d is more than the model's T = %d", J->p.N, J->mcfg.T);
    for (int i = 0; !rc && i < J->p.ngrid && J->p.automatic; i++)
        if (J->p.grid[i] < 0 || J->p.grid[i] > J->mcfg.T) rc = ts_fail(err, TS_EINPUT, "param auto_grid: %d is outside 0..T = %d", J->p.grid[i], J->mcfg.T);
    if (!rc && J->p.clsg && !stage_in(ctx, "classifier"))
        rc = ts_fail(err, TS_EINPUT, "input classifier: needed for the classifier guidance (or set no_cls, or eta_cls 0)");
    /* loaded when given, so p(target) is measured with the guidance off too */
    if (!rc && stage_in(ctx, "classifier")) {
        rc = load_classifier(stage_in(ctx, "classifier"), "classifier.h5", &J->cls, &J->ccfg, J, fp, &J->target_label, err);
        J->has_cls = !rc;
    }
    if (!rc && J->p.automatic && !stage_in(ctx, "judge")) rc = ts_fail(err, TS_EINPUT, "input judge: N auto needs a judge classifier");
    if (!rc && stage_in(ctx, "judge") && stage_in(ctx, "classifier")) {
        /* guidance can fool the classifier it follows: the judge must be another one */
        char g[65], j[65];
        snprintf(p, sizeof p, "%s/classifier.h5", stage_in(ctx, "classifier"));
        rc = sha256_file(p, g, err);
        snprintf(p, sizeof p, "%s/classifier.h5", stage_in(ctx, "judge"));
        if (!rc) rc = sha256_file(p, j, err);
        if (!rc && !strcmp(g, j))
            rc = ts_fail(err, TS_EINPUT, "input judge: %s is the guiding classifier; the judge must be a separate one (e.g. classify with another seed)", p);
    }
    if (!rc && stage_in(ctx, "judge")) {
        rc = load_classifier(stage_in(ctx, "judge"), "classifier.h5", &J->judge, &J->jcfg, J, fp, &J->judge_label, err);
        J->has_judge = !rc;
    }
    if (!rc) rc = dd_schedule_init(&J->dd, J->mcfg.T, err);
    if (!rc) J->dd.sigma_data = J->mcfg.sigma_data; /* the model's own v preconditioning */
    if (!rc) rc = dd_lowpass_init(&J->lp, J->ps.R, J->p.filter_factor, J->p.bilinear, err);
    if (!rc) rc = select_items(J, err);
    if (!rc) rc = load_previous(J, ctx, err);
    J->per = 3 * (size_t)J->ps.C * J->ps.R * J->ps.R;
    if (!rc) J->nlo = nlo_of(J);
    if (!rc && J->mcfg.self_condition &&
        (dd_selfcond_init(&J->sc, J->p.batch_size, J->per, J->mcfg.cross ? 3 : 1) || !(J->sc_est = malloc((size_t)J->p.batch_size * J->per * sizeof(float)))))
        rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    /* every layer buffer now, for the largest batch: running out of memory shows before any shape is done */
    int B = J->p.batch_size;
    if (!rc) rc = unet_reserve(&J->model, J->p.mirror_avg || J->p.cfg ? 2 * B : B, J->ps.R, 0, err);
    if (!rc && J->has_cls) rc = unet_reserve(&J->cls, B, J->ps.R, J->p.clsg, err);
    if (!rc && J->has_judge) rc = unet_reserve(&J->judge, B, J->ps.R, 0, err);
    return rc;
}

/* ---- one batch: forward, guided reverse, the item's numbers ---- */

static uint64_t item_stream(const tr_job *J, const item *it, int N) {
    uint64_t s = hash64_str(J->ps.ids[it->shape]) * 1000003u + (uint64_t)it->k * 7919u + (uint64_t)N;
    /* a retry at the same N draws other noise; the first pass's streams are as they always were */
    return it->attempt > 1 ? s ^ ((uint64_t)(it->attempt - 1) * 0x9E3779B97F4A7C15u) : s;
}

/* the reference's low-passed form at index t for item b */
static const float *reference_at(tr_batch *Bt, int b, int t, float *scratch) {
    tr_job *J = Bt->J;
    if (J->p.chain) return Bt->ref_lo + ((size_t)b * (Bt->N - Bt->S) + (size_t)(t - Bt->S)) * J->nlo;
    const float *f0 = Bt->ref_lo + (size_t)b * 2 * J->nlo, *e = f0 + J->nlo;
    double a = J->dd.sqrt_abar[t], s = J->dd.sqrt_1m_abar[t];
    for (size_t i = 0; i < J->nlo; i++) scratch[i] = (float)(a * f0[i] + s * e[i]);
    return scratch;
}

static double rms(const float *v, size_t n, double scale) {
    double s = 0;
    for (size_t i = 0; i < n; i++) s += (double)v[i] * v[i];
    return sqrt(s / (double)n) * fabs(scale);
}

static int eps_of(void *vc, const float *x, int B, int t, float *eps, ts_err *err);

static int guide(void *vc, const float *x, int B, int t, float *g, int *active, ts_err *err) {
    tr_batch *Bt = vc;
    tr_job *J = Bt->J;
    if (stage_interrupted()) return ts_fail(err, TS_EINTR, "interrupted");
    int str = J->p.spg && !J->p.ilvr && t >= Bt->S, cls = J->p.clsg;
    *active = str || cls;
    if (!*active) return TS_OK;
    size_t per = J->per, n = (size_t)B * per;
    memset(g, 0, n * sizeof *g);
    /* what the step really moves y by: the gradient itself, or variance times it */
    double applied = J->p.form == DD_GUIDE_VARIANCE ? dd_model_variance(&J->dd, t, DD_VAR_SMALL) : 1.0, sb = sqrt(J->dd.beta[t]);
    if (cls) {
        t4 in = {(float *)x, images_of(B, J->ccfg.cross), J->ccfg.u.in_channels, J->ps.R, J->ps.R};
        int rc;
        if (J->p.cls_x0) { /* the model's eps at y_t first: the x0 the classifier reads */
            if ((rc = eps_of(vc, x, B, t, Bt->eps, err))) return rc;
            /* the variance form leaves y_t as it is (dd_sample shifts the step's mean, not y_t), so the
             * sampler's own eps at (y_t, t) is this one; the paper form moves y_t first */
            if (J->p.form == DD_GUIDE_VARIANCE && !J->no_eps_reuse) Bt->eps_held_t = t;
            rc = dd_classifier_grad_x0(&J->cls, &J->dd, in, Bt->eps, t, J->target_label, Bt->x0, Bt->g1, NULL, NULL);
        } else
            rc = dd_classifier_grad(&J->cls, in, t, J->target_label, Bt->g1, NULL, NULL);
        if (rc == -1) return nn_out_of_memory(err, "the classifier's guidance gradient");
        if (rc) return ts_fail(err, TS_EINPUT, "the classifier has %d classes, more than guidance handles", J->ccfg.u.out_channels);
        for (int b = 0; b < B; b++) {
            float *gb = Bt->g1 + (size_t)b * per;
            Bt->sum_cls[b] += rms(gb, per, J->p.eta_cls * applied) / sb, Bt->n_cls[b]++;
            for (size_t i = 0; i < per; i++) g[(size_t)b * per + i] += (float)(J->p.eta_cls * gb[i]);
        }
    }
    if (str) {
        float *scratch = Bt->work + 2 * J->nlo + per;
        for (int b = 0; b < B; b++) {
            float *gb = Bt->g1 + (size_t)b * per;
            const float *ref = reference_at(Bt, b, t, scratch);
            dd_structure_loss(&J->lp, x + (size_t)b * per, ref, 3 * (size_t)J->ps.C, J->p.reduction, gb, Bt->work);
            Bt->sum_str[b] += rms(gb, per, J->p.eta_str * applied) / sb, Bt->n_str[b]++;
            for (size_t i = 0; i < per; i++) g[(size_t)b * per + i] += (float)(J->p.eta_str * gb[i]);
        }
    }
    for (size_t i = 0; i < n; i++)
        if (!isfinite(g[i])) return ts_fail(err, TS_EINTERNAL, "the guidance gradient is not finite at t = %d", t);
    return TS_OK;
}

/* Classifier-free guidance (Ho & Salimans): one forward of 2B, the first B with the target's label
 * (B of J->model_labels), the next B with the null one; out = null + cfg_scale (target - null), which is
 * affine in the output, so it holds for an eps, x0 or v model alike. Returns the combined B in cfg_in. */
static const float *cfg_forward(tr_job *J, const float *x, int B, const float *tt_b, float *cfg_in) {
    size_t n = (size_t)B * J->per;
    float tt[2 * B];
    for (int b = 0; b < B; b++) tt[b] = tt[B + b] = tt_b[b];
    memcpy(cfg_in, x, n * sizeof *cfg_in);
    memcpy(cfg_in + n, x, n * sizeof *cfg_in);
    int labels[2 * B];
    for (int b = 0; b < B; b++) labels[b] = J->model_labels[0], labels[B + b] = J->mcfg.nclasses;
    J->model.labels = labels;
    t4 in = {cfg_in, images_of(2 * B, J->mcfg.cross), J->mcfg.u.in_channels, J->ps.R, J->ps.R};
    const float *y = unet_forward(&J->model, in, tt, NULL).d;
    J->model.labels = J->model_labels;
    if (!y) return NULL;
    float w = (float)J->p.cfg_scale;
    for (size_t i = 0; i < n; i++) cfg_in[i] = y[n + i] + w * (y[i] - y[n + i]);
    return cfg_in;
}

static int eps_of(void *vc, const float *x, int B, int t, float *eps, ts_err *err) {
    tr_batch *Bt = vc;
    tr_job *J = Bt->J;
    if (stage_interrupted()) return ts_fail(err, TS_EINTR, "interrupted");
    if (Bt->eps_held_t == t && eps != Bt->eps) { /* the guide's forward at the same (y_t, t): the same bytes */
        memcpy(eps, Bt->eps, (size_t)B * J->per * sizeof *eps);
        Bt->eps_held_t = -1;
        return TS_OK;
    }
    Bt->eps_held_t = -1;
    J->model_forwards++;
    float *tt = malloc((size_t)B * sizeof *tt);
    if (!tt) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (int b = 0; b < B; b++) tt[b] = (float)t;
    const float *out;
    if (J->p.mirror_avg)
        out = dd_mirror_averaged_forward(&J->model, x, B, J->ps.R, tt, Bt->mirror_out, Bt->mirror_work) ? NULL : Bt->mirror_out;
    else if (J->p.cfg) out = cfg_forward(J, x, B, tt, Bt->cfg_in);
    else {
        const float *input = J->mcfg.self_condition ? dd_selfcond_input(&J->sc, x, B, t) : x;
        t4 in = {(float *)input, images_of(B, J->mcfg.cross), J->mcfg.u.in_channels, J->ps.R, J->ps.R};
        out = unet_forward(&J->model, in, tt, NULL).d;
    }
    free(tt);
    if (!out) return nn_out_of_memory(err, "the diffusion model's forward");
    dd_eps_of_output(&J->dd, J->mcfg.prediction, t, x, out, eps, (size_t)B * J->per);
    if (J->mcfg.self_condition && !J->p.zero_estimate) { /* the estimate the steps after this one read (none recorded: zeros) */
        dd_predict_x0(&J->dd, t, x, eps, J->sc_est, (size_t)B * J->per, 1);
        dd_selfcond_record(&J->sc, J->sc_est, B, t);
    }
    return TS_OK;
}

static void keep_trajectory(void *vc, const float *x, int B, int t_next) {
    tr_batch *Bt = vc;
    tr_job *J = Bt->J;
    for (int k = 0; k < J->p.ntraj; k++)
        if (J->p.traj[k] == t_next + 1) /* index t is the paper's t + 1 */
            for (int b = 0; b < B; b++) memcpy(Bt->traj + ((size_t)b * J->p.ntraj + k) * J->per, x + (size_t)b * J->per, J->per * sizeof *x);
}

/* ILVR (Choi et al. 2021): y_{t-1} <- y_{t-1} - up(down(y_{t-1})) + up(down(f_{t-1})), the low band
 * replaced by the source's noised to the same step, while the structure term acts */
static void ilvr_project(tr_batch *Bt, float *x, int B, int t_next) {
    tr_job *J = Bt->J;
    size_t per = J->per, C3 = 3 * (size_t)J->ps.C;
    float *lo = Bt->work, *scratch = Bt->work + 2 * J->nlo + per, *band = Bt->work + 2 * J->nlo;
    for (int b = 0; b < B; b++) {
        float *xb = x + (size_t)b * per;
        const float *ref = reference_at(Bt, b, t_next, scratch);
        dd_lowpass_down(&J->lp, xb, lo, C3);
        for (size_t i = 0; i < J->nlo; i++) lo[i] = ref[i] - lo[i];
        dd_lowpass_up(&J->lp, lo, band, C3);
        for (size_t i = 0; i < per; i++) xb[i] += band[i];
    }
}

static void after_step(void *vc, float *x, int B, int t_next) {
    tr_batch *Bt = vc;
    tr_job *J = Bt->J;
    if (J->p.ilvr && J->p.spg && t_next >= Bt->S) ilvr_project(Bt, x, B, t_next);
    if (Bt->traj) keep_trajectory(vc, x, B, t_next);
}

/* the forward process: y at index N - 1 into x, the references kept */
static void forward(tr_batch *Bt, float *x, ts_rng *rngs) {
    tr_job *J = Bt->J;
    size_t per = J->per, C3 = 3 * (size_t)J->ps.C;
    float *eps = Bt->g1;
    for (int b = 0; b < Bt->B; b++) {
        const float *f0 = J->ps.planes + (size_t)Bt->it[b].shape * per;
        float *xb = x + (size_t)b * per;
        if (Bt->N == 0) { memcpy(xb, f0, per * sizeof *xb); continue; }
        if (!J->p.chain) {
            for (size_t i = 0; i < per; i++) eps[i] = (float)rng_normal(&rngs[b]);
            dd_q_sample(&J->dd, Bt->N - 1, f0, eps, xb, per);
            dd_lowpass_down(&J->lp, f0, Bt->ref_lo + (size_t)b * 2 * J->nlo, C3);
            dd_lowpass_down(&J->lp, eps, Bt->ref_lo + (size_t)b * 2 * J->nlo + J->nlo, C3);
            continue;
        }
        memcpy(xb, f0, per * sizeof *xb);
        for (int t = 0; t < Bt->N; t++) {
            for (size_t i = 0; i < per; i++) eps[i] = (float)rng_normal(&rngs[b]);
            dd_q_step(&J->dd, t, xb, eps, xb, per);
            if (t >= Bt->S) dd_lowpass_down(&J->lp, xb, Bt->ref_lo + ((size_t)b * (Bt->N - Bt->S) + (size_t)(t - Bt->S)) * J->nlo, C3);
        }
    }
}

/* The reverse process every batch runs; a batch adds its trajectory hook, its context and its progress. */
static void prepare_sampler(tr_job *J) {
    J->sampler = (dd_sampler){.sched = &J->dd, .sampler = J->p.sampler, .var_kind = J->p.var_kind, .guidance_form = J->p.form,
                              .ddim_eta = J->p.ddim_eta, .ddim_steps = J->p.ddim_steps, .eps = eps_of,
                              .guide = (J->p.spg && !J->p.ilvr) || J->p.clsg ? guide : NULL};
}

/* Translates items it[0..B) at N (S its structure bound) into y[B][per], stats[B], traj[B][ntraj][per]. */
static int translate_batch(tr_job *J, const item *it, int B, int N, int S, ts_progress *pr, long *done, const char *extra,
                           float *y, item_stats *stats, float *traj, ts_err *err) {
    tr_batch Bt = {.J = J, .B = B, .N = N, .S = S < N ? S : N, .it = it, .traj = traj, .eps_held_t = -1};
    size_t per = J->per, nref = J->p.chain ? (size_t)(N - Bt.S) : 2;
    Bt.ref_lo = malloc(((size_t)B * nref * J->nlo + 1) * sizeof(float));
    Bt.g1 = malloc((size_t)B * per * sizeof(float));
    Bt.work = malloc((3 * J->nlo + per) * sizeof(float));
    int x0_guide = J->p.cls_x0 && J->p.clsg;
    Bt.eps = x0_guide ? malloc((size_t)B * per * sizeof(float)) : NULL, Bt.x0 = x0_guide ? malloc((size_t)B * per * sizeof(float)) : NULL;
    if (J->p.mirror_avg)
        Bt.mirror_out = malloc((size_t)B * per * sizeof(float)), Bt.mirror_work = malloc(dd_mirror_work_size(&J->model, B, J->ps.R) * sizeof(float));
    Bt.sum_cls = calloc((size_t)B, sizeof(double)), Bt.sum_str = calloc((size_t)B, sizeof(double));
    Bt.n_cls = calloc((size_t)B, sizeof(long)), Bt.n_str = calloc((size_t)B, sizeof(long));
    ts_rng *rngs = malloc((size_t)B * sizeof *rngs);
    int rc = TS_OK;
    if (J->p.cfg) Bt.cfg_in = malloc(2 * (size_t)B * per * sizeof(float));
    if (!Bt.ref_lo || !Bt.g1 || !Bt.work || (x0_guide && (!Bt.eps || !Bt.x0)) || (J->p.mirror_avg && (!Bt.mirror_out || !Bt.mirror_work)) || (J->p.cfg && !Bt.cfg_in) || !Bt.sum_cls || !Bt.sum_str || !Bt.n_cls || !Bt.n_str || !rngs)
        rc = ts_fail(err, TS_EINTERNAL, "out of memory for a batch of %d shapes at N = %d", B, N);
    if (!rc) {
        for (int b = 0; b < B; b++) rng_stream(&rngs[b], J->p.seed, item_stream(J, &it[b], N));
        forward(&Bt, y, rngs);
        if (traj) /* N below a trajectory t: y_t is the input there */
            for (int k = 0; k < J->p.ntraj; k++)
                for (int b = 0; b < B; b++)
                    memcpy(traj + ((size_t)b * J->p.ntraj + k) * per, J->ps.planes + (size_t)it[b].shape * per, per * sizeof(float));
        dd_sampler s = J->sampler;
        s.after_step = traj || (J->p.ilvr && J->p.spg) ? after_step : NULL;
        s.ctx = &Bt, s.progress = pr, s.progress_done = done, s.progress_extra = extra;
        if (J->mcfg.self_condition) dd_selfcond_reset(&J->sc); /* new trajectories: no estimate yet */
        if (N > 0) rc = dd_sample(&s, y, B, per, N - 1, rngs, err);
    }
    /* the numbers of each finished item */
    double *pt = calloc((size_t)B, sizeof *pt), *pj = calloc((size_t)B, sizeof *pj);
    if (!rc && (!pt || !pj)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc && J->has_cls) {
        t4 in = {y, images_of(B, J->ccfg.cross), J->ccfg.u.in_channels, J->ps.R, J->ps.R};
        if (dd_classifier_prob(&J->cls, in, 0, J->target_label, pt)) rc = nn_out_of_memory(err, "the classifier's final probability");
    }
    if (!rc && J->has_judge) {
        t4 in = {y, images_of(B, J->jcfg.cross), J->jcfg.u.in_channels, J->ps.R, J->ps.R};
        if (dd_classifier_prob(&J->judge, in, 0, J->judge_label, pj)) rc = nn_out_of_memory(err, "the judge's final probability");
    }
    for (int b = 0; !rc && b < B; b++) {
        float *ref = Bt.work + 2 * J->nlo + per; /* down(f0) */
        dd_lowpass_down(&J->lp, J->ps.planes + (size_t)it[b].shape * per, ref, 3 * (size_t)J->ps.C);
        double l = dd_structure_loss(&J->lp, y + (size_t)b * per, ref, 3 * (size_t)J->ps.C, DD_REDUCE_MEAN, Bt.g1, Bt.work);
        stats[b] = (item_stats){N, Bt.S, Bt.n_cls[b] ? Bt.sum_cls[b] / Bt.n_cls[b] : 0, Bt.n_str[b] ? Bt.sum_str[b] / Bt.n_str[b] : 0,
                                J->has_cls ? pt[b] : NAN, J->has_judge ? pj[b] : NAN, sqrt(l), it[b].attempt};
        for (size_t i = 0; i < per; i++)
            if (!isfinite(y[(size_t)b * per + i])) {
                rc = ts_fail(err, TS_EINTERNAL, "shape %s: the translation is not finite", J->ps.ids[it[b].shape]);
                break;
            }
    }
    free(pt), free(pj);
    free(Bt.ref_lo), free(Bt.g1), free(Bt.work), free(Bt.eps), free(Bt.x0), free(Bt.mirror_out), free(Bt.mirror_work), free(Bt.cfg_in), free(Bt.sum_cls), free(Bt.sum_str), free(Bt.n_cls), free(Bt.n_str), free(rngs);
    return rc;
}

/* ---- finished items: recorded one file each in the partial output ---- */

static void done_path(const char *part, size_t i, char *out, size_t cap) { snprintf(out, cap, "%s/.done/%06zu.bin", part, i); }

static size_t record_size(const tr_job *J) { return (J->per * (1 + (size_t)J->p.ntraj)) * sizeof(float) + sizeof(item_stats); }

static int record_item(const tr_job *J, const char *part, size_t i, const float *y, const float *traj, const item_stats *st, ts_err *err) {
    size_t n = record_size(J);
    char *buf = malloc(n), p[PATH_MAX + 64];
    if (!buf) return ts_fail(err, TS_EINTERNAL, "out of memory");
    memcpy(buf, y, J->per * sizeof(float));
    if (J->p.ntraj) memcpy(buf + J->per * sizeof(float), traj, J->per * (size_t)J->p.ntraj * sizeof(float));
    memcpy(buf + n - sizeof *st, st, sizeof *st);
    done_path(part, i, p, sizeof p);
    int rc = fs_write_atomic(p, buf, n, err);
    free(buf);
    return rc;
}

/* 1 when item i was finished by an earlier run (its record read into y, traj, st) */
static int load_item(const tr_job *J, const char *part, size_t i, float *y, float *traj, item_stats *st) {
    char p[PATH_MAX + 64], *buf = NULL;
    size_t n = 0;
    ts_err e = {0};
    done_path(part, i, p, sizeof p);
    if (!fs_exists(p) || fs_read_all(p, record_size(J) + 1, &buf, &n, &e) || n != record_size(J)) { free(buf); return 0; }
    memcpy(y, buf, J->per * sizeof(float));
    if (J->p.ntraj) memcpy(traj, buf + J->per * sizeof(float), J->per * (size_t)J->p.ntraj * sizeof(float));
    memcpy(st, buf + n - sizeof *st, sizeof *st);
    free(buf);
    return 1;
}

/* ---- the outputs ---- */

static void denormalize(const tr_job *J, float *x, size_t count) { planes_denormalize(x, count, J->ps.C, J->ps.R, J->lo, J->hi); }

static int write_triplanes(const tr_job *J, const char *part, float *y, ts_err *err) {
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/triplanes.h5", part);
    size_t n = J->nitems;
    char **ids = calloc(n + 1, sizeof *ids), **src = calloc(n + 1, sizeof *src), **doms = calloc(n + 1, sizeof *doms),
         **splits = calloc(n + 1, sizeof *splits);
    int rc = !ids || !src || !doms || !splits ? ts_fail(err, TS_EINTERNAL, "out of memory") : TS_OK;
    for (size_t i = 0; !rc && i < n; i++) {
        const char *sid = J->ps.ids[J->items[i].shape];
        ids[i] = malloc(strlen(sid) + 16);
        if (!ids[i]) { rc = ts_fail(err, TS_EINTERNAL, "out of memory"); break; }
        item_id(J, i, ids[i], strlen(sid) + 16);
        src[i] = (char *)sid, doms[i] = (char *)J->target, splits[i] = J->ps.splits[J->items[i].shape];
    }
    for (size_t i = 0; i < n; i++) /* a kept result is raw already */
        if (!J->items[i].kept) denormalize(J, y + i * J->per, 1);
    h5file f;
    if (!rc) rc = h5_create(&f, p, err);
    if (!rc) {
        planeset meta = J->ps;
        meta.N = n, meta.ids = ids, meta.domains = doms, meta.splits = splits;
        rc = planeset_create_planes(&f, n, J->ps.C, J->ps.R, err);
        if (!rc) rc = h5_write_rows(&f, "planes", 0, n, y, err);
        if (!rc) rc = planeset_write_meta(&f, &meta, err);
        if (!rc) rc = h5_write_strings(&f, "source_ids", (const char *const *)src, n, err);
        nn_arena da;
        if (!rc && !(rc = planeset_load_decoder(&da, J->planes_path, &J->ps, err))) {
            rc = planeset_write_decoder(&f, &da, da.total, err);
            arena_free(&da);
        }
        h5_close(&f);
    }
    if (ids) h5_free_strings(ids, n);
    free(src), free(doms), free(splits);
    return rc;
}

static int write_trajectory(const tr_job *J, const char *part, float *traj, ts_err *err) {
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/trajectory.h5", part);
    size_t n = J->nitems * (size_t)J->p.ntraj;
    denormalize(J, traj, n);
    h5file f;
    int rc = h5_create(&f, p, err);
    if (rc) return rc;
    size_t dims[6] = {J->nitems, (size_t)J->p.ntraj, 3, (size_t)J->ps.C, (size_t)J->ps.R, (size_t)J->ps.R}, tn = (size_t)J->p.ntraj;
    rc = h5_write_f32(&f, "planes", traj, 6, dims, err);
    if (!rc) rc = h5_write_i32(&f, "t", J->p.traj, 1, &tn, err);
    h5_close(&f);
    return rc;
}

static int write_table(const tr_job *J, const char *part, const item_stats *st, ts_err *err) {
    char p[PATH_MAX + 32];
    snprintf(p, sizeof p, "%s/per_shape.tsv", part);
    fs_atomic fa;
    int rc = fs_atomic_open(&fa, p, err);
    if (rc) return rc;
    fprintf(fa.f, "id\tsource_id\tsample\tdomain\tN\tS\tcls_rms_over_sqrt_beta\tstr_rms_over_sqrt_beta\tp_target\tp_judge\tlowpass_rms\tattempt\n");
    for (size_t i = 0; i < J->nitems; i++) {
        const char *sid = J->ps.ids[J->items[i].shape];
        char id[160];
        item_id(J, i, id, sizeof id);
        fprintf(fa.f, "%s\t%s\t%d\t%s\t%d\t%d\t%.6g\t%.6g\t%.6g\t%.6g\t%.6g\t%d\n", id, sid, J->items[i].k, J->target, (int)st[i].N, (int)st[i].S,
                st[i].rms_cls, st[i].rms_str, st[i].p_target, st[i].p_judge, st[i].lowpass_rms, st[i].attempt);
    }
    return fs_atomic_commit(&fa, err);
}

static void summarise(const tr_job *J, stage_ctx *ctx, const item_stats *st) {
    double m[6] = {0};
    for (size_t i = 0; i < J->nitems; i++) {
        m[0] += st[i].p_target, m[1] += st[i].lowpass_rms, m[2] += st[i].rms_cls, m[3] += st[i].rms_str, m[4] += st[i].N;
        m[5] += st[i].p_judge;
    }
    double n = (double)J->nitems;
    if (J->has_cls) metrics_num(&ctx->metrics, "p_target_mean", m[0] / n);
    if (J->has_judge) metrics_num(&ctx->metrics, "p_judge_mean", m[5] / n);
    metrics_num(&ctx->metrics, "lowpass_rms_mean", m[1] / n);
    metrics_num(&ctx->metrics, "cls_rms_over_sqrt_beta_mean", m[2] / n);
    metrics_num(&ctx->metrics, "str_rms_over_sqrt_beta_mean", m[3] / n);
    metrics_num(&ctx->metrics, "N_mean", m[4] / n);
    metrics_int(&ctx->metrics, "shapes", (long long)J->nitems);
    if (J->prev.n) {
        metrics_int(&ctx->metrics, "kept", (long long)J->prev.kept);
        metrics_int(&ctx->metrics, "retried", (long long)(J->nitems - J->prev.kept));
    }
    metrics_int(&ctx->metrics, "model_forwards", J->model_forwards);
    metrics_str(&ctx->metrics, "source_domain", J->source);
    metrics_str(&ctx->metrics, "target_domain", J->target);
    printf("translate: %zu %s -> %s, mean N %.0f, ||F(y0) - F(f0)|| rms %.4f", J->nitems, J->source, J->target, m[4] / n, m[1] / n);
    if (J->has_cls) printf(", classifier p(target) %.3f", m[0] / n);
    if (J->has_judge) printf(", judge p(target) %.3f", m[5] / n);
    if (J->prev.n) printf(", a retry: %zu kept, %zu translated again", J->prev.kept, J->nitems - J->prev.kept);
    printf("\n");
}

/* ---- the run ---- */

/* Every item not yet recorded, in batches; N auto: each grid N on the items no earlier N satisfied. */
static int translate_all(tr_job *J, const char *part, float *y, float *traj, item_stats *st, ts_err *err) {
    size_t per = J->per, *todo = malloc((J->nitems + 1) * sizeof *todo), ntodo = 0;
    item *batch = malloc((size_t)J->p.batch_size * sizeof *batch);
    if (!todo || !batch) { free(todo), free(batch); return ts_fail(err, TS_EINTERNAL, "out of memory"); }
    size_t kept = J->prev.kept;
    for (size_t i = 0; i < J->nitems; i++) {
        if (J->items[i].kept) { /* a retry keeps this one's previous result and numbers */
            memcpy(y + i * per, J->prev.planes + i * per, per * sizeof *y);
            st[i] = J->prev.rows[i];
        } else if (!load_item(J, part, i, y + i * per, traj ? traj + i * per * J->p.ntraj : NULL, &st[i]))
            todo[ntodo++] = i;
    }
    if (J->prev.n) fprintf(stderr, "trishift-translate: a retry: %zu of %zu results judged valid are kept, %zu translated again\n", kept, J->nitems, J->nitems - kept);
    if (ntodo + kept < J->nitems) fprintf(stderr, "trishift-translate: %zu of %zu shapes done earlier\n", J->nitems - kept - ntodo, J->nitems);
    int ngrid = J->p.automatic ? J->p.ngrid : 1, B = J->p.batch_size, rc = TS_OK;
    /* progress in batch steps (at most: N auto stops early for shapes the judge accepts) */
    long steps_each = 0, done = 0, batches = (long)((ntodo + (size_t)B - 1) / (size_t)B);
    for (int g = 0; g < ngrid; g++) steps_each += J->p.automatic ? J->p.grid[g] : J->p.N;
    ts_progress pr;
    progress_begin(&pr, J->progress_mode, "translate", "step", batches * steps_each);
    char extra[64];
    for (int g = 0; g < ngrid && !rc && ntodo; g++) {
        int N = J->p.automatic ? J->p.grid[g] : J->p.N, Sb = J->p.automatic ? (int)lround(J->p.s_fraction * N) : J->p.S;
        size_t keep = 0;
        for (size_t s0 = 0; s0 < ntodo && !rc; s0 += (size_t)B) {
            int b = ntodo - s0 < (size_t)B ? (int)(ntodo - s0) : B;
            for (int k = 0; k < b; k++) batch[k] = J->items[todo[s0 + k]];
            /* a batch's items share one buffer, copied out per item */
            float *yb = malloc((size_t)b * per * sizeof *yb), *tb = J->p.ntraj ? malloc((size_t)b * per * J->p.ntraj * sizeof *tb) : NULL;
            item_stats *sb = malloc((size_t)b * sizeof *sb);
            if (!yb || !sb || (J->p.ntraj && !tb)) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
            snprintf(extra, sizeof extra, "shapes=%zu/%zu N=%d", s0 + (size_t)b, ntodo, N);
            if (!rc) rc = translate_batch(J, batch, b, N, Sb, &pr, &done, extra, yb, sb, tb, err);
            for (int k = 0; !rc && k < b; k++) {
                size_t i = todo[s0 + k];
                int accept = !J->p.automatic || g == ngrid - 1 || sb[k].p_judge >= J->p.confidence;
                if (!accept) { todo[keep++] = i; continue; }
                memcpy(y + i * per, yb + (size_t)k * per, per * sizeof *y);
                if (tb) memcpy(traj + i * per * J->p.ntraj, tb + (size_t)k * per * J->p.ntraj, per * J->p.ntraj * sizeof *tb);
                st[i] = sb[k];
                rc = record_item(J, part, i, yb + (size_t)k * per, tb ? tb + (size_t)k * per * J->p.ntraj : NULL, &sb[k], err);
            }
            free(yb), free(tb), free(sb);
            if (!rc) ts_kill_point("translate.batch"); /* the resume test: killed with whole batches recorded */
        }
        ntodo = keep;
    }
    if (!rc) progress_end(&pr, NULL);
    free(todo), free(batch);
    return rc;
}

static void job_free(tr_job *J) {
    planeset_free(&J->ps);
    free(J->lo), free(J->hi), free(J->items), free(J->model_labels), free(J->sc_est);
    dd_selfcond_free(&J->sc);
    unet_free(&J->model);
    if (J->has_cls) unet_free(&J->cls);
    if (J->has_judge) unet_free(&J->judge);
    dd_schedule_free(&J->dd);
    prev_free(&J->prev);
}

static int run(stage_ctx *ctx, ts_err *err) {
    tr_job J;
    memset(&J, 0, sizeof J);
    int rc = setup(&J, ctx, err);
    J.progress_mode = ctx->progress;
    if (!rc) prepare_sampler(&J);
    J.no_eps_reuse = getenv("TS_NO_EPS_REUSE") != NULL;
    nn_set_threads(ctx->threads);
    const char *out = stage_out(ctx, "triplanes");
    char part[PATH_MAX], dd[PATH_MAX + 16];
    int resumed = 0;
    if (!rc) rc = stage_out_dir_begin(out, ctx->resume, part, sizeof part, &resumed, err);
    snprintf(dd, sizeof dd, "%s/.done", part);
    if (!rc) rc = fs_mkdir_p(dd, err);
    float *y = rc ? NULL : malloc((J.nitems * J.per + 1) * sizeof *y);
    float *traj = rc || !J.p.ntraj ? NULL : malloc((J.nitems * J.per * J.p.ntraj + 1) * sizeof *traj);
    item_stats *st = rc ? NULL : calloc(J.nitems + 1, sizeof *st);
    if (!rc && (!y || !st || (J.p.ntraj && !traj))) rc = ts_fail(err, TS_EINTERNAL, "out of memory for %zu translations", J.nitems);
    if (!rc) rc = translate_all(&J, part, y, traj, st, err);
    if (!rc) rc = write_table(&J, part, st, err);
    if (!rc && J.p.ntraj) rc = write_trajectory(&J, part, traj, err);
    if (!rc) rc = write_triplanes(&J, part, y, err);
    if (!rc) rc = fs_rm_rf(dd, err);
    if (!rc) rc = stage_out_dir_commit(out, part, err);
    if (!rc) summarise(&J, ctx, st);
    free(y), free(traj), free(st);
    job_free(&J);
    return rc;
}

STAGE_MAIN("trishift-translate", run)
