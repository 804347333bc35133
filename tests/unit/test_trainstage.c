/* train as a user runs it, on small synthetic plane sets written here:
 * the loss falls in both plane modes; one memorised triplane comes back
 * from pure noise; the model file's names, shapes and config; SIGKILL at
 * several points, each resumed, ends with the uninterrupted run's bytes;
 * inputs that do not fit are refused naming both shapes. */
#include <hdf5.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "core/tsv.h"
#include "diffusion/sample.h"
#include "diffusion/schedule.h"
#include "nn/arena.h"
#include "nn/h5.h"
#include "nn/modelcfg.h"
#include "nn/unet.h"
#include "testhelp.h"
#include "teststage.h"

static char D[64] = "/tmp/ts-train-XXXXXX";
static const char *BIN = "bin";



/* A planes set of n smooth random triplanes (sums of a few waves, within
 * [-0.8, 0.8]); domains alternate between `dom0` and `dom1`. */
static void make_planes(const char *dir, int n, int C, int R, const char *dom0, const char *dom1, uint64_t seed) {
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
            double a = rng_range(&r, 0.2, 0.4), fu = rng_range(&r, 0.5, 2), fv = rng_range(&r, 0.5, 2), ph = rng_range(&r, 0, 6.28);
            for (int i = 0; i < R; i++)
                for (int j = 0; j < R; j++)
                    x[(size_t)s * per + ((size_t)q * R + i) * R + j] = (float)(a * sin(fu * i * 6.28 / R + ph) + a * cos(fv * j * 6.28 / R - ph));
        }
    h5file f;
    h5_create(&f, p, &e);
    size_t dims[5] = {(size_t)n, 3, (size_t)C, (size_t)R, (size_t)R};
    h5_create_f32(&f, "planes", 5, dims, NULL, &e);
    h5_write_rows(&f, "planes", 0, (size_t)n, x, &e);
    char **ids = calloc((size_t)n, sizeof *ids);
    const char **doms = calloc((size_t)n, sizeof *doms), **splits = calloc((size_t)n, sizeof *splits);
    for (int s = 0; s < n; s++) {
        ids[s] = malloc(16);
        snprintf(ids[s], 16, "s%03d", s);
        doms[s] = s % 2 ? dom1 : dom0;
        splits[s] = "train";
    }
    h5_write_strings(&f, "ids", (const char *const *)ids, (size_t)n, &e);
    h5_write_strings(&f, "domains", doms, (size_t)n, &e);
    h5_write_strings(&f, "splits", splits, (size_t)n, &e);
    h5_set_attr_f64(&f, "R", R, &e);
    h5_set_attr_f64(&f, "C", C, &e);
    h5_set_attr_f64(&f, "fourier_features", 8, &e);
    h5_set_attr_f64(&f, "hidden", 16, &e);
    h5_set_attr_f64(&f, "bound", 0.55, &e);
    h5_set_attr(&f, "loss", "l2", &e);
    h5_set_attr(&f, "plane_order", "xy,xz,yz", &e);
    h5_close(&f);
    for (int s = 0; s < n; s++) free(ids[s]);
    free(ids), free(doms), free(splits), free(x);
}

/* mean of the first and last k losses of loss.tsv */
static void loss_ends(const char *dir, int k, double *first, double *last) {
    char p[512];
    snprintf(p, sizeof p, "%s/loss.tsv", dir);
    tsv_table t;
    ts_err e = {0};
    *first = *last = NAN;
    if (tsv_read(&t, p, &e)) return;
    double a = 0, b = 0;
    for (int i = 0; i < k && (size_t)i < t.nrows; i++) a += atof(t.rows[i][1]), b += atof(t.rows[t.nrows - 1 - i][1]);
    *first = a / k, *last = b / k;
    tsv_free(&t);
}

#define TINY "--param model_channels=32 --param channel_mult=1,1 --param num_res_blocks=1 --param attention_resolutions=4 --param num_head_channels=32"

static void test_loss_falls(void) {
    char dir[256];
    snprintf(dir, sizeof dir, "%s/syn", D);
    make_planes(dir, 8, 2, 8, "box", "box", 1);
    const char *modes[] = {"crossplane", "concat"};
    for (int m = 0; m < 2; m++) {
        int rc = sh("%s/trishift-train --in planes=%s/syn --out model=%s/m%d " TINY " --param plane_mode=%s --param diffusion_steps=100 --param steps=150 "
                    "--param batch_size=4 --param lr=0.001 --param ema_rate=0.9 --progress none >%s/m%d.log 2>&1",
                    BIN, D, D, m, modes[m], D, m);
        char out[256], what[160];
        snprintf(out, sizeof out, "%s/m%d", D, m);
        double a, b;
        loss_ends(out, 15, &a, &b);
        printf("  %s: loss %.4f -> %.4f\n", modes[m], a, b);
        snprintf(what, sizeof what, "%s: trains, and the loss falls by half or more", modes[m]);
        CHECK(what, rc == 0 && b < 0.5 * a, "rc %d, loss %.4f -> %.4f", rc, a, b);
        char png[300];
        snprintf(png, sizeof png, "%s/loss.png", out);
        char *data = NULL;
        size_t n = 0;
        ts_err e = {0};
        fs_read_all(png, 1 << 24, &data, &n, &e);
        snprintf(what, sizeof what, "%s: loss.png is a PNG", modes[m]);
        CHECK(what, data && n > 100 && !memcmp(data, "\x89PNG", 4), "%zu bytes", n);
        free(data);
    }
    /* the model file: names and shapes of guided-diffusion, the config */
    char p[300];
    snprintf(p, sizeof p, "%s/m0/model.h5", D);
    h5file f;
    ts_err e = {0};
    int rank = 0;
    size_t dims[H5T_MAX_RANK] = {0};
    char *cfg = NULL;
    int ok = !h5_open_read(&f, p, &e) && !h5_shape(&f, "weights/input_blocks.0.0.weight", &rank, dims, &e) && h5_exists(&f, "ema/out.2.weight") &&
             h5_exists(&f, "weights/middle_block.1.qkv.weight") && h5_exists(&f, "weights/time_embed.0.weight") && !h5_get_attr(&f, "config", &cfg, &e);
    h5_close(&f);
    CHECK("model.h5: guided-diffusion names, cross-plane input conv [32, 3*2, 3, 3], EMA, config",
          ok && rank == 4 && dims[0] == 32 && dims[1] == 6 && dims[2] == 3 && cfg && strstr(cfg, "plane_mode: crossplane"), "%s", e.msg);
    free(cfg);
}

/* the "planes" dataset of an h5 file (malloc'd, *n values), or NULL */
static float *read_planes(const char *path, size_t *n) {
    h5file f;
    ts_err e = {0};
    float *d = NULL;
    *n = 0;
    if (h5_open_read(&f, path, &e)) return NULL;
    if (h5_read_f32(&f, "planes", &d, n, NULL, NULL, &e)) d = NULL;
    h5_close(&f);
    return d;
}

/* The worst over a samples file's triplanes of the mean absolute difference to
 * the one triplane of a planes file; INFINITY unless both read and the samples
 * number `count` (a NaN stays NaN) */
static double samples_mae_to(const char *planes_h5, const char *samples_h5, size_t count) {
    size_t n = 0, m = 0;
    float *ref = read_planes(planes_h5, &n), *got = ref ? read_planes(samples_h5, &m) : NULL;
    int ok = ref && got;
    double worst = ok && n && m == count * n ? 0 : INFINITY;
    for (size_t s = 0; isfinite(worst) && s < count; s++) { /* th_fmax keeps a NaN */
        double mae = 0;
        for (size_t i = 0; i < n; i++) mae += fabs((double)got[s * n + i] - ref[i]);
        worst = th_fmax(worst, mae / (double)n);
    }
    free(ref), free(got);
    return worst;
}

static void test_memorise(const char *mode, int steps) {
    char dir[256];
    snprintf(dir, sizeof dir, "%s/one", D);
    make_planes(dir, 1, 2, 8, "box", "box", 7);
    int rc = sh("%s/trishift-train --in planes=%s/one --out model=%s/mem-%s " TINY " --param plane_mode=%s --param diffusion_steps=50 --param steps=%d "
                "--param batch_size=4 --param lr=0.003 --param ema_rate=0.9 --param samples=2 --progress none >%s/mem-%s.log 2>&1",
                BIN, D, D, mode, mode, steps, D, mode);
    char what[200];
    snprintf(what, sizeof what, "%s: a single triplane trains and samples", mode);
    CHECK(what, rc == 0, "rc %d", rc);
    char p[300], q[300];
    snprintf(p, sizeof p, "%s/one/planes.h5", D);
    snprintf(q, sizeof q, "%s/mem-%s/samples.h5", D, mode);
    double worst = samples_mae_to(p, q, 2);
    printf("  %s, %d steps: memorised triplane: mean |sample - data| %.4f (data values up to 0.8)\n", mode, steps, worst);
    snprintf(what, sizeof what, "%s: sampling from pure noise gives the memorised triplane back (mean abs error < 0.1)", mode);
    CHECK(what, worst < 0.1, "error %.4f", worst);
}

/* more training shapes from a second planes file (`extra`): the only shape of
 * the domain is the extra file's, so the samples must give it back; without
 * extra the domain has no shape, and planes of another normalization or
 * decoder are refused naming both files */
static void test_extra(void) {
    char own[256], more[256], other[256], p[300], q[300];
    snprintf(own, sizeof own, "%s/ex-own", D);
    snprintf(more, sizeof more, "%s/ex-more", D);
    snprintf(other, sizeof other, "%s/ex-other", D);
    make_planes(own, 2, 2, 8, "box", "box", 7);
    make_planes(more, 1, 2, 8, "wide", "wide", 23);
    make_planes(other, 1, 2, 16, "wide", "wide", 23);
    const char *args = TINY " --param domain=wide --param diffusion_steps=50 --param steps=2000 --param batch_size=4 --param lr=0.003 --param ema_rate=0.9 "
                            "--param samples=2 --progress none";
    int rc = sh("%s/trishift-train --in planes=%s --in extra=%s --out model=%s/ex %s --metrics %s/ex.yaml >%s/ex.log 2>&1", BIN, own, more, D, args, D, D);
    snprintf(p, sizeof p, "%s/ex.yaml", D);
    CHECK("train: extra planes join the training set (the domain's one shape is the extra file's)", rc == 0 && file_has(p, "\nshapes: 1\n"), "rc %d", rc);
    snprintf(p, sizeof p, "%s/planes.h5", more);
    snprintf(q, sizeof q, "%s/ex/samples.h5", D);
    double worst = rc == 0 ? samples_mae_to(p, q, 2) : INFINITY;
    printf("  extra: the samples' mean |sample - the extra shape| %.4f\n", worst);
    CHECK("train: ... and the samples from noise give the extra shape back (mean abs error < 0.1)", worst < 0.1, "error %.4f", worst);
    rc = sh("%s/trishift-train --in planes=%s --out model=%s/ex0 %s >%s/ex0.log 2>&1", BIN, own, D, args, D);
    snprintf(p, sizeof p, "%s/ex0.log", D);
    snprintf(q, sizeof q, "%s/ex0", D);
    CHECK("train: without extra the same domain has no shape: refused (exit 2), nothing published",
          rc == 2 && file_has(p, "no shape of domain 'wide'") && access(q, F_OK) != 0, "rc %d", rc);
    rc = sh("%s/trishift-train --in planes=%s --in extra=%s --out model=%s/ex1 %s >%s/ex1.log 2>&1", BIN, own, other, D, args, D);
    snprintf(p, sizeof p, "%s/ex1.log", D);
    snprintf(q, sizeof q, "%s/ex1", D);
    CHECK("train: extra planes of another size or normalization are refused (exit 2) naming both files, nothing published",
          rc == 2 && file_has(p, "ex-other/planes.h5") && file_has(p, "ex-own/planes.h5") && access(q, F_OK) != 0, "rc %d", rc);
}

/* The check that tells a defect in the train/sample path from the data or the recipe: a model trained
 * long enough on a few distinct triplanes gives each back from pure noise. Every sample must sit within
 * a small RMS of one training triplane (a tenth of the distance between the closest two), and the
 * samples must not all be one of them. */
static void test_memorise_set(const char *pred, int steps, const char *sampler, const char *label) {
    const int n = 4, S = 8; /* the planes: make_four() */
    char name[64];
    snprintf(name, sizeof name, "%s%s", pred, label);
    int rc = sh("%s/trishift-train --in planes=%s/four --out model=%s/mem4-%s " TINY " --param diffusion_steps=50 --param steps=%d --param batch_size=8 "
                "--param lr=0.002 --param ema_rate=0.99 --param prediction=%s --param samples=%d %s --progress none >%s/mem4-%s.log 2>&1",
                BIN, D, D, name, steps, pred, S, sampler, D, name);
    char what[240], p[300];
    snprintf(what, sizeof what, "%s prediction%s: four triplanes train and sample", pred, label);
    CHECK(what, rc == 0, "rc %d", rc);
    size_t nr = 0, ng = 0;
    snprintf(p, sizeof p, "%s/four/planes.h5", D);
    float *ref = read_planes(p, &nr);
    snprintf(p, sizeof p, "%s/mem4-%s/samples.h5", D, name);
    float *got = read_planes(p, &ng);
    int ok = ref && got;
    size_t per = nr / (size_t)n;
    ok = ok && ng == (size_t)S * per;
    double spacing = INFINITY, worst = 0;
    for (int a = 0; ok && a < n; a++)
        for (int b = a + 1; b < n; b++) {
            double d = 0;
            for (size_t i = 0; i < per; i++) d += ((double)ref[a * per + i] - ref[b * per + i]) * ((double)ref[a * per + i] - ref[b * per + i]);
            spacing = fmin(spacing, sqrt(d / (double)per));
        }
    int hit[4] = {0}, distinct = 0;
    for (int s = 0; ok && s < S; s++) {
        double best = INFINITY;
        int which = 0;
        for (int a = 0; a < n; a++) {
            double d = 0;
            for (size_t i = 0; i < per; i++) d += ((double)got[s * per + i] - ref[a * per + i]) * ((double)got[s * per + i] - ref[a * per + i]);
            d = sqrt(d / (double)per);
            if (d < best) best = d, which = a;
        }
        worst = th_fmax(worst, best), hit[which] = 1;
    }
    for (int a = 0; a < n; a++) distinct += hit[a];
    printf("  %s, %d steps: %d samples, the farthest %.4f RMS from its nearest training triplane (the training ones %.4f apart), %d of 4 hit\n", name, steps,
           S, worst, spacing, distinct);
    snprintf(what, sizeof what, "%s: each of %d samples from noise is a training triplane (RMS < a tenth of their spacing), two or more of them", name, S);
    CHECK(what, ok && worst < 0.1 * spacing && distinct >= 2, "farthest %.4f, spacing %.4f, %d distinct", worst, spacing, distinct);
    free(ref), free(got);
}

/* the memorising runs' four triplanes, made once: runs at once read them */
static void make_four(void) {
    char dir[256];
    snprintf(dir, sizeof dir, "%s/four", D);
    make_planes(dir, 4, 2, 8, "box", "box", 11);
}

/* the memorising runs, in pairs at once (th_spawn) */
static void memorise_crossplane(void) { test_memorise("crossplane", 2000); }
static void memorise_x0_ddim_eta1(void) {
    /* stochastic DDIM (eta 1 over 25 spaced steps of 50) must land on the training triplanes too, from the same model */
    test_memorise_set("x0", 1500, "--param sample_steps=25 --param sample_eta=1", "-ddim-eta1");
}

/* the eta-0 twin of the eta-1 run: its samples alone differ (test_sample_eta_wired compares) */
static void train_eta0(void) {
    int rc = sh("%s/trishift-train --in planes=%s/four --out model=%s/mem4-eta0 " TINY " --param diffusion_steps=50 --param steps=1500 --param batch_size=8 "
                "--param lr=0.002 --param ema_rate=0.99 --param prediction=x0 --param samples=8 --param sample_steps=25 --progress none >%s/mem4-eta0.log 2>&1",
                BIN, D, D, D);
    CHECK("sample_eta 0: four triplanes train and sample", rc == 0, "rc %d", rc);
}

/* the two memorising runs that differ only in their samples' sampler: the same model, and the eta-1
 * samples are not the eta-0 ones (train_eta0, a third run; the same stream per sample) */
static void test_sample_eta_wired(void) {
    char a[300], b[300];
    snprintf(a, sizeof a, "%s/mem4-x0/model.h5", D);
    snprintf(b, sizeof b, "%s/mem4-x0-ddim-eta1/model.h5", D);
    CHECK("the samples' sampler leaves the trained model alone: model.h5 the same bit for bit", same_file(a, b), "differ");
    snprintf(a, sizeof a, "%s/mem4-eta0/samples.h5", D);
    snprintf(b, sizeof b, "%s/mem4-x0-ddim-eta1/samples.h5", D);
    CHECK("sample_eta reaches the sampler: DDIM samples at eta 0 and eta 1 differ", fs_exists(a) && !same_file(a, b), "no eta-0 samples, or the same");
}

/* sample_temperature scales the samples' starting noise: at 1 the samples are the default's bytes, at 0
 * every sample starts from the same x_T = 0 and (DDIM at eta 0 being deterministic) ends as the same
 * triplane, and 0.5 gives other samples than 1; the model is the same in every run */
static void test_sample_temperature(void) {
    char dir[256];
    snprintf(dir, sizeof dir, "%s/temp", D);
    make_planes(dir, 4, 2, 8, "box", "box", 5);
    const char *temps[] = {"", "--param sample_temperature=1", "--param sample_temperature=0", "--param sample_temperature=0.5"};
    int rc = 0;
    for (int k = 0; k < 4; k++)
        rc |= sh("%s/trishift-train --in planes=%s --out model=%s/temp%d " TINY " --param diffusion_steps=50 --param steps=30 --param batch_size=4 "
                 "--param samples=3 --param sample_steps=10 %s --progress none >%s/temp%d.log 2>&1",
                 BIN, dir, D, k, temps[k], D, k);
    char a[300], b[300], c[300];
    snprintf(a, sizeof a, "%s/temp0/samples.h5", D), snprintf(b, sizeof b, "%s/temp1/samples.h5", D);
    CHECK("sample_temperature 1: the default's samples, byte for byte", rc == 0 && same_file(a, b), "rc %d", rc);
    snprintf(c, sizeof c, "%s/temp3/samples.h5", D);
    CHECK("sample_temperature 0.5: other samples than 1", rc == 0 && !same_file(b, c), "rc %d", rc);
    snprintf(a, sizeof a, "%s/temp2/model.h5", D), snprintf(b, sizeof b, "%s/temp1/model.h5", D);
    CHECK("... and the same model.h5 at every temperature", same_file(a, b), "differ");
    size_t n = 0;
    snprintf(a, sizeof a, "%s/temp2/samples.h5", D);
    float *got = rc == 0 ? read_planes(a, &n) : NULL;
    int ok = got != NULL;
    size_t per = n / 3, same = 0;
    double norm = 0;
    for (size_t i = 0; ok && i < per; i++) {
        same += got[i] == got[per + i] && got[i] == got[2 * per + i];
        norm += (double)got[i] * got[i];
    }
    CHECK("sample_temperature 0: all three samples start at x_T = 0 and are the same non-zero triplane", ok && n == 3 * per && same == per && norm > 0,
          "%zu of %zu values the same, |x| %g", same, per, sqrt(norm));
    free(got);
}

/* max |a - b| over n values (a NaN on either side is a NaN); *scale (if not NULL) max |b| */
static double max_abs_diff(const float *a, const float *b, size_t n, double *scale) {
    double d = n ? 0 : INFINITY;
    if (scale) *scale = 0;
    for (size_t i = 0; i < n; i++) {
        d = th_fmax(d, fabs((double)a[i] - b[i]));
        if (scale) *scale = fmax(*scale, fabs(b[i]));
    }
    return d;
}

/* The reference for sample_guidance: two UNets, one with model.h5's EMA weights and one with its raw
 * ones, combined in eps (eps_ema + w (eps_ema - eps_raw) from t_min; the stage combines the model's
 * outputs, which the affine map to eps carries over), DDIM over the stage's spaced steps from the
 * stage's noise streams (seed 0) */
typedef struct { unet *ema, *raw; const dd_schedule *dd; size_t per; double w; int t_min; float *tmp; } guided_ref;

static int guided_ref_eps(void *vc, const float *x, int B, int t, float *eps, ts_err *err) {
    guided_ref *g = vc;
    float tt[8];
    for (int b = 0; b < B; b++) tt[b] = (float)t;
    size_t n = (size_t)B * g->per;
    int R = g->ema->cfg.image_size;
    t4 in = {(float *)x, B, g->ema->cfg.in_channels, R, R};
    t4 y = unet_forward(g->ema, in, tt, NULL);
    if (!y.d) return ts_fail(err, TS_EINTERNAL, "forward");
    dd_eps_of_output(g->dd, DD_PRED_X0, t, x, y.d, eps, n);
    if (g->w == 0 || t < g->t_min) return TS_OK;
    y = unet_forward(g->raw, in, tt, NULL);
    if (!y.d) return ts_fail(err, TS_EINTERNAL, "forward");
    dd_eps_of_output(g->dd, DD_PRED_X0, t, x, y.d, g->tmp, n);
    for (size_t i = 0; i < n; i++) eps[i] = (float)((1 + g->w) * eps[i] - g->w * g->tmp[i]);
    return TS_OK;
}

/* the reference's `count` samples of model.h5 in dir into out: 0 or a message */
static const char *guided_ref_samples(const char *dir, int count, int steps, double w, int t_min, float *out) {
    char p[300];
    snprintf(p, sizeof p, "%s/model.h5", dir);
    modelcfg m;
    unet ue, ur;
    ts_err e = {0};
    memset(&ue, 0, sizeof ue), memset(&ur, 0, sizeof ur);
    dd_schedule dd = {0};
    const char *bad = NULL;
    if (modelcfg_load(&m, p, &e) || unet_build(&ue, &m.u, &e) || arena_load(&ue.arena, p, "ema", ue.arena.params, &e) || unet_build(&ur, &m.u, &e) ||
        arena_load(&ur.arena, p, "weights", ur.arena.params, &e) || dd_schedule_init(&dd, m.T, &e))
        bad = "the model file did not load";
    size_t per = 3 * (size_t)m.C * m.R * m.R;
    float *tmp = bad ? NULL : malloc((size_t)count * per * sizeof *tmp);
    ts_rng rngs[8];
    guided_ref g = {&ue, &ur, &dd, per, w, t_min, tmp};
    dd_sampler s = {.sched = &dd, .sampler = DD_SAMPLER_DDIM, .var_kind = DD_VAR_SMALL, .ddim_steps = steps, .eps = guided_ref_eps, .ctx = &g};
    for (int i = 0; !bad && i < count; i++) {
        rng_stream(&rngs[i], 0, 0x73616d706c6573ull + (uint64_t)i);
        for (size_t j = 0; j < per; j++) out[(size_t)i * per + j] = (float)rng_normal(&rngs[i]);
    }
    if (!bad && dd_sample(&s, out, count, per, m.T - 1, rngs, &e)) bad = "the reference's sampler failed";
    free(tmp);
    dd_schedule_free(&dd);
    unet_free(&ue), unet_free(&ur);
    return bad;
}

/* sample_guidance: the samples are the two-model reference's to float rounding, other than the EMA's
 * alone, from the same model.h5 as without it; a t_min at or above T is refused */
static void test_sample_guidance(void) {
    char dir[256];
    snprintf(dir, sizeof dir, "%s/guide", D);
    make_planes(dir, 4, 2, 8, "box", "box", 5);
    const char *args[] = {"", "--param sample_guidance=0.5 --param sample_guidance_t_min=20", "--param sample_guidance=0.5 --param sample_guidance_t_min=50"};
    int rc[3];
    for (int k = 0; k < 3; k++)
        rc[k] = sh("%s/trishift-train --in planes=%s --out model=%s/guide%d --param plane_mode=concat --param channel_mult=1,1 --param num_res_blocks=1 "
                   "--param attention_resolutions=4 --param model_channels=32 --param num_head_channels=32 --param prediction=x0 --param diffusion_steps=50 "
                   "--param steps=40 --param batch_size=4 --param lr=0.005 --param samples=3 --param sample_steps=10 %s --threads 1 --progress none >%s/guide%d.log 2>&1",
                   BIN, dir, D, k, args[k], D, k);
    char a[300], b[300];
    snprintf(a, sizeof a, "%s/guide0/model.h5", D), snprintf(b, sizeof b, "%s/guide1/model.h5", D);
    CHECK("sample_guidance: trains as without it (the same model.h5)", rc[0] == 0 && rc[1] == 0 && same_file(a, b), "rc %d / %d", rc[0], rc[1]);
    snprintf(a, sizeof a, "%s/guide2.log", D), snprintf(b, sizeof b, "%s/guide2", D);
    CHECK("sample_guidance_t_min at T: exit 2 naming the param, no output", rc[2] == 2 && file_has(a, "sample_guidance_t_min = 50") && access(b, F_OK) != 0,
          "rc %d (see %s)", rc[2], a);
    /* each run's samples, and the reference's at w 0 and at the guided run's 0.5 from t 20 */
    size_t per = 3 * 2 * 8 * 8, n[2] = {0, 0};
    float *got[2], ref[2][3 * 3 * 2 * 8 * 8];
    const char *bad[2];
    for (int k = 0; k < 2; k++) {
        snprintf(a, sizeof a, "%s/guide%d/samples.h5", D, k), snprintf(b, sizeof b, "%s/guide%d", D, k);
        got[k] = rc[k] ? NULL : read_planes(a, &n[k]);
        bad[k] = !got[k] || n[k] != 3 * per ? "no samples.h5 of 3 triplanes" : guided_ref_samples(b, 3, 10, k ? 0.5 : 0, 20, ref[k]);
    }
    double scale = 0, err0 = max_abs_diff(got[0], ref[0], bad[0] ? 0 : n[0], &scale);
    CHECK("sample_guidance 0: the samples are the one-model reference's (the harness)", !bad[0] && err0 <= 1e-4 * fmax(1, scale), "%s; max |diff| %g of %g",
          bad[0] ? bad[0] : "", err0, scale);
    double err1 = max_abs_diff(got[1], ref[1], bad[1] ? 0 : n[1], &scale);
    double moved = max_abs_diff(got[0], ref[1], bad[0] || bad[1] ? 0 : n[1], NULL); /* the unguided samples against the guided reference */
    CHECK("sample_guidance 0.5 from t 20: the samples are the EMA + 0.5 (EMA - raw) reference's, and not the unguided ones",
          !bad[0] && !bad[1] && err1 <= 1e-4 * fmax(1, scale) && moved > 100 * err1 && moved > 0.01 * scale, "%s; max |diff| %g of %g, guidance moved them %g",
          bad[1] ? bad[1] : "", err1, scale, moved);
    free(got[0]), free(got[1]);
}

static void test_resume(void) {
    const char *args = TINY " --param diffusion_steps=50 --param steps=60 --param batch_size=4 --param lr=0.001 --param dropout=0.1 "
                            "--param checkpoint_every=7";
    int rc = sh("%s/trishift-train --in planes=%s/syn --out model=%s/straight %s --progress none >/dev/null 2>&1", BIN, D, D, args);
    /* three kills at exact steps (TS_KILL_AT counts the steps of each process:
     * checkpoints every 7, so the runs resume at 7 and 28), each resumed */
    const int at[3] = {10, 30 - 7, 45 - 28};
    int killed = 0;
    for (int k = 0; k < 3 && !rc; k++) {
        int krc = sh("TS_KILL_AT=train.step:%d %s/trishift-train --in planes=%s/syn --out model=%s/killed %s %s --progress none >%s/k%d.log 2>&1", at[k],
                     BIN, D, D, args, k ? "--resume" : "", D, k);
        killed += krc == 137;
    }
    CHECK("killed with SIGKILL after steps 10, 30 and 45 (each run ended by the signal)", rc == 0 && killed == 3, "rc %d, %d of 3 killed", rc, killed);
    rc = sh("%s/trishift-train --in planes=%s/syn --out model=%s/killed %s --resume --progress none >/dev/null 2>&1", BIN, D, D, args);
    char a[300], b[300];
    snprintf(a, sizeof a, "%s/straight/model.h5", D);
    snprintf(b, sizeof b, "%s/killed/model.h5", D);
    CHECK("resumed three times: model.h5 (weights and EMA) equals the uninterrupted run's, bit for bit", rc == 0 && same_file(a, b), "rc %d", rc);
    snprintf(a, sizeof a, "%s/straight/loss.tsv", D);
    snprintf(b, sizeof b, "%s/killed/loss.tsv", D);
    CHECK("... and so does the loss history", same_file(a, b), "differ");

    /* a damaged checkpoint (one Adam moment changed in place) is reported and not resumed from: the run starts again and ends the same */
    int krc = sh("TS_KILL_AT=train.step:10 %s/trishift-train --in planes=%s/syn --out model=%s/damaged %s --progress none >/dev/null 2>&1", BIN, D, D, args);
    char ck[300];
    snprintf(ck, sizeof ck, "%s/damaged.partial/.checkpoint.h5", D);
    int changed = 0;
    hid_t f = krc == 137 ? H5Fopen(ck, H5F_ACC_RDWR, H5P_DEFAULT) : -1;
    if (f >= 0) {
        hid_t d = H5Dopen2(f, "adam/v/input_blocks.0.0.weight", H5P_DEFAULT);
        float v[32 * 6 * 9];
        if (d >= 0 && H5Dread(d, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v) >= 0) {
            v[5] *= 1.5f;
            changed = H5Dwrite(d, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v) >= 0;
        }
        if (d >= 0) H5Dclose(d);
        H5Fclose(f);
    }
    rc = sh("%s/trishift-train --in planes=%s/syn --out model=%s/damaged %s --resume --progress none >%s/damaged.log 2>&1", BIN, D, D, args, D);
    char lp[300], *log = NULL;
    size_t ln = 0;
    ts_err e = {0};
    snprintf(lp, sizeof lp, "%s/damaged.log", D);
    fs_read_all(lp, 1 << 20, &log, &ln, &e);
    snprintf(a, sizeof a, "%s/straight/model.h5", D);
    snprintf(b, sizeof b, "%s/damaged/model.h5", D);
    CHECK("a damaged checkpoint is reported, not resumed from: training starts again and ends with the uninterrupted bytes",
          changed && rc == 0 && log && strstr(log, "checkpoint damaged") && strstr(log, "starting again from step 0") && same_file(a, b),
          "changed %d, rc %d: %s", changed, rc, log ? log : "");
    free(log);
}

/* killed while sampling (after training): the resume does not train again and ends with the same bytes */
static void test_sampling_resume(void) {
    const char *args = TINY " --param diffusion_steps=50 --param steps=20 --param batch_size=4 --param samples=1 --param checkpoint_every=100";
    int rc = sh("%s/trishift-train --in planes=%s/syn --out model=%s/s1 %s --progress none >/dev/null 2>&1", BIN, D, D, args);
    int k = sh("TS_KILL_AT=train.sample:10 %s/trishift-train --in planes=%s/syn --out model=%s/s2 %s --progress none >/dev/null 2>&1", BIN, D, D, args);
    int r2 = sh("%s/trishift-train --in planes=%s/syn --out model=%s/s2 %s --resume --progress none >%s/s2.log 2>&1", BIN, D, D, args, D);
    char a[300], b[300], l[300];
    snprintf(l, sizeof l, "%s/s2.log", D);
    char *log = NULL;
    size_t n = 0;
    ts_err e = {0};
    fs_read_all(l, 1 << 20, &log, &n, &e);
    snprintf(a, sizeof a, "%s/s1/samples.h5", D);
    snprintf(b, sizeof b, "%s/s2/samples.h5", D);
    int same = same_file(a, b);
    snprintf(a, sizeof a, "%s/s1/model.h5", D);
    snprintf(b, sizeof b, "%s/s2/model.h5", D);
    CHECK("SIGKILL while sampling, resumed: no step trained again, model.h5 and samples.h5 equal the uninterrupted run's",
          rc == 0 && k == 137 && r2 == 0 && same && same_file(a, b) && log && strstr(log, "resuming at step 20 of 20"), "rc %d kill %d resume %d: %s",
          rc, k, r2, log ? log : "");
    free(log);
}

/* train on planes D/<planes> into D/<name> with extra params; its log in *txt (the caller frees),
 * *left whether an output folder was left behind; the exit code */
static int train_refused(const char *planes, const char *name, const char *params, char **txt, int *left) {
    int rc = sh("%s/trishift-train --in planes=%s/%s --out model=%s/%s " TINY " %s --progress none >%s/%s.log 2>&1", BIN, D, planes, D, name, params, D, name);
    char p[300];
    size_t n = 0;
    ts_err e = {0};
    *txt = NULL;
    snprintf(p, sizeof p, "%s/%s.log", D, name);
    fs_read_all(p, 1 << 20, txt, &n, &e);
    snprintf(p, sizeof p, "%s/%s", D, name);
    *left = fs_exists(p);
    return rc;
}

static void test_bad(void) {
    char *txt = NULL;
    int left = 0;
    int rc = train_refused("syn", "bad1", "--param channels=8", &txt, &left);
    CHECK("planes of another C: exit 2 naming both shapes, no output", rc == 2 && txt && strstr(txt, "[3, 2, 8, 8]") && strstr(txt, "[3, 8, 8, 8]") && !left,
          "rc %d: %s", rc, txt ? txt : "");
    free(txt);
    char dir[256];
    snprintf(dir, sizeof dir, "%s/two", D);
    make_planes(dir, 4, 2, 8, "chair", "table", 3);
    rc = train_refused("two", "bad2", "", &txt, &left);
    CHECK("two domains and no domain param: exit 2 naming both", rc == 2 && txt && strstr(txt, "chair") && strstr(txt, "table"), "rc %d: %s", rc,
          txt ? txt : "");
    free(txt);
    rc = train_refused("two", "bad3", "--param domain=sofa", &txt, &left);
    CHECK("a domain the planes do not hold: exit 2 listing the domains and splits they do", rc == 2 && txt && strstr(txt, "'sofa'") && strstr(txt, "it holds: chair (") &&
          strstr(txt, "table ("), "rc %d: %s", rc, txt ? txt : "");
    free(txt);
    rc = train_refused("syn", "bad4", "--param diffusion_steps=50 --param focus_t=60 --param focus_fraction=0.5", &txt, &left);
    CHECK("focus_t above diffusion_steps: exit 2 naming both, no output", rc == 2 && txt && strstr(txt, "focus_t = 60") && strstr(txt, "diffusion_steps = 50") && !left,
          "rc %d: %s", rc, txt ? txt : "");
    free(txt);
    rc = train_refused("syn", "bad5", "--param occupancy_loss=1", &txt, &left);
    CHECK("occupancy_loss with eps prediction: exit 2 naming both params, no output",
          rc == 2 && txt && strstr(txt, "occupancy_loss") && strstr(txt, "prediction x0") && !left, "rc %d: %s", rc, txt ? txt : "");
    free(txt);
    rc = train_refused("syn", "bad7", "--param sigma_data=0.3 --param prediction=x0", &txt, &left);
    CHECK("sigma_data with x0 prediction: exit 2 naming both params, no output",
          rc == 2 && txt && strstr(txt, "sigma_data = 0.3") && strstr(txt, "prediction v") && !left, "rc %d: %s", rc, txt ? txt : "");
    free(txt);
    rc = train_refused("syn", "bad8", "--param sigma_data=0.3 --param prediction=v --param min_snr_gamma=5", &txt, &left);
    CHECK("sigma_data with min_snr_gamma: exit 2 naming both params, no output",
          rc == 2 && txt && strstr(txt, "sigma_data = 0.3") && strstr(txt, "min_snr_gamma = 5") && !left, "rc %d: %s", rc, txt ? txt : "");
    free(txt);
    rc = train_refused("syn", "bad6", "--param occupancy_loss=1 --param prediction=x0", &txt, &left);
    CHECK("occupancy_loss on planes without a decoder: exit 2 naming the file, no output",
          rc == 2 && txt && strstr(txt, "syn/planes.h5") && strstr(txt, "no decoder") && !left, "rc %d: %s", rc, txt ? txt : "");
    free(txt);
}

/* allocation failures swept over the first allocations of a training run:
 * every one ends in exit 3 with a message and nothing published, or the run
 * completes; building the model is among the points reached */
static int reserve_failures; /* runs that failed sizing the layer buffers (unet_reserve) */

/* one training run with the N+1-th allocation failing: its exit status; *model when it failed building the model */
static int train_with_failure(long n, int *model, int *clean) {
    int rc = sh("TS_FAIL_ALLOC_AFTER=%ld %s/trishift-train --in planes=%s/syn --out model=%s/oom " TINY
                " --param diffusion_steps=50 --param steps=2 --param batch_size=2 --progress none >%s/oom.log 2>&1",
                n, BIN, D, D, D);
    char log[300], out[300];
    snprintf(log, sizeof log, "%s/oom.log", D);
    snprintf(out, sizeof out, "%s/oom", D);
    char *txt = NULL;
    size_t len = 0;
    ts_err e = {0};
    fs_read_all(log, 1 << 20, &txt, &len, &e);
    *model = rc == 3 && txt && strstr(txt, "building the model");
    reserve_failures += rc == 3 && txt && strstr(txt, "out of memory in the model's reserve pass");
    *clean = rc == 0 || (rc == 3 && txt && strstr(txt, "out of memory") && !fs_exists(out));
    if (!*clean) printf("  TS_FAIL_ALLOC_AFTER=%ld: exit %d: %s\n", n, rc, txt ? txt : "");
    free(txt);
    char cmd[400];
    snprintf(cmd, sizeof cmd, "rm -rf %s %s.partial", out, out);
    if (system(cmd)) *clean = 0;
    return rc;
}

/* allocation failures swept over a training run: the first count that
 * completes is found by doubling, then 48 points below it are tried, and
 * every count where the model is built; each ends in exit 3 with a message
 * and nothing published */
static void test_alloc_failures(void) {
    int bad = 0, failed = 0, model = 0, m, clean;
    long total = 1;
    while (total < (1L << 24) && train_with_failure(total, &m, &clean) != 0) {
        bad += !clean;
        model += m;
        total *= 2;
    }
    long lo = total / 2; /* fails at lo, completes at total: the exact count between them */
    while (total - lo > 1) {
        long mid = (lo + total) / 2;
        int rc = train_with_failure(mid, &m, &clean);
        bad += !clean;
        model += m;
        if (rc == 0) total = mid;
        else lo = mid;
    }
    /* the run's own allocations (model, buffers, outputs) are the last ones: each of the
     * last 80 fails in turn; the startup before them every 1/48th */
    long step = total / 48 > 0 ? total / 48 : 1, last = total > 80 ? total - 80 : 0;
    long before_reserve = -1, first_reserve = -1; /* the sweep points either side of the first reserve-pass failure */
    for (long n = 0; n < total; n = n < last ? (n + step < last ? n + step : last) : n + 1) {
        int seen = reserve_failures;
        int rc = train_with_failure(n, &m, &clean);
        bad += !clean;
        failed += rc == 3;
        model += m;
        if (reserve_failures > seen && first_reserve < 0) first_reserve = n;
        if (first_reserve < 0) before_reserve = n;
    }
    /* the model is built just before its buffers are sized: if the stride stepped over the
     * build, every count down from the first reserve failure, over up to two stride gaps (a
     * stride point may fall between the build and the reserve pass's first message) */
    for (long n = first_reserve - 1; model == 0 && first_reserve > 0 && n > before_reserve - 2 * step && n >= 0; n--) {
        int rc = train_with_failure(n, &m, &clean);
        bad += !clean;
        failed += rc == 3;
        model += m;
    }
    printf("  allocation failures: the run makes %ld; %d runs with one failing ended in exit 3 (%d while building the model, %d sizing its layer "
           "buffers)\n", total, failed, model, reserve_failures);
    CHECK("allocation failures in train: exit 3 with a message and no output each time, never a crash", bad == 0 && failed > 0, "%d bad", bad);
    CHECK("... one of them while building the model (a library error, not an exit inside nn/)", model > 0, "none reached the model");
    CHECK("... and one while sizing the layer buffers (a guarded model call returning the failure)", reserve_failures > 0, "none reached them");
}

/* the EMA weights of two model files: relative L2 distance */
static double weights_rel_l2(const char *a, const char *b) {
    modelcfg ma, mb;
    unet ua, ub;
    ts_err e = {0};
    memset(&ua, 0, sizeof ua), memset(&ub, 0, sizeof ub);
    if (modelcfg_load(&ma, a, &e) || modelcfg_build_ema(&ua, &ma, a, &e) || modelcfg_load(&mb, b, &e) || modelcfg_build_ema(&ub, &mb, b, &e) ||
        ua.arena.total != ub.arena.total) {
        printf("  weights_rel_l2: %s\n", e.msg);
        unet_free(&ua), unet_free(&ub);
        return INFINITY;
    }
    double num = 0, den = 0;
    for (size_t i = 0; i < ua.arena.total; i++) {
        double d = (double)ua.arena.params[i] - ub.arena.params[i];
        num += d * d, den += (double)ua.arena.params[i] * ua.arena.params[i];
        if (!isfinite(d)) num = INFINITY;
    }
    unet_free(&ua), unet_free(&ub);
    return sqrt(num / (den > 0 ? den : 1));
}

/* data-parallel training: 2 ranks at global batch 4 follow the 1-process run
 * at batch 4 to float rounding; SIGKILL of one rank, resumed at 2 ranks,
 * ends with the uninterrupted 2-rank run's bytes */
static void test_ranks(void) {
    const char *args = TINY " --param diffusion_steps=50 --param steps=20 --param batch_size=4 --param lr=0.001 --param checkpoint_every=5";
    int r1 = sh("%s/trishift-train --in planes=%s/syn --out model=%s/rk1 %s --threads 1 --progress none >%s/rk1.log 2>&1", BIN, D, D, args, D);
    int r2 = sh("%s/trishift-train --in planes=%s/syn --out model=%s/rk2 %s --threads 1 --ranks 2 --progress none >%s/rk2.log 2>&1", BIN, D, D, args, D);
    CHECK("train --ranks 2 runs as two MPI ranks", r1 == 0 && r2 == 0, "rc %d / %d (see %s/rk2.log)", r1, r2, D);
    double f1, l1, f2, l2;
    char a[300], b[300];
    snprintf(a, sizeof a, "%s/rk1", D);
    snprintf(b, sizeof b, "%s/rk2", D);
    loss_ends(a, 1, &f1, &l1);
    loss_ends(b, 1, &f2, &l2);
    snprintf(a, sizeof a, "%s/rk1/model.h5", D);
    snprintf(b, sizeof b, "%s/rk2/model.h5", D);
    double w = weights_rel_l2(a, b);
    printf("  2 ranks against 1 process after 20 steps: losses %.6f / %.6f, EMA weights differ by %.2g (relative L2)\n", l1, l2, w);
    /* with the EMA's warm-up the saved weights follow the trained ones (not the shared initialisation), and Adam
     * magnifies the rounding of a gradient near zero to a step of lr: 4e-5 is what rounding gives here */
    CHECK("2 ranks at global batch 4 equal 1 process at batch 4 to float rounding (loss to 1e-5, EMA weights to 2e-4 relative L2 after 20 Adam steps)",
          fabs(l1 - l2) <= 1e-5 * fabs(l1) && fabs(f1 - f2) <= 1e-5 * fabs(f1) && w < 2e-4, "loss %.7g vs %.7g, weights %.3g", l2, l1, w);
    int k = sh("TS_KILL_AT=train.step:12 TS_KILL_RANK=1 %s/trishift-train --in planes=%s/syn --out model=%s/rk3 %s --threads 1 --ranks 2 --progress none "
               ">/dev/null 2>&1",
               BIN, D, D, args);
    int r3 = sh("%s/trishift-train --in planes=%s/syn --out model=%s/rk3 %s --threads 1 --ranks 2 --resume --progress none >/dev/null 2>&1", BIN, D, D, args);
    snprintf(a, sizeof a, "%s/rk2/model.h5", D);
    snprintf(b, sizeof b, "%s/rk3/model.h5", D);
    CHECK("SIGKILL of rank 1 at step 12, resumed at 2 ranks: model.h5 equals the uninterrupted 2-rank run's, bit for bit", k != 0 && r3 == 0 && same_file(a, b),
          "kill %d, resume %d", k, r3);
    char log[300], *txt = NULL;
    size_t n = 0;
    ts_err e = {0};
    int rc = sh("%s/trishift-normalize --in triplanes=%s/syn --out planes=%s/rkn --ranks 2 >%s/rkn.log 2>&1", BIN, D, D, D);
    snprintf(log, sizeof log, "%s/rkn.log", D);
    fs_read_all(log, 1 << 20, &txt, &n, &e);
    CHECK("--ranks 2 on a stage that runs as one process: exit 2, said so", rc == 2 && txt && strstr(txt, "runs as one process"), "rc %d: %s", rc,
          txt ? txt : "");
    free(txt);
}

/* self-conditioning: the model's config says so and its first conv reads twice the channels; a run
 * killed and resumed ends as the uninterrupted one, bit for bit (the coin of each item is in its stream);
 * translate's side is test_translate's */
static void test_self_condition(void) {
    char p[300], q[300];
    snprintf(p, sizeof p, "%s/mem4-x0-selfcond/model.h5", D);
    modelcfg mc;
    ts_err e = {0};
    int rc = modelcfg_load(&mc, p, &e);
    CHECK("self_condition: the model's config records it and its UNet reads x_t and the estimate (2 C input channels, C out)",
          rc == 0 && mc.self_condition && mc.u.in_channels == 2 * 2 && mc.u.out_channels == 2, "rc %d, flag %d, in %d, out %d", rc, mc.self_condition,
          mc.u.in_channels, mc.u.out_channels);
    const char *args = TINY " --param diffusion_steps=50 --param steps=30 --param batch_size=4 --param self_condition=true --param prediction=x0 "
                            "--param checkpoint_every=7";
    rc = sh("%s/trishift-train --in planes=%s/syn --out model=%s/sc-straight %s --progress none >/dev/null 2>&1", BIN, D, D, args);
    int k = sh("TS_KILL_AT=train.step:12 %s/trishift-train --in planes=%s/syn --out model=%s/sc-killed %s --progress none >/dev/null 2>&1", BIN, D, D, args);
    int r2 = sh("%s/trishift-train --in planes=%s/syn --out model=%s/sc-killed %s --resume --progress none >/dev/null 2>&1", BIN, D, D, args);
    snprintf(p, sizeof p, "%s/sc-straight/model.h5", D);
    snprintf(q, sizeof q, "%s/sc-killed/model.h5", D);
    CHECK("self_condition: killed after step 12 and resumed, model.h5 equals the uninterrupted run's, bit for bit",
          rc == 0 && k == 137 && r2 == 0 && same_file(p, q), "rc %d, kill %d, resume %d", rc, k, r2);
}

/* the low-t denoising curve: ten buckets of one t each at T = 100, the input's own error against the
 * closed form sqrt(1/abar_t - 1) RMS(eps) (the schedule written out here: betas 1e-3 .. 0.2), the
 * model's finite, and T < 100 writes none */
static void test_denoise_low_t(void) {
    char p[300];
    int rc = sh("%s/trishift-train --in planes=%s/four --out model=%s/lowt " TINY " --param diffusion_steps=100 --param steps=10 --param batch_size=4 "
                "--param prediction=x0 --progress lines >%s/lowt.log 2>&1", BIN, D, D, D);
    snprintf(p, sizeof p, "%s/lowt/denoise_low_t.tsv", D);
    FILE *f = rc ? NULL : fopen(p, "r");
    char line[256];
    int rows = 0, ok = f && fgets(line, sizeof line, f) && strstr(line, "input_x0_rms");
    double worst = 0, abar = 1, ratio = 0;
    for (int k = 0; ok && k < 10; k++) {
        int lo, hi;
        double tr, te, in;
        if (!fgets(line, sizeof line, f) || sscanf(line, "%d\t%d\t%lf\t%lf\t%lf", &lo, &hi, &tr, &te, &in) != 5) { ok = 0; break; }
        abar *= 1 - (1e-3 + (0.2 - 1e-3) * k / 99.0);
        double want = sqrt(1 / abar - 1);
        ok = ok && lo == k && hi == k && isfinite(tr) && tr > 0;
        (void)te;
        worst = th_fmax(worst, fabs(in - want) / want), ratio += in / want / 10, rows++;
    }
    if (f) fclose(f);
    /* each bucket's RMS of the noise is 1 within ~2% (4 shapes x 384 values); the mean ratio over the ten within 0.6%,
     * so 2.5% tells 1/sqrt(abar) from sqrt(abar) (4.5% apart on average here) */
    CHECK("denoise_low_t.tsv at T 100: ten one-t buckets, the model's error finite, x_t's own error sqrt(1/abar - 1) within 8%, their mean ratio within 2.5%",
          rc == 0 && ok && rows == 10 && worst < 0.08 && fabs(ratio - 1) < 0.025, "rc %d, rows %d, worst relative error %.3f, mean ratio %.4f", rc, rows,
          worst, ratio);
    snprintf(p, sizeof p, "%s/lowt/denoise_low_t.png", D);
    char q[300];
    snprintf(q, sizeof q, "%s/mem4-x0/denoise_low_t.tsv", D);
    CHECK("denoise_low_t.png is written; at T 50 no low-t curve", fs_exists(p) && !fs_exists(q), "png %d, T-50 tsv %d", fs_exists(p), fs_exists(q));
    /* four training shapes, ten buckets, two draws a shape in the whole curve and one in the low-t one */
    snprintf(p, sizeof p, "%s/lowt.log", D);
    CHECK("the denoising curve's progress counts its draws to the end (denoise_draw=120/120)", rc == 0 && file_has(p, "denoise_draw=120/120"), "see %s", p);
    /* the curve's draws four a forward (the batch) against one a forward, the same model */
    int r1 = sh("TS_DENOISE_BATCH=1 %s/trishift-train --in planes=%s/four --out model=%s/lowt1 " TINY " --param diffusion_steps=100 --param steps=10 "
                "--param batch_size=4 --param prediction=x0 --progress none >/dev/null 2>&1", BIN, D, D);
    double diff = 0;
    int curve_rows = 0, same_model = 0;
    for (int c = 0; c < 2 && rc == 0 && r1 == 0; c++) {
        char a[300], b[300], la[256], lb[256];
        snprintf(a, sizeof a, "%s/lowt/%s.tsv", D, c ? "denoise_low_t" : "denoise");
        snprintf(b, sizeof b, "%s/lowt1/%s.tsv", D, c ? "denoise_low_t" : "denoise");
        FILE *fa = fopen(a, "r"), *fb = fopen(b, "r");
        while (fa && fb && fgets(la, sizeof la, fa) && fgets(lb, sizeof lb, fb)) {
            double va[5], vb[5];
            int na = sscanf(la, "%lf\t%lf\t%lf\t%lf\t%lf", &va[0], &va[1], &va[2], &va[3], &va[4]);
            int nb = sscanf(lb, "%lf\t%lf\t%lf\t%lf\t%lf", &vb[0], &vb[1], &vb[2], &vb[3], &vb[4]);
            if (na < 4) continue; /* the header */
            if (na != nb) { diff = INFINITY; break; }
            for (int i = 2; i < na; i++) /* no held-out shapes here: that column is nan in both */
                diff = th_fmax(diff, isfinite(va[i]) && isfinite(vb[i]) ? fabs(va[i] - vb[i]) : isnan(va[i]) && isnan(vb[i]) ? 0 : INFINITY);
            curve_rows++;
        }
        if (fa) fclose(fa);
        if (fb) fclose(fb);
    }
    snprintf(p, sizeof p, "%s/lowt/model.h5", D);
    char m1[300];
    snprintf(m1, sizeof m1, "%s/lowt1/model.h5", D);
    same_model = same_file(p, m1);
    CHECK("the denoising curves four draws a forward equal one a forward's within 2e-5 (20 rows, the same model.h5)",
          rc == 0 && r1 == 0 && curve_rows == 20 && diff <= 2e-5 && same_model, "rc %d/%d, rows %d, worst %.3g, same model %d", rc, r1, curve_rows, diff, same_model);
}

/* sigma_data is the model's: its config records it (and translate's schedule takes it from there) */
static void test_sigma_data_config(void) {
    char p[300];
    int rc = sh("%s/trishift-train --in planes=%s/four --out model=%s/edm " TINY " --param diffusion_steps=50 --param steps=20 --param batch_size=4 "
                "--param prediction=v --param sigma_data=0.3 --param samples=0 --progress none >%s/edm.log 2>&1", BIN, D, D, D);
    snprintf(p, sizeof p, "%s/edm/model.h5", D);
    modelcfg mc;
    ts_err e = {0};
    if (!rc) rc = modelcfg_load(&mc, p, &e);
    CHECK("sigma_data: the model's config records it with prediction v", rc == 0 && mc.prediction == 2 && mc.sigma_data == 0.3, "rc %d, prediction %d, sigma_data %g",
          rc, mc.prediction, mc.sigma_data);
    snprintf(p, sizeof p, "%s/mem4-x0/model.h5", D);
    rc = modelcfg_load(&mc, p, &e);
    CHECK("sigma_data: a model without it reads 1 (plain v, or unused)", rc == 0 && mc.sigma_data == 1, "rc %d, sigma_data %g", rc, mc.sigma_data);
}

int main(void) {
    TEST_BEGIN();
    if (!mkdtemp(D)) { printf("FAIL mkdtemp: cannot make %s\n", D); return 1; }
    if (getenv("BIN")) BIN = getenv("BIN");
    test_loss_falls();
    /* the long single-threaded trainings two at a time, one in a child process */
    th_job job = th_spawn(memorise_crossplane);
    test_extra();
    th_join(job, "crossplane memorising run");
    make_four();
    job = th_spawn(memorise_x0_ddim_eta1);
    test_memorise_set("x0", 1500, "", "");
    th_join(job, "x0 eta-1 memorising run");
    job = th_spawn(train_eta0);
    /* self-conditioned: the samples read their own last estimate at every step, and must still land on the training triplanes */
    test_memorise_set("x0", 1500, "--param self_condition=true --param sample_steps=25", "-selfcond");
    th_join(job, "the eta-0 run");
    test_self_condition();
    test_sigma_data_config();
    test_denoise_low_t();
    test_sample_eta_wired();
    test_sample_temperature();
    test_sample_guidance();
    test_resume();
    test_sampling_resume();
    test_bad();
    test_alloc_failures();
    test_ranks();
    char cmd[128];
    snprintf(cmd, sizeof cmd, "rm -rf %s", D);
    if (th_failed == 0 && system(cmd)) return 1;
    return TEST_END();
}
