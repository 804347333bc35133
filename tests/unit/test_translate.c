/* classify and translate as a user runs them, on small plane sets written
 * here: two domains told apart by the classifier; the guidance hook of the
 * sampler with a zero gradient is plain DDPM bit for bit; N = 0 gives the
 * input back through the normalization's inverse; structure guidance lowers
 * ||F(y0) - F(f0)|| against no_spg and classifier guidance raises the
 * target probability against no_cls; SIGKILL resumes to the same bytes for
 * classify and translate; mismatched inputs are refused naming both. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "core/tsv.h"
#include "diffusion/sample.h"
#include "diffusion/schedule.h"
#include "nn/arena.h"
#include "nn/h5.h"
#include "nn/mlp.h"
#include "nn/modelcfg.h"
#include "nn/planeset.h"
#include "testhelp.h"
#include "teststage.h"

static char D[64] = "/tmp/ts-translate-XXXXXX";
static const char *BIN = "bin";
enum { C = 2, R = 8 };
static long g_nan_at = -1; /* make_planes puts a NaN there when >= 0 */

/* n triplanes of smooth waves; domain "wide" has a broad bump in the middle
 * of every plane, "thin" none; splits alternate train/test by pairs.
 * Statistics lo = -2, hi = 2 per channel and a random decoder (M 8, hidden 16). */
static void make_planes(const char *dir, int n, uint64_t seed, float lo_value) {
    ts_err e = {0};
    fs_mkdir_p(dir, &e);
    char p[512];
    snprintf(p, sizeof p, "%s/planes.h5", dir);
    size_t per = 3 * (size_t)C * R * R;
    float *x = malloc((size_t)n * per * sizeof *x);
    ts_rng r;
    rng_seed(&r, seed);
    for (int s = 0; s < n; s++)
        for (int q = 0; q < 3 * C; q++) {
            double a = rng_range(&r, 0.1, 0.25), fu = rng_range(&r, 0.5, 1.5), ph = rng_range(&r, 0, 6.28);
            for (int i = 0; i < R; i++)
                for (int j = 0; j < R; j++) {
                    double bump = s % 2 ? 0 : 0.5 * exp(-((i - 3.5) * (i - 3.5) + (j - 3.5) * (j - 3.5)) / 6.0);
                    x[(size_t)s * per + ((size_t)q * R + i) * R + j] = (float)(a * sin(fu * (i + j) * 6.28 / R + ph) + bump - 0.2);
                }
        }
    if (g_nan_at >= 0 && (size_t)g_nan_at < (size_t)n * per) x[g_nan_at] = NAN;
    h5file f;
    h5_create(&f, p, &e);
    planeset_create_planes(&f, (size_t)n, C, R, &e);
    h5_write_rows(&f, "planes", 0, (size_t)n, x, &e);
    char **ids = calloc((size_t)n, sizeof *ids), **doms = calloc((size_t)n, sizeof *doms), **splits = calloc((size_t)n, sizeof *splits);
    for (int s = 0; s < n; s++) {
        ids[s] = malloc(16);
        snprintf(ids[s], 16, "s%03d", s);
        doms[s] = s % 2 ? "thin" : "wide";
        splits[s] = (s / 2) % 3 == 2 ? "test" : "train";
    }
    planeset meta = {.N = (size_t)n, .C = C, .R = R, .ids = ids, .domains = doms, .splits = splits, .M = 8, .H = 16, .bound = 0.55};
    planeset_write_meta(&f, &meta, &e);
    float lo[C], hi[C];
    for (int c = 0; c < C; c++) lo[c] = lo_value, hi[c] = 2;
    size_t dc = C;
    h5_write_f32(&f, "stats/lo", lo, 1, &dc, &e);
    h5_write_f32(&f, "stats/hi", hi, 1, &dc, &e);
    decoder d;
    decoder_build(&d, C, R, 8, 16, 5, &e);
    planeset_write_decoder(&f, d.a, d.a->total, &e);
    decoder_free(&d);
    h5_close(&f);
    if (e.msg[0]) printf("  make_planes: %s\n", e.msg);
    for (int s = 0; s < n; s++) free(ids[s]);
    free(ids), free(doms), free(splits), free(x);
}

static double tsv_mean(const char *path, const char *col) {
    tsv_table t;
    ts_err e = {0};
    if (tsv_read(&t, path, &e)) return NAN;
    int c = tsv_col(&t, col);
    double s = 0;
    for (size_t i = 0; c >= 0 && i < t.nrows; i++) s += atof(t.rows[i][c]);
    double m = c >= 0 && t.nrows ? s / (double)t.nrows : NAN;
    tsv_free(&t);
    return m;
}

static char *slurp(const char *path) {
    char *d = NULL;
    size_t n = 0;
    ts_err e = {0};
    fs_read_all(path, 1 << 22, &d, &n, &e);
    return d;
}

/* a file of the test's folder D: read whole (NULL when missing), or whether it is there */
static char *slurp_in(const char *name) {
    char p[300];
    snprintf(p, sizeof p, "%s/%s", D, name);
    return slurp(p);
}

static int exists_in(const char *name) {
    char p[300];
    snprintf(p, sizeof p, "%s/%s", D, name);
    return fs_exists(p);
}

#define TINY "--param model_channels=32 --param channel_mult=1,1 --param num_res_blocks=1 --param attention_resolutions=4 --param num_head_channels=32"

static void test_classify(void) {
    int rc = sh("%s/trishift-classify --in planes=%s/p --out classifier=%s/cls " TINY " --param diffusion_steps=1000 --param steps=300 "
                "--param batch_size=8 --param lr=0.002 --param ema_rate=0.9 --param eval_draws=4 --threads 2 --progress none >%s/cls.log 2>&1",
                BIN, D, D, D);
    char p[300];
    snprintf(p, sizeof p, "%s/cls/accuracy.tsv", D);
    tsv_table t;
    ts_err e = {0};
    double acc0 = -1, acc_hi = -1;
    if (rc == 0 && !tsv_read(&t, p, &e)) {
        if (t.nrows) acc0 = atof(t.rows[0][tsv_col(&t, "accuracy")]), acc_hi = atof(t.rows[t.nrows - 1][tsv_col(&t, "accuracy")]);
        tsv_free(&t);
    }
    printf("  classifier: held-out accuracy %.3f at t < 100 (T 1000), %.3f in the last bucket\n", acc0, acc_hi);
    CHECK("classify: a trivially separable pair of domains, held-out accuracy >= 0.95 at small t", rc == 0 && acc0 >= 0.95, "rc %d, accuracy %.3f",
          rc, acc0);
    snprintf(p, sizeof p, "%s/cls/classifier.h5", D);
    h5file f;
    char *cfg = NULL;
    int ok = !h5_open_read(&f, p, &e) && h5_exists(&f, "ema/out.2.c_proj.weight") && !h5_get_attr(&f, "config", &cfg, &e);
    h5_close(&f);
    CHECK("classify: classifier.h5 has the EncoderUNet's attention pool and the domains in label order",
          ok && cfg && strstr(cfg, "domains: [wide, thin]") && strstr(cfg, "kind: classifier"), "%s", cfg ? cfg : e.msg);
    free(cfg);
    char *png = slurp_in("cls/accuracy.png");
    CHECK("classify: accuracy.png is a PNG", png && !memcmp(png, "\x89PNG", 4), "missing");
    free(png);
    /* resume: SIGKILL after step 25 (checkpoint at 20), resumed, equals the uninterrupted run */
    const char *args = TINY " --param diffusion_steps=1000 --param steps=40 --param batch_size=4 --param checkpoint_every=10 --param eval_draws=1";
    rc = sh("%s/trishift-classify --in planes=%s/p --out classifier=%s/c1 %s --progress none >/dev/null 2>&1", BIN, D, D, args);
    int k = sh("TS_KILL_AT=classify.step:25 %s/trishift-classify --in planes=%s/p --out classifier=%s/c2 %s --progress none >/dev/null 2>&1", BIN, D,
               D, args);
    int r2 = sh("%s/trishift-classify --in planes=%s/p --out classifier=%s/c2 %s --resume --progress none >/dev/null 2>&1", BIN, D, D, args);
    char a[300], b[300];
    snprintf(a, sizeof a, "%s/c1/classifier.h5", D);
    snprintf(b, sizeof b, "%s/c2/classifier.h5", D);
    CHECK("classify: SIGKILL at step 25, resumed: classifier.h5 equals the uninterrupted run's, bit for bit", rc == 0 && k == 137 && r2 == 0 && same_file(a, b),
          "rc %d, kill %d, resume %d", rc, k, r2);
    /* killed while measuring the held-out accuracy: the resume trains nothing more and ends with the same bytes */
    const char *args45 = TINY " --param diffusion_steps=1000 --param steps=45 --param batch_size=4 --param checkpoint_every=10 --param eval_draws=1";
    rc = sh("%s/trishift-classify --in planes=%s/p --out classifier=%s/c4 %s --progress none >/dev/null 2>&1", BIN, D, D, args45);
    k = sh("TS_KILL_AT=classify.eval:2 %s/trishift-classify --in planes=%s/p --out classifier=%s/c3 %s --progress none >/dev/null 2>&1", BIN, D, D, args45);
    r2 = sh("%s/trishift-classify --in planes=%s/p --out classifier=%s/c3 %s --resume --metrics %s/c3.yaml --progress none >/dev/null 2>&1", BIN, D, D,
            args45, D);
    snprintf(a, sizeof a, "%s/c4/classifier.h5", D);
    snprintf(b, sizeof b, "%s/c3/classifier.h5", D);
    char *met = slurp_in("c3.yaml");
    CHECK("classify: SIGKILL while measuring, resumed: no step trained again, the same bytes",
          rc == 0 && k == 137 && r2 == 0 && same_file(a, b) && met && strstr(met, "steps_per_s: 0\n"), "kill %d, resume %d, %s", k, r2,
          met ? met : "no metrics");
    free(met);
    /* one NaN in the planes: refused naming the shape, nothing published */
    char nanp[300];
    snprintf(nanp, sizeof nanp, "%s/nan", D);
    g_nan_at = 3 * 3 * C * R * R + 17; /* a value of shape s003 */
    make_planes(nanp, 6, 1, -2);
    g_nan_at = -1;
    rc = sh("%s/trishift-classify --in planes=%s/nan --out classifier=%s/cnan %s --progress none >%s/cnan.log 2>&1", BIN, D, D, args, D);
    char *nlog = slurp_in("cnan.log");
    CHECK("classify: a NaN in the planes is refused (exit 2) naming the file and the shape, nothing published",
          rc == 2 && nlog && strstr(nlog, "non-finite") && strstr(nlog, "s003") && !exists_in("cnan"), "rc %d: %s", rc, nlog ? nlog : "");
    free(nlog);
    rc = sh("%s/trishift-classify --in planes=%s/p --out classifier=%s/c3 %s --param domains=wide --progress none >%s/c3.log 2>&1", BIN, D, D, args, D);
    char *log = slurp_in("c3.log");
    CHECK("classify: one domain is refused (exit 2) naming the domains there are", rc == 2 && log && strstr(log, "wide") && strstr(log, "thin"),
          "rc %d: %s", rc, log ? log : "");
    free(log);
}

/* more training shapes from a second planes file: they train, the held-out
 * accuracy stays on the first file's test split; planes of other statistics
 * are refused naming both files */
static void test_classify_extra(void) {
    char more[300];
    snprintf(more, sizeof more, "%s/more", D);
    make_planes(more, 12, 7, -2); /* 8 train, 4 test; p: 16 train, 8 test */
    const char *args = TINY " --param diffusion_steps=1000 --param steps=40 --param batch_size=4 --param eval_draws=1";
    int rc = sh("%s/trishift-classify --in planes=%s/p --in extra=%s --out classifier=%s/cx %s --metrics %s/cx.yaml --progress none >%s/cx.log 2>&1",
                BIN, D, more, D, args, D, D);
    char *met = slurp_in("cx.yaml");
    CHECK("classify: extra planes train (16 + 8 shapes); the held-out accuracy is measured on the planes' own 8 test shapes only",
          rc == 0 && met && strstr(met, "\nshapes: 24\n") && strstr(met, "\neval_shapes: 8\n"), "rc %d: %s", rc, met ? met : "no metrics");
    free(met);
    rc = sh("%s/trishift-classify --in planes=%s/p --in extra=%s/q --out classifier=%s/cq %s --progress none >%s/cq.log 2>&1", BIN, D, D, D, args, D);
    char *log = slurp_in("cq.log");
    CHECK("classify: extra planes of other statistics are refused (exit 2) naming both files, nothing published",
          rc == 2 && log && strstr(log, "/q/planes.h5") && strstr(log, "/p/planes.h5") && !exists_in("cq"), "rc %d: %s", rc, log ? log : "");
    free(log);
}

/* ---- the sampler's guidance hook ---- */
typedef struct {
    const dd_schedule *s;
} lin_ctx;
static int lin_eps(void *vc, const float *x, int B, int t, float *eps, ts_err *err) {
    (void)err;
    lin_ctx *c = vc;
    for (int i = 0; i < B * 16; i++) eps[i] = (float)(0.7 * x[i] * c->s->sqrt_1m_abar[t]);
    return TS_OK;
}
static int zero_guide(void *vc, const float *x, int B, int t, float *g, int *active, ts_err *err) {
    (void)vc, (void)x, (void)t, (void)err;
    memset(g, 0, (size_t)B * 16 * sizeof *g);
    *active = 1;
    return TS_OK;
}

static void test_hook(void) {
    dd_schedule s;
    ts_err e = {0};
    dd_schedule_init(&s, 60, &e);
    lin_ctx c = {&s};
    const char *names[4] = {"DDPM, paper form", "DDPM, variance form", "DDIM, paper form", "DDIM, variance form"};
    for (int k = 0; k < 4; k++) {
        float x[2][32];
        ts_rng r[2][2];
        for (int v = 0; v < 2; v++) {
            for (int b = 0; b < 2; b++) {
                rng_stream(&r[v][b], 5, (uint64_t)b);
                for (int i = 0; i < 16; i++) x[v][b * 16 + i] = (float)rng_normal(&r[v][b]);
            }
            dd_sampler sp = {.sched = &s, .sampler = k >= 2, .guidance_form = k % 2, .ddim_eta = 0.5, .ddim_steps = 12, .eps = lin_eps,
                             .guide = v ? zero_guide : NULL, .ctx = &c};
            dd_sample(&sp, x[v], 2, 16, 39, r[v], &e);
        }
        char what[160];
        snprintf(what, sizeof what, "sampler, %s: a zero guidance gradient gives plain sampling bit for bit", names[k]);
        CHECK(what, !memcmp(x[0], x[1], sizeof x[0]), "differ");
    }
    dd_schedule_free(&s);
}

static void read_planes(const char *path, float **x, size_t *n) {
    h5file f;
    ts_err e = {0};
    *x = NULL, *n = 0;
    if (!h5_open_read(&f, path, &e)) {
        h5_read_f32(&f, "planes", x, n, NULL, NULL, &e);
        h5_close(&f);
    }
}

static void test_translate(void) {
    int rc = sh("%s/trishift-train --in planes=%s/p --out model=%s/m " TINY " --param domain=thin --param split=all --param diffusion_steps=1000 "
                "--param steps=200 --param batch_size=4 --param lr=0.002 --param ema_rate=0.9 --threads 2 --progress none >%s/m.log 2>&1",
                BIN, D, D, D);
    CHECK("train: a model of the target domain for translation", rc == 0, "rc %d", rc);
    const char *common = "--param N=60 --param S=20 --param eta_str=0.5 --param filter_factor=2 --param batch_size=3 --threads 2 --progress none";
    char p[300];
    /* N = 0: the input, through the normalization's inverse (x = lo + (y + 1) / 2 (hi - lo) = -2 + 2 (y + 1)) */
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/t0 --param N=0 --progress none "
            ">%s/t0.log 2>&1", BIN, D, D, D, D, D);
    float *in = NULL, *out = NULL;
    size_t nin, nout;
    snprintf(p, sizeof p, "%s/p/planes.h5", D);
    read_planes(p, &in, &nin);
    snprintf(p, sizeof p, "%s/t0/triplanes.h5", D);
    read_planes(p, &out, &nout);
    size_t per = 3 * C * R * R;
    double worst = nout ? 0 : INFINITY;
    /* the source shapes of the test split, domain wide: s004, s010, s016, s022 */
    const int src[4] = {4, 10, 16, 22};
    for (int k = 0; k < 4 && nout == 4 * per; k++)
        for (size_t i = 0; i < per; i++) worst = th_fmax(worst, fabs(out[k * per + i] - (-2.0 + 2.0 * (in[src[k] * per + i] + 1.0))));
    CHECK("translate N = 0: the source planes back, denormalized (within 1e-6)", rc == 0 && worst < 1e-6, "rc %d, error %.3g, %zu values", rc, worst,
          nout);
    free(out);
    /* full, no_spg, no_cls */
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tf %s --param eta_cls=2 "
            ">%s/tf.log 2>&1", BIN, D, D, D, D, common, D);
    rc |= sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/ts %s --param eta_cls=2 --param no_spg=true "
             ">%s/ts.log 2>&1", BIN, D, D, D, D, common, D);
    rc |= sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tc %s --param no_cls=true "
             ">%s/tc.log 2>&1", BIN, D, D, D, D, common, D);
    char a[300], b[300], c[300];
    snprintf(a, sizeof a, "%s/tf/per_shape.tsv", D);
    snprintf(b, sizeof b, "%s/ts/per_shape.tsv", D);
    snprintf(c, sizeof c, "%s/tc/per_shape.tsv", D);
    double lf = tsv_mean(a, "lowpass_rms"), ls = tsv_mean(b, "lowpass_rms"), pf = tsv_mean(a, "p_target"), pc = tsv_mean(c, "p_target");
    printf("  ||F(y0) - F(f0)|| rms: full %.4f, no_spg %.4f; p(target): full %.3f, no_cls %.3f\n", lf, ls, pf, pc);
    CHECK("translate: the three variants run", rc == 0, "rc %d (see %s/tf.log)", rc, D);
    CHECK("translate: structure guidance lowers ||F(y0) - F(f0)|| against no_spg", lf < ls, "%.4f vs %.4f", lf, ls);
    CHECK("translate: classifier guidance raises the target probability against no_cls", pf > pc, "%.3f vs %.3f", pf, pc);
    /* the classifier reading the model's x0 estimate (t 0) instead of y_t */
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tx %s --param eta_cls=2 --param no_spg=true "
            "--param cls_input=x0 >%s/tx.log 2>&1", BIN, D, D, D, D, common, D);
    char x[300];
    snprintf(x, sizeof x, "%s/tx/per_shape.tsv", D);
    double px = rc ? NAN : tsv_mean(x, "p_target");
    printf("  p(target): classifier on the x0 estimate %.3f\n", px);
    CHECK("translate cls_input x0: classifier guidance on the model's x0 estimate raises the target probability against no_cls", rc == 0 && px > pc,
          "rc %d, %.3f vs %.3f (see %s/tx.log)", rc, px, pc, D);
    /* the variance form with the classifier on x0: the guide's model forward at y_t is the sampler's,
     * reused (one forward per step, not two), and the result is that of computing it twice */
    const char *vx = "--param eta_cls=2 --param no_spg=true --param cls_input=x0 --param guidance_form=variance";
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tvx %s %s --metrics %s/tvx.yaml "
            ">%s/tvx.log 2>&1", BIN, D, D, D, D, common, vx, D, D);
    rc |= sh("TS_NO_EPS_REUSE=1 %s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tvn %s %s "
             "--metrics %s/tvn.yaml >%s/tvn.log 2>&1", BIN, D, D, D, D, common, vx, D, D);
    snprintf(x, sizeof x, "%s/tx.yaml", D);
    rc |= sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tx2 %s --param eta_cls=2 "
             "--param no_spg=true --param cls_input=x0 --metrics %s >/dev/null 2>&1", BIN, D, D, D, D, common, x);
    char *mp = slurp_in("tx.yaml"), *mv = slurp_in("tvx.yaml"), *mn = slurp_in("tvn.yaml");
    char ta[300], tb[300];
    snprintf(ta, sizeof ta, "%s/tvx/triplanes.h5", D);
    snprintf(tb, sizeof tb, "%s/tvn/triplanes.h5", D);
    /* 4 sources in batches of 3: 2 batches x 60 steps */
    CHECK("translate cls_input x0: two model forwards per step in the paper form (240), one in the variance form (120), "
          "whose triplanes equal those of computing both (240) byte for byte",
          rc == 0 && mp && strstr(mp, "model_forwards: 240\n") && mv && strstr(mv, "model_forwards: 120\n") && mn && strstr(mn, "model_forwards: 240\n") &&
              same_file(ta, tb),
          "rc %d; paper %s; variance %s; without reuse %s", rc, mp ? strstr(mp, "model_forwards") : "-", mv ? strstr(mv, "model_forwards") : "-",
          mn ? strstr(mn, "model_forwards") : "-");
    free(mp), free(mv), free(mn);
    /* mirror_average: the model's prediction averaged with its mirrored one (the numbers: test_diffusion) in one forward of
     * twice the batch, so the forwards per step stay one */
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --out triplanes=%s/tm %s --param no_cls=true --param mirror_average=true "
            "--metrics %s/tm.yaml >%s/tm.log 2>&1", BIN, D, D, D, common, D, D);
    rc |= sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --out triplanes=%s/tp %s --param no_cls=true --metrics %s/tp.yaml >%s/tp.log 2>&1",
             BIN, D, D, D, common, D, D);
    {
        float *xm = NULL, *xp = NULL;
        size_t nm = 0, np = 0;
        snprintf(ta, sizeof ta, "%s/tm/triplanes.h5", D);
        snprintf(tb, sizeof tb, "%s/tp/triplanes.h5", D);
        read_planes(ta, &xm, &nm), read_planes(tb, &xp, &np);
        double moved = nm == np && nm ? 0 : NAN, size = 0;
        for (size_t i = 0; i < nm && nm == np; i++) moved = th_fmax(moved, fabs(xm[i] - xp[i])), size = th_fmax(size, fabs(xp[i]));
        char *mm = slurp_in("tm.yaml");
        CHECK("translate mirror_average: finite triplanes that differ from the plain model's (by 1e-3 of their size or more), 120 model forwards "
              "(one per step)", rc == 0 && isfinite(moved) && moved > 1e-3 * size && mm && strstr(mm, "model_forwards: 120\n"),
              "rc %d, moved %.3g of %.3g, %s", rc, moved, size, mm ? strstr(mm, "model_forwards") : "-");
        free(mm), free(xm), free(xp);
    }
    double rs = tsv_mean(a, "str_rms_over_sqrt_beta"), rcl = tsv_mean(a, "cls_rms_over_sqrt_beta"), rsn = tsv_mean(b, "str_rms_over_sqrt_beta");
    CHECK("translate: per_shape.tsv records each term's RMS against sqrt(beta) (0 where switched off)", rs > 0 && rcl > 0 && rsn == 0, "%g %g %g", rs,
          rcl, rsn);
    /* resume: SIGKILL with the first batch of 3 recorded, resumed: the bytes of an uninterrupted run */
    int k = sh("TS_KILL_AT=translate.batch:1 %s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tk %s "
               "--param eta_cls=2 >/dev/null 2>&1", BIN, D, D, D, D, common);
    int r2 = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tk %s --param eta_cls=2 --resume "
                ">%s/tk.log 2>&1", BIN, D, D, D, D, common, D);
    snprintf(a, sizeof a, "%s/tf/triplanes.h5", D);
    snprintf(b, sizeof b, "%s/tk/triplanes.h5", D);
    char *log = slurp_in("tk.log");
    CHECK("translate: SIGKILL after the first batch, resumed (skipping it): triplanes.h5 equals the uninterrupted run's",
          k == 137 && r2 == 0 && same_file(a, b) && log && strstr(log, "3 of 4 shapes done earlier"), "kill %d, resume %d: %s", k, r2, log ? log : "");
    free(log);
    /* batch size does not change a shape's result */
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/t1 %s --param eta_cls=2 "
            "--param batch_size=1 >/dev/null 2>&1", BIN, D, D, D, D, common);
    float *x1 = NULL, *x3 = NULL;
    size_t n1, n3;
    snprintf(b, sizeof b, "%s/t1/triplanes.h5", D);
    read_planes(a, &x3, &n3);
    read_planes(b, &x1, &n1);
    double dmax = n1 == n3 && n1 ? 0 : INFINITY;
    for (size_t i = 0; i < n1 && n1 == n3; i++) dmax = th_fmax(dmax, fabs(x1[i] - x3[i]));
    printf("  batch 1 against batch 3: max difference %.3g\n", dmax);
    CHECK("translate: a shape's result does not depend on its batch (batch 1 vs 3 within 1e-4)", rc == 0 && dmax < 1e-4, "rc %d, %.3g", rc, dmax);
    free(x1), free(x3), free(in);
    /* refused: planes normalized otherwise; no classifier for the guidance */
    rc = sh("%s/trishift-translate --in planes=%s/q --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tb --progress none >%s/tb.log 2>&1", BIN,
            D, D, D, D, D);
    log = slurp_in("tb.log");
    CHECK("translate: source planes with other statistics: exit 2 naming the model and the planes",
          rc == 2 && log && strstr(log, "/m/model.h5") && strstr(log, "/q/planes.h5"), "rc %d: %s", rc, log ? log : "");
    free(log);
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --out triplanes=%s/tb2 --param N=50 --progress none >%s/tb2.log 2>&1", BIN, D, D, D, D);
    log = slurp_in("tb2.log");
    CHECK("translate: classifier guidance without a classifier: exit 2 naming the input, no output",
          rc == 2 && log && strstr(log, "input classifier") && !exists_in("tb2"), "rc %d: %s", rc, log ? log : "");
    free(log);
}

/* A retry keeps the results its verdicts call valid byte for byte and translates the rest again with fresh noise. */
static void write_verdicts(const char *name, const char *const *valid) {
    char p[300];
    snprintf(p, sizeof p, "%s/%s", D, name);
    ts_err e = {0};
    fs_mkdir_p(p, &e);
    snprintf(p, sizeof p, "%s/%s/per_shape.tsv", D, name);
    FILE *f = fopen(p, "w");
    if (!f) return;
    static const char *const ids[4] = {"s004", "s010", "s016", "s022"};
    fprintf(f, "id\toutput\tjudged\tvalid\n");
    for (int i = 0; i < 4; i++)
        if (valid[i]) fprintf(f, "%s\t%s\ttarget\t%s\n", ids[i], ids[i], valid[i]);
    fclose(f);
}

/* a retry from D/previous (and D/verdicts unless NULL) refused: exit 2, no output, the log naming must1 (and must2 unless NULL) */
static void check_retry_refused(const char *what, const char *previous, const char *verdicts, const char *must1, const char *must2,
                                const char *common) {
    char vin[128] = "";
    if (verdicts) snprintf(vin, sizeof vin, "--in verdicts=%s/%s", D, verdicts);
    int rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --in previous=%s/%s %s --out triplanes=%s/tn %s "
                ">%s/tn.log 2>&1", BIN, D, D, D, D, previous, vin, D, common, D);
    char *log = slurp_in("tn.log");
    CHECK(what, rc == 2 && log && strstr(log, must1) && (!must2 || strstr(log, must2)) && !exists_in("tn"), "rc %d: %s", rc, log ? log : "");
    free(log);
}

static void test_retry(void) {
    const char *common = "--param N=60 --param S=20 --param eta_str=0.5 --param filter_factor=2 --param batch_size=3 --param eta_cls=2 "
                         "--threads 2 --progress none";
    static const char *const mixed[4] = {"yes", "no", "yes", "no"}, *const all[4] = {"yes", "yes", "yes", "yes"}, *const short3[4] = {"yes", "no", "yes", NULL};
    write_verdicts("v_mixed", mixed), write_verdicts("v_all", all), write_verdicts("v_short", short3);
    /* previous: the full translation of test_translate (tf) */
    int rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --in previous=%s/tf --in verdicts=%s/v_mixed "
                "--out triplanes=%s/tr %s --metrics %s/tr.yaml >%s/tr.log 2>&1", BIN, D, D, D, D, D, D, common, D, D);
    int r2 = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --in previous=%s/tr --in verdicts=%s/v_mixed "
                "--out triplanes=%s/tr3 %s >/dev/null 2>&1", BIN, D, D, D, D, D, D, common);
    int r3 = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --in previous=%s/tf --in verdicts=%s/v_all "
                "--out triplanes=%s/ta %s --metrics %s/ta.yaml >/dev/null 2>&1", BIN, D, D, D, D, D, D, common, D);
    float *xf = NULL, *xr = NULL, *x3 = NULL, *xa = NULL;
    size_t nf = 0, nr = 0, n3 = 0, na = 0, per = 3 * C * R * R;
    char p[300];
    snprintf(p, sizeof p, "%s/tf/triplanes.h5", D), read_planes(p, &xf, &nf);
    snprintf(p, sizeof p, "%s/tr/triplanes.h5", D), read_planes(p, &xr, &nr);
    snprintf(p, sizeof p, "%s/tr3/triplanes.h5", D), read_planes(p, &x3, &n3);
    snprintf(p, sizeof p, "%s/ta/triplanes.h5", D), read_planes(p, &xa, &na);
    int sizes = nf == 4 * per && nr == nf && n3 == nf && na == nf;
    /* kept (s004, s016): the previous floats exactly; retried (s010, s022): moved by more than 1e-3 of their size, finite */
    int kept_exact = sizes, retried_moved = sizes, third_moved = sizes, finite = sizes;
    for (int k = 0; sizes && k < 4; k++) {
        double moved = 0, moved3 = 0, size = 0;
        for (size_t i = 0; i < per; i++) {
            size_t j = (size_t)k * per + i;
            moved = th_fmax(moved, fabs(xr[j] - xf[j])), moved3 = th_fmax(moved3, fabs(x3[j] - xr[j])), size = th_fmax(size, fabs(xf[j]));
            finite &= isfinite(xr[j]) && isfinite(x3[j]);
        }
        if (k % 2 == 0) kept_exact &= !memcmp(xr + (size_t)k * per, xf + (size_t)k * per, per * sizeof *xf) && moved == 0;
        else retried_moved &= moved > 1e-3 * size, third_moved &= moved3 > 1e-3 * size;
    }
    char *met = slurp_in("tr.yaml"), *meta = slurp_in("ta.yaml");
    snprintf(p, sizeof p, "%s/tr/per_shape.tsv", D);
    tsv_table t;
    ts_err e = {0};
    char attempts[16] = "";
    if (!tsv_read(&t, p, &e)) {
        int c = tsv_col(&t, "attempt");
        for (size_t i = 0; c >= 0 && i < t.nrows && i < 4; i++) strcat(attempts, t.rows[i][c]);
        tsv_free(&t);
    }
    CHECK("translate retry: the results judged valid kept bit for bit, the others translated again at the same N with other noise (finite, "
          "moved > 1e-3 of their size), attempts 1 2 1 2, 2 kept and 2 retried in one batch of 60 forwards",
          rc == 0 && kept_exact && retried_moved && finite && !strcmp(attempts, "1212") && met && strstr(met, "kept: 2\n") &&
              strstr(met, "retried: 2\n") && strstr(met, "model_forwards: 60\n"),
          "rc %d sizes %d kept %d moved %d finite %d attempts '%s' (see %s/tr.log)", rc, sizes, kept_exact, retried_moved, finite, attempts, D);
    CHECK("translate retry of a retry: attempt 3 draws noise of its own (moved against attempt 2)", r2 == 0 && third_moved, "rc %d", r2);
    CHECK("translate retry with every result valid: the previous triplanes as they were, no model forward",
          r3 == 0 && sizes && !memcmp(xa, xf, nf * sizeof *xf) && meta && strstr(meta, "model_forwards: 0\n"), "rc %d", r3);
    free(met), free(meta), free(xf), free(xr), free(x3), free(xa);
    /* refused: previous without verdicts; verdicts without a row for s022 or without a valid column;
     * a previous translation of other items (two samples per source: s004~0, ...) */
    check_retry_refused("translate retry: previous without verdicts: exit 2 naming the missing input, no output", "tf", NULL, "input verdicts", NULL,
                        common);
    check_retry_refused("translate retry: verdicts without one of the results: exit 2 naming the file and the result, no output", "tf", "v_short",
                        "v_short/per_shape.tsv", "s022", common);
    snprintf(p, sizeof p, "%s/v_nocol", D);
    fs_mkdir_p(p, &e);
    snprintf(p, sizeof p, "%s/v_nocol/per_shape.tsv", D);
    FILE *f = fopen(p, "w");
    if (f) fprintf(f, "id\toutput\tjudged\ns004\ts004\ttarget\n"), fclose(f);
    check_retry_refused("translate retry: verdicts without a valid column: exit 2 naming the file and the column, no output", "tf", "v_nocol",
                        "v_nocol/per_shape.tsv", "valid", common);
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/t2s --param N=5 --param S=2 "
            "--param filter_factor=2 --param samples_per_input=2 --progress none >/dev/null 2>&1", BIN, D, D, D, D);
    CHECK("translate retry: a translation with two samples per source, for the next check", rc == 0, "rc %d", rc);
    check_retry_refused("translate retry: a previous translation of other items: exit 2 naming its file, no output", "t2s", "v_mixed",
                        "t2s/triplanes.h5", NULL, common);
}

/* the smallest N of the grid whose result a separate judge accepts; DDIM, same_noise and the trajectory */
static void test_variants(void) {
    int rc = sh("%s/trishift-classify --in planes=%s/p --out classifier=%s/judge " TINY " --param diffusion_steps=1000 --param steps=300 "
                "--param batch_size=8 --param lr=0.002 --param ema_rate=0.9 --param eval_draws=1 --param seed=7 --threads 2 --progress none "
                ">/dev/null 2>&1", BIN, D, D);
    const char *base = "--param S=20 --param eta_str=0.5 --param filter_factor=2 --param batch_size=4 --threads 2 --progress none";
    rc |= sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --in judge=%s/judge --out triplanes=%s/ta %s "
             "--param N=auto --param auto_grid=10,30,60 --param auto_confidence=0.9 --param auto_s_fraction=0.3 >%s/ta.log 2>&1",
             BIN, D, D, D, D, D, base, D);
    rc |= sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --in judge=%s/judge --out triplanes=%s/t10 %s "
             "--param N=10 --param S=3 >/dev/null 2>&1", BIN, D, D, D, D, D, base);
    CHECK("translate N auto with a judge: runs", rc == 0, "rc %d (see %s/ta.log)", rc, D);
    char a[300], b[300];
    snprintf(a, sizeof a, "%s/ta/per_shape.tsv", D);
    snprintf(b, sizeof b, "%s/t10/per_shape.tsv", D);
    tsv_table ta, t10;
    ts_err e = {0};
    int ok = !tsv_read(&ta, a, &e) && !tsv_read(&t10, b, &e) && ta.nrows == 4 && t10.nrows == 4, consistent = ok;
    for (size_t i = 0; ok && i < ta.nrows; i++) {
        int N = atoi(ta.rows[i][tsv_col(&ta, "N")]);
        double pj = atof(ta.rows[i][tsv_col(&ta, "p_judge")]), p10 = atof(t10.rows[i][tsv_col(&t10, "p_judge")]);
        printf("  auto: %s took N %d (judge %.3f; at N 10: %.3f)\n", ta.rows[i][0], N, pj, p10);
        /* N 10 chosen exactly when the judge accepts N 10 (same noise streams); a later N is accepted or the last */
        consistent &= (N == 10) == (p10 >= 0.9) && (N == 60 || pj >= 0.9) && (N == 10 || N == 30 || N == 60);
    }
    CHECK("translate N auto: each shape gets the smallest grid N the judge accepts (checked against a fixed N = 10 run)", ok && consistent, "%s",
          e.msg);
    if (ok) tsv_free(&ta), tsv_free(&t10);
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --in judge=%s/cls --out triplanes=%s/tj %s --param N=auto "
            ">%s/tj.log 2>&1", BIN, D, D, D, D, D, base, D);
    char *log = slurp_in("tj.log");
    CHECK("translate: the guiding classifier as the judge is refused (exit 2)", rc == 2 && log && strstr(log, "judge"), "rc %d: %s", rc, log ? log : "");
    free(log);
    /* DDIM on 10 steps, one noise draw for the reference, and the trajectory */
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --in classifier=%s/cls --out triplanes=%s/tv %s --param N=60 --param sampler=ddim "
            "--param steps=10 --param reference=same_noise --param guidance_form=variance --param trajectory=100,40,1 >%s/tv.log 2>&1",
            BIN, D, D, D, D, base, D);
    snprintf(a, sizeof a, "%s/tv/trajectory.h5", D);
    h5file f;
    int rank = 0;
    size_t dims[H5T_MAX_RANK] = {0};
    int *tl = NULL;
    size_t nt = 0;
    float *traj = NULL, *in = NULL;
    size_t ntraj = 0, nin = 0;
    ok = rc == 0 && !h5_open_read(&f, a, &e) && !h5_shape(&f, "planes", &rank, dims, &e) && !h5_read_i32(&f, "t", &tl, &nt, &e) &&
         !h5_read_f32(&f, "planes", &traj, &ntraj, NULL, NULL, &e);
    if (rc == 0) h5_close(&f);
    snprintf(b, sizeof b, "%s/p/planes.h5", D);
    if (ok && !h5_open_read(&f, b, &e)) {
        h5_read_f32(&f, "planes", &in, &nin, NULL, NULL, &e);
        h5_close(&f);
    }
    size_t per = 3 * C * R * R;
    double worst = in ? 0 : INFINITY;
    /* t 100 > N: the source itself (s004 first), denormalized */
    for (size_t i = 0; in && ok && i < per; i++) worst = th_fmax(worst, fabs(traj[i] - (-2.0 + 2.0 * (in[4 * per + i] + 1.0))));
    CHECK("translate (DDIM 10 steps, same_noise, variance form): trajectory.h5 holds [shapes, 3 t, 3, C, R, R], t above N is the source",
          ok && rank == 6 && dims[0] == 4 && dims[1] == 3 && nt == 3 && tl[1] == 40 && worst < 1e-5, "rc %d rank %d %s err %.3g", rc, rank, e.msg, worst);
    free(tl), free(traj), free(in);
}

/* translate with the conditional model mc (and the classifier for p(target)) into D/name: common, then extra */
static int translate_mc(const char *name, const char *common, const char *extra) {
    return sh("%s/trishift-translate --in planes=%s/p --in model=%s/mc --in classifier=%s/cls --out triplanes=%s/%s %s %s >%s/%s.log 2>&1", BIN, D, D, D,
              D, name, common, extra, D, name);
}

/* Classifier-free guidance: a class-conditional model of both domains (train's condition_on), translated
 * with method cfg. At cfg_scale 1 it is the conditional model alone, which sdedit runs on the same model
 * (the target's label, no guidance): the same planes to rounding. A larger scale pushes further toward the
 * target (the classifier's p(target) against scale 0, the unconditional model). Bad setups are refused. */
static void test_cfg(void) {
    int rc = sh("%s/trishift-train --in planes=%s/p --out model=%s/mc " TINY " --param domain=thin --param condition_on=wide,thin --param split=all "
                "--param diffusion_steps=1000 --param steps=400 --param batch_size=4 --param lr=0.002 --param ema_rate=0.9 --threads 2 --progress none "
                ">%s/mc.log 2>&1",
                BIN, D, D, D);
    char p[300], q[300];
    snprintf(p, sizeof p, "%s/mc/model.h5", D);
    h5file f;
    ts_err e = {0};
    float *w = NULL;
    size_t nw = 0, dims[H5T_MAX_RANK] = {0};
    int rank = 0;
    int ok = rc == 0 && !h5_open_read(&f, p, &e);
    if (ok) ok = !h5_read_f32(&f, "ema/label_emb.weight", &w, &nw, &rank, dims, &e), h5_close(&f);
    CHECK("train condition_on wide,thin: a class-conditional model, label_emb.weight [3][128] (two domains and the null label)",
          ok && rank == 2 && dims[0] == 3 && dims[1] == 128, "rc %d, rank %d, %zu x %zu (%s)", rc, rank, dims[0],
          dims[1], e.msg);
    free(w);
    modelcfg m;
    ok = !modelcfg_load(&m, p, &e) && m.nclasses == 2 && !strcmp(m.classes[0], "wide") && !strcmp(m.classes[1], "thin") && m.u.num_classes == 3;
    CHECK("... and its config names the classes in order (wide, thin) and the sampled domain (thin)", ok && !strcmp(m.domains[0], "thin"), "%s", e.msg);
    const char *common = "--param N=60 --param S=20 --param filter_factor=2 --param batch_size=3 --param sampler=ddim --param steps=10 --threads 2 "
                         "--progress none";
    rc = translate_mc("cfg1", common, "--param method=cfg --param cfg_scale=1 --param no_spg=true");
    rc |= translate_mc("cfgsd", common, "--param method=sdedit");
    float *a = NULL, *b = NULL;
    size_t na = 0, nb = 0;
    snprintf(p, sizeof p, "%s/cfg1/triplanes.h5", D);
    snprintf(q, sizeof q, "%s/cfgsd/triplanes.h5", D);
    read_planes(p, &a, &na);
    read_planes(q, &b, &nb);
    double err = na == nb && na ? th_normalized_error(a, b, na) : INFINITY;
    CHECK("translate cfg at cfg_scale 1: the conditional model alone, as sdedit runs it (normalized error < 1e-4)", rc == 0 && err < 1e-4,
          "rc %d, error %.3g", rc, err);
    free(a), free(b);
    rc = translate_mc("cfg0", common, "--param method=cfg --param cfg_scale=0 --param no_spg=true");
    rc |= translate_mc("cfg4", common, "--param method=cfg --param cfg_scale=4 --param no_spg=true");
    snprintf(p, sizeof p, "%s/cfg0/per_shape.tsv", D);
    snprintf(q, sizeof q, "%s/cfg4/per_shape.tsv", D);
    double p0 = tsv_mean(p, "p_target"), p4 = tsv_mean(q, "p_target");
    printf("  cfg: p(target) %.3f at cfg_scale 0 (unconditional), %.3f at 4\n", p0, p4);
    CHECK("translate cfg: cfg_scale 4 moves the translations toward the target (p(target) above the unconditional model's at 0)", rc == 0 && p4 > p0,
          "rc %d: %.3f vs %.3f", rc, p4, p0);
    rc = sh("%s/trishift-translate --in planes=%s/p --in model=%s/m --out triplanes=%s/cfgbad %s --param method=cfg 2>%s/cfgbad.log >/dev/null", BIN, D,
            D, D, common, D);
    snprintf(p, sizeof p, "%s/cfgbad.log", D);
    CHECK("translate cfg with an unconditional model: exit 2, naming condition_on", rc == 2 && file_has(p, "condition_on") && !exists_in("cfgbad"),
          "rc %d", rc);
    rc = sh("%s/trishift-train --in planes=%s/p --out model=%s/mcbad " TINY " --param domain=thin --param condition_on=thin --param steps=2 "
            "--progress none 2>%s/mcbad.log >/dev/null", BIN, D, D, D);
    snprintf(p, sizeof p, "%s/mcbad.log", D);
    CHECK("train condition_on with one domain: exit 2, said so", rc == 2 && file_has(p, "two domains or more"), "rc %d", rc);
    rc = sh("%s/trishift-train --in planes=%s/p --out model=%s/mcbad " TINY " --param domain=round --param condition_on=wide,thin --param steps=2 "
            "--progress none 2>%s/mcbad2.log >/dev/null", BIN, D, D, D);
    snprintf(p, sizeof p, "%s/mcbad2.log", D);
    CHECK("train condition_on without the sampled domain among them: exit 2, naming domain", rc == 2 && file_has(p, "param domain: 'round'"), "rc %d", rc);
}

/* 1 when two triplanes files hold the same planes, 0 when they differ, -1 when one cannot be read */
static int same_planes(const char *a, const char *b) {
    float *x = NULL, *y = NULL;
    size_t nx = 0, ny = 0;
    read_planes(a, &x, &nx);
    read_planes(b, &y, &ny);
    int r = !x || !y ? -1 : nx == ny && !memcmp(x, y, nx * sizeof *x);
    free(x), free(y);
    return r;
}

/* A self-conditioned model (train's self_condition) translates with the classifier's guidance on its
 * x0 estimate (the guide's forward and the step's at one t read the same estimate), and the mirror
 * average, whose forward would need the estimate mirrored too, is refused (exit 2, nothing written). */
static void test_self_conditioned(void) {
    int rc = sh("%s/trishift-train --in planes=%s/p --out model=%s/msc " TINY " --param domain=thin --param split=all --param diffusion_steps=1000 "
                "--param steps=40 --param batch_size=4 --param prediction=x0 --param self_condition=true --threads 2 --progress none >%s/msc.log 2>&1",
                BIN, D, D, D);
    const char *common = "--param N=60 --param S=20 --param eta_str=0.5 --param filter_factor=2 --param batch_size=3 --param cls_input=x0 "
                         "--param sampler=ddim --param steps=10 --threads 2 --progress none";
    int rt = sh("%s/trishift-translate --in planes=%s/p --in model=%s/msc --in classifier=%s/cls --out triplanes=%s/tsc %s >%s/tsc.log 2>&1", BIN, D, D,
                D, D, common, D);
    float *out = NULL;
    size_t nout = 0;
    char p[300];
    snprintf(p, sizeof p, "%s/tsc/triplanes.h5", D);
    if (rt == 0) read_planes(p, &out, &nout);
    int finite = out && nout > 0;
    for (size_t i = 0; finite && i < nout; i++) finite = isfinite(out[i]);
    free(out);
    CHECK("translate: a self-conditioned model translates with the classifier on its x0 estimate (finite planes)", rc == 0 && rt == 0 && finite,
          "train %d, translate %d", rc, rt);
    int rm = sh("%s/trishift-translate --in planes=%s/p --in model=%s/msc --in classifier=%s/cls --out triplanes=%s/tscm %s --param mirror_average=true "
                ">%s/tscm.log 2>&1", BIN, D, D, D, D, common, D);
    char *log = slurp_in("tscm.log");
    snprintf(p, sizeof p, "%s/tscm", D);
    CHECK("translate: mirror_average with a self-conditioned model is refused (exit 2 naming both), nothing written",
          rm == 2 && log && strstr(log, "mirror_average") && strstr(log, "self-conditioned") && !fs_exists(p), "rc %d: %s", rm, log ? log : "");
    free(log);
    /* estimate_input zero: every step reads zeros. One step reads zeros either way (the same bytes); over ten steps the
     * estimates of the steps before change the result */
    const char *one = "--param N=1 --param S=0 --param no_cls=true --param no_spg=true --param batch_size=3 --threads 2 --progress none";
    int r1 = sh("%s/trishift-translate --in planes=%s/p --in model=%s/msc --out triplanes=%s/tsc1 %s >/dev/null 2>&1", BIN, D, D, D, one);
    int r1z = sh("%s/trishift-translate --in planes=%s/p --in model=%s/msc --out triplanes=%s/tsc1z %s --param estimate_input=zero >/dev/null 2>&1", BIN, D,
                 D, D, one);
    int rz = sh("%s/trishift-translate --in planes=%s/p --in model=%s/msc --in classifier=%s/cls --out triplanes=%s/tscz %s --param estimate_input=zero "
                ">/dev/null 2>&1", BIN, D, D, D, D, common);
    char a[300], b[300];
    snprintf(a, sizeof a, "%s/tsc1/triplanes.h5", D);
    snprintf(b, sizeof b, "%s/tsc1z/triplanes.h5", D);
    int same1 = same_planes(a, b);
    snprintf(a, sizeof a, "%s/tsc/triplanes.h5", D);
    snprintf(b, sizeof b, "%s/tscz/triplanes.h5", D);
    int same10 = same_planes(a, b);
    CHECK("translate estimate_input zero: one step is the same planes as with the previous estimate (none yet), ten steps are not",
          r1 == 0 && r1z == 0 && rz == 0 && same1 == 1 && same10 == 0, "rc %d %d %d, one step same %d, ten steps same %d", r1, r1z, rz, same1, same10);
}

int main(void) {
    TEST_BEGIN();
    if (!mkdtemp(D)) { printf("FAIL mkdtemp: cannot make %s\n", D); return 1; }
    if (getenv("BIN")) BIN = getenv("BIN");
    char p[300];
    snprintf(p, sizeof p, "%s/p", D);
    make_planes(p, 24, 1, -2);
    snprintf(p, sizeof p, "%s/q", D);
    make_planes(p, 24, 1, -3);
    test_hook();
    test_classify();
    test_classify_extra();
    test_translate();
    test_cfg();
    test_retry();
    test_variants();
    test_self_conditioned();
    char cmd[128];
    snprintf(cmd, sizeof cmd, "rm -rf %s", D);
    if (th_failed == 0 && system(cmd)) return 1;
    return TEST_END();
}
