/* The diffusion library: the schedule, posterior, p_mean and DDIM step
 * against guided-diffusion's formulas evaluated in numpy
 * (tests/reference/make_diffusion_fixture.py), the low-pass filter against
 * PyTorch's avg_pool2d + interpolate, its transposes by the adjoint
 * identity, the structure and classifier gradients against finite
 * differences, the mirror-averaged prediction against two plain forwards,
 * and DDPM against DDIM (eta 1, every step) on a Gaussian
 * whose exact epsilon predictor is known in closed form. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/rng.h"
#include "diffusion/guidance.h"
#include "diffusion/mirror.h"
#include "diffusion/sample.h"
#include "diffusion/schedule.h"
#include "diffusion/selfcond.h"
#include "nn/h5.h"
#include "nn/triplane.h"
#include "nn/unet.h"
#include "testhelp.h"

static const char *FIX = "tests/data/nn/diffusion.h5";

static float *fx(const h5file *f, const char *name, size_t *n) {
    float *d = NULL;
    size_t m = 0;
    ts_err e = {0};
    if (h5_read_f32(f, name, &d, &m, NULL, NULL, &e)) { printf("FAIL fixture %s: %s\n", name, e.msg); exit(1); }
    if (n) *n = m;
    return d;
}

/* max relative error of the double array against the fixture's */
static double rel_err_d(const double *got, const float *ref, size_t n) {
    double w = 0;
    for (size_t i = 0; i < n; i++) w = th_fmax(w, fabs(got[i] - ref[i]) / fmax(fabs((double)ref[i]), 1e-30));
    return w;
}

/* x0 and v prediction: the training target, the eps a sampler takes from the output, the Min-SNR weights */
static void parameterisation_cases(const h5file *f, const dd_schedule *s, int T, const float *x0, const float *xt, const float *eps, size_t nx,
                                   const float *tl, size_t nt) {
    char name[128], what[200];
    float *out = malloc(nx * sizeof *out);
    for (size_t k = 0; k < nt; k++) {
        int t = (int)tl[k];
        struct { const char *what, *ds; } cmp[] = {{"v target", "v_target"},
                                                   {"eps from an x0 prediction (_predict_eps_from_xstart)", "eps_from_x0"},
                                                   {"eps from a v prediction (diffusers' v_prediction)", "eps_from_v"}};
        for (int c = 0; c < 3; c++) {
            if (c == 0) dd_target(s, DD_PRED_V, t, x0, eps, out, nx);
            else if (c == 1) dd_eps_of_output(s, DD_PRED_X0, t, xt, x0, out, nx);
            else dd_eps_of_output(s, DD_PRED_V, t, xt, eps, out, nx);
            snprintf(name, sizeof name, "T%d/at%d/%s", T, t, cmp[c].ds);
            float *ref = fx(f, name, NULL);
            /* at t = 0 an x0 output's eps divides by sqrt(1/abar - 1) = 0.01: float rounding of x_t is magnified 100x */
            double er = th_normalized_error(out, ref, nx), tol = c == 1 ? 2e-5 : 2e-6;
            snprintf(what, sizeof what, "T %d, t %d: %s (normalized error < %.0e)", T, t, cmp[c].what, tol);
            CHECK(what, er < tol, "error %.3g", er);
            free(ref);
        }
        dd_target(s, DD_PRED_X0, t, x0, eps, out, nx);
        int same = !memcmp(out, x0, nx * sizeof *out);
        dd_target(s, DD_PRED_EPS, t, x0, eps, out, nx);
        same = same && !memcmp(out, eps, nx * sizeof *out);
        snprintf(what, sizeof what, "T %d, t %d: the x0 and eps targets are the clean planes and the noise", T, t);
        CHECK(what, same, "differ");
        snprintf(name, sizeof name, "T%d/at%d/min_snr5", T, t);
        float *w = fx(f, name, NULL);
        double ew = 0;
        for (int p = 0; p < 3; p++) ew = th_fmax(ew, fabs(dd_loss_weight(s, p, t, 5) - w[p]) / fmax(fabs(w[p]), 1e-30));
        snprintf(what, sizeof what, "T %d, t %d: Min-SNR-5 weights of eps, x0 and v (relative error < 1e-5); gamma 0 weighs 1", T, t);
        CHECK(what, ew < 1e-5 && dd_loss_weight(s, DD_PRED_X0, t, 0) == 1, "error %.3g", ew);
        free(w);
    }
    free(out);
}

static void schedule_cases(const h5file *f, int T) {
    dd_schedule s;
    ts_err e = {0};
    char name[128], what[200];
    CHECK("schedule builds", dd_schedule_init(&s, T, &e) == 0, "%s", e.msg);
    struct { const char *name; double *arr; } arrs[] = {{"betas", s.beta}, {"alphas_cumprod", s.abar}, {"posterior_variance", s.post_var},
                                                       {"posterior_log_variance_clipped", s.post_log_var_clipped},
                                                       {"posterior_mean_coef1", s.post_coef1}, {"posterior_mean_coef2", s.post_coef2}};
    for (size_t k = 0; k < sizeof arrs / sizeof *arrs; k++) {
        snprintf(name, sizeof name, "T%d/%s", T, arrs[k].name);
        size_t n;
        float *ref = fx(f, name, &n);
        /* posterior_variance[0] is exactly 0: compare absolutely there */
        double er = n == (size_t)T ? rel_err_d(arrs[k].arr + (ref[0] == 0), ref + (ref[0] == 0), n - (ref[0] == 0)) : INFINITY;
        if (ref[0] == 0) er = th_fmax(er, fabs(arrs[k].arr[0]));
        snprintf(what, sizeof what, "T %d: %s as guided-diffusion's (numpy, relative error < 1e-6)", T, arrs[k].name);
        CHECK(what, er < 1e-6, "error %.3g", er);
        free(ref);
    }
    snprintf(name, sizeof name, "T%d/large_variance", T);
    size_t n;
    float *large = fx(f, name, &n);
    double lv[1000];
    for (int t = 0; t < T; t++) lv[t] = dd_model_variance(&s, t, DD_VAR_LARGE);
    snprintf(what, sizeof what, "T %d: fixed large variance (beta, index 0 = posterior variance at 1)", T);
    CHECK(what, rel_err_d(lv, large, (size_t)T) < 1e-6, "error %.3g", rel_err_d(lv, large, (size_t)T));
    free(large);

    size_t nx;
    float *x0 = fx(f, "x0", &nx), *xt = fx(f, "xt", NULL), *eps = fx(f, "eps", NULL);
    float *out = malloc(nx * sizeof *out);
    snprintf(name, sizeof name, "T%d/t", T);
    size_t nt;
    float *tl = fx(f, name, &nt);
    for (size_t k = 0; k < nt; k++) {
        int t = (int)tl[k];
        struct { const char *what, *ds; } cmp[] = {{"predicted x0, clipped", "pred_x0"},
                                                   {"posterior mean given x0", "posterior_mean_given_x0"},
                                                   {"p_mean from eps", "p_mean"},
                                                   {"DDIM step to t-7, eta 0", "ddim_eta0"},
                                                   {"DDIM step to t-7, eta 0.5 (mean and sigma)", "ddim_eta05_mean"}};
        for (size_t c = 0; c < sizeof cmp / sizeof *cmp; c++) {
            double sig_err = 0;
            switch (c) {
            case 0: dd_predict_x0(&s, t, xt, eps, out, nx, 1); break;
            case 1: dd_posterior_mean(&s, t, x0, xt, out, nx); break;
            case 2: dd_p_mean(&s, t, xt, eps, out, nx, DD_VAR_SMALL); break;
            case 3: dd_ddim_step(&s, t, t - 7 >= 0 ? t - 7 : -1, xt, eps, out, nx, 0.0, NULL); break;
            case 4: {
                ts_rng r, copy;
                rng_seed(&r, 9);
                copy = r;
                int tp = t - 7 >= 0 ? t - 7 : -1;
                dd_ddim_step(&s, t, tp, xt, eps, out, nx, 0.5, &r);
                snprintf(name, sizeof name, "T%d/at%d/ddim_eta05_sigma", T, t);
                float *sg = fx(f, name, NULL);
                /* take the noise back out with the same draws: what is left is the mean */
                if (tp >= 0 && sg[0] > 0)
                    for (size_t i = 0; i < nx; i++) out[i] -= (float)(sg[0] * rng_normal(&copy));
                double ab = s.abar[t], abp = tp >= 0 ? s.abar[tp] : 1;
                double sigma = 0.5 * sqrt((1 - abp) / (1 - ab)) * sqrt(1 - ab / abp);
                sig_err = fabs(sigma - sg[0]) / fmax(sg[0], 1e-30);
                free(sg);
                break;
            }
            }
            snprintf(name, sizeof name, "T%d/at%d/%s", T, t, cmp[c].ds);
            float *ref = fx(f, name, NULL);
            double er = th_fmax(th_normalized_error(out, ref, nx), sig_err);
            snprintf(what, sizeof what, "T %d, t %d: %s as guided-diffusion's (normalized error < 2e-6)", T, t, cmp[c].what);
            CHECK(what, er < 2e-6, "error %.3g", er);
            free(ref);
        }
    }
    parameterisation_cases(f, &s, T, x0, xt, eps, nx, tl, nt);
    free(x0), free(xt), free(eps), free(out), free(tl);
    dd_schedule_free(&s);
}

static void lowpass_cases(const h5file *f) {
    size_t n;
    float *x = fx(f, "lowpass/x", &n);
    int R = 12;
    const char *kinds[] = {"box", "bilinear"};
    for (int k = 2; k <= 4; k++)
        for (int kind = 0; kind < 2; kind++) {
            dd_lowpass lp;
            ts_err e = {0};
            dd_lowpass_init(&lp, R, k, kind, &e);
            int r = R / k;
            float lo[3 * 36], y[3 * 144], dy[3 * 144], dlo[3 * 36], dx[3 * 144], lo2[3 * 36];
            dd_lowpass_down(&lp, x, lo, 3);
            dd_lowpass_up(&lp, lo, y, 3);
            char name[64], what[160];
            snprintf(name, sizeof name, "lowpass/k%d/%s", k, kinds[kind]);
            float *ref = fx(f, name, NULL);
            double er = th_normalized_error(y, ref, n);
            snprintf(what, sizeof what, "low-pass k %d %s: as PyTorch avg_pool2d + interpolate (< 1e-6)", k, kinds[kind]);
            CHECK(what, er < 1e-6, "error %.3g", er);
            free(ref);
            /* adjoints: <up lo, dy> = <lo, up^T dy> and <down x, dlo> = <x, down^T dlo> */
            ts_rng rg;
            rng_seed(&rg, (uint64_t)(k * 2 + kind));
            for (int i = 0; i < 3 * R * R; i++) dy[i] = (float)rng_normal(&rg);
            for (int i = 0; i < 3 * r * r; i++) lo2[i] = (float)rng_normal(&rg);
            dd_lowpass_up_t(&lp, dy, dlo, 3);
            dd_lowpass_down_t(&lp, lo2, dx, 3);
            double a = 0, b = 0, c = 0, d = 0;
            for (int i = 0; i < 3 * R * R; i++) a += (double)y[i] * dy[i], c += (double)x[i] * dx[i];
            for (int i = 0; i < 3 * r * r; i++) b += (double)lo[i] * dlo[i], d += (double)lo[i] * lo2[i];
            snprintf(what, sizeof what, "low-pass k %d %s: up^T and down^T are the transposes (<Ax, y> = <x, A^T y>)", k, kinds[kind]);
            CHECK(what, fabs(a - b) < 1e-4 * (fabs(a) + 1) && fabs(c - d) < 1e-4 * (fabs(c) + 1), "%.6g %.6g / %.6g %.6g", a, b, c, d);
        }
    free(x);
}

/* the structure loss's gradient against central differences */
static void structure_grad_cases(void) {
    int R = 8, n = 6;
    for (int kind = 0; kind < 2; kind++)
        for (int red = 0; red < 2; red++) {
            dd_lowpass lp;
            ts_err e = {0};
            dd_lowpass_init(&lp, R, 2, kind, &e);
            size_t N = (size_t)n * R * R, nl = (size_t)n * 16;
            float *y = malloc(N * sizeof *y), *f0 = malloc(N * sizeof *f0), *ref = malloc(nl * sizeof *ref), *g = malloc(N * sizeof *g),
                  *work = malloc((2 * nl + N) * sizeof *work), *g2 = malloc(N * sizeof *g2);
            ts_rng r;
            rng_seed(&r, 3 + kind);
            for (size_t i = 0; i < N; i++) y[i] = (float)rng_normal(&r), f0[i] = (float)rng_normal(&r);
            dd_lowpass_down(&lp, f0, ref, (size_t)n);
            dd_structure_loss(&lp, y, ref, (size_t)n, red, g, work);
            double worst = 0, gmax = 0;
            for (size_t i = 0; i < N; i += 7) {
                float keep = y[i];
                double h = 1e-2;
                y[i] = keep + (float)h;
                double lp1 = dd_structure_loss(&lp, y, ref, (size_t)n, red, g2, work);
                y[i] = keep - (float)h;
                double lm1 = dd_structure_loss(&lp, y, ref, (size_t)n, red, g2, work);
                y[i] = keep;
                double fd = (lp1 - lm1) / (2 * h);
                worst = th_fmax(worst, fabs(fd - g[i]));
                gmax = th_fmax(gmax, fabs(g[i]));
            }
            char what[160];
            snprintf(what, sizeof what, "structure loss (%s, %s): gradient matches central differences (normalized < 1e-3)", kind ? "bilinear" : "box",
                     red ? "mean" : "sum");
            CHECK(what, worst / fmax(gmax, 1e-12) < 1e-3 && gmax > 0, "error %.3g of %.3g", worst, gmax);
            free(y), free(f0), free(ref), free(g), free(work), free(g2);
        }
}

/* a two-class EncoderUNet on planes of C channels, R x R, in either plane mode */
static unet_config small_classifier(int C, int R, int cross) {
    unet_config c = {0};
    c.in_channels = cross ? C : 3 * C;
    c.out_channels = 2;
    c.model_channels = 32, c.num_res_blocks = 1, c.levels = 2, c.channel_mult[0] = 1, c.channel_mult[1] = 1;
    c.n_attention = 1, c.attention_ds[0] = 2, c.num_head_channels = 16, c.use_scale_shift_norm = 1, c.cross = cross;
    c.encoder = 1, c.image_size = R;
    return c;
}

/* d(-log p_label)/dx of a small cross-plane classifier against central differences */
static void classifier_grad_cases(void) {
    for (int cross = 1; cross >= 0; cross--) {
        int C = 4, R = 8;
        unet_config c = small_classifier(C, R, cross);
        unet u;
        ts_err e = {0};
        if (unet_build(&u, &c, &e)) { CHECK("classifier builds", 0, "%s", e.msg); return; }
        unet_reset(&u, 11);
        /* larger output weights so the logits are not all zero-ish */
        for (size_t i = 0; i < u.arena.total; i++) u.arena.params[i] *= 1.0f;
        int B = 2;
        size_t per = 3 * (size_t)C * R * R, N = (size_t)B * per;
        float *x = malloc(N * sizeof *x), *g = malloc(N * sizeof *g), *g2 = malloc(N * sizeof *g2);
        ts_rng r;
        rng_seed(&r, 21);
        for (size_t i = 0; i < N; i++) x[i] = (float)rng_normal(&r);
        t4 xt = {x, cross ? 3 * B : B, c.in_channels, R, R};
        double loss[2], prob[2];
        dd_classifier_grad(&u, xt, 300, 1, g, loss, prob);
        double worst = 0, gmax = 0;
        for (size_t i = 0; i < N; i += 53) gmax = th_fmax(gmax, fabs(g[i]));
        for (size_t i = 0; i < N; i += 53) {
            float keep = x[i];
            double h = 2e-3, lp[2], lm[2];
            x[i] = keep + (float)h;
            dd_classifier_grad(&u, xt, 300, 1, g2, lp, NULL);
            x[i] = keep - (float)h;
            dd_classifier_grad(&u, xt, 300, 1, g2, lm, NULL);
            x[i] = keep;
            int b = (int)(i / per);
            double fd = (lp[b] - lm[b]) / (2 * h);
            worst = th_fmax(worst, fabs(fd - g[i]));
        }
        char what[200];
        snprintf(what, sizeof what, "classifier (%s): d cross-entropy / d input matches central differences (normalized < 2e-2)",
                 cross ? "crossplane" : "concat");
        CHECK(what, gmax > 0 && worst / gmax < 2e-2, "error %.3g of %.3g", worst, gmax);
        /* input gradients only (translate's classifier): the same bits, and no weight gradient written */
        arena_zero_grad(&u.arena);
        u.arena.input_grads_only = 1;
        dd_classifier_grad(&u, xt, 300, 1, g2, NULL, NULL);
        u.arena.input_grads_only = 0;
        size_t touched = 0;
        for (size_t i = 0; i < u.arena.total; i++) touched += u.arena.grads[i] != 0.0f;
        snprintf(what, sizeof what, "classifier (%s): input_grads_only gives the input gradient bit for bit and no weight gradient",
                 cross ? "crossplane" : "concat");
        CHECK(what, !memcmp(g, g2, N * sizeof *g) && touched == 0, "%zu weight gradients written, bits %s", touched,
              memcmp(g, g2, N * sizeof *g) ? "differ" : "equal");
        double pr[2];
        dd_classifier_prob(&u, xt, 300, 1, pr);
        snprintf(what, sizeof what, "classifier (%s): the probability alone equals the one of the gradient pass", cross ? "crossplane" : "concat");
        CHECK(what, fabs(pr[0] - prob[0]) < 1e-6 && fabs(pr[1] - prob[1]) < 1e-6 && fabs(loss[0] + log(prob[0])) < 1e-6, "%g %g", pr[0], prob[0]);
        free(x), free(g), free(g2);
        unet_free(&u);
    }
}

/* The classifier read on the model's x0 estimate: d(-log p_label)/dy_t with eps held, against central
 * differences of the whole map y_t -> clip((y_t - sqrt(1 - abar) eps) / sqrt(abar)) -> classifier at t 0.
 * Some y are placed so that their x0 lands beyond the clip (gradient exactly 0 there). */
static void classifier_grad_x0_cases(void) {
    int C = 4, R = 8, B = 2;
    unet_config c = small_classifier(C, R, 1);
    unet u;
    dd_schedule s;
    ts_err e = {0};
    if (unet_build(&u, &c, &e) || dd_schedule_init(&s, 1000, &e)) { CHECK("classifier and schedule build", 0, "%s", e.msg); return; }
    unet_reset(&u, 12);
    size_t per = 3 * (size_t)C * R * R, N = (size_t)B * per;
    float *y = malloc(N * sizeof *y), *eps = malloc(N * sizeof *eps), *x0 = malloc(N * sizeof *x0), *g = malloc(N * sizeof *g),
          *g2 = malloc(N * sizeof *g2), *x0b = malloc(N * sizeof *x0b);
    ts_rng r;
    rng_seed(&r, 23);
    const int ts[3] = {0, 120, 400};
    for (int k = 0; k < 3; k++) {
        int t = ts[k];
        double a = s.sqrt_abar[t], b = s.sqrt_1m_abar[t];
        size_t clipped = 0;
        for (size_t i = 0; i < N; i++) {
            double x = 0.5 * rng_normal(&r), ep = rng_normal(&r);
            if (i % 97 == 0) x = 1.5; /* beyond the clip: no gradient */
            eps[i] = (float)ep, y[i] = (float)(a * x + b * ep);
        }
        t4 yt = {y, 3 * B, C, R, R};
        double loss[2];
        dd_classifier_grad_x0(&u, &s, yt, eps, t, 1, x0, g, loss, NULL);
        double worst = 0, gmax = 0, zero_err = 0;
        for (size_t i = 0; i < N; i++) gmax = th_fmax(gmax, fabs(g[i]));
        for (size_t i = 0; i < N; i += 29) {
            float keep = y[i];
            double x0raw = s.sqrt_recip_abar[t] * keep - s.sqrt_recipm1_abar[t] * eps[i];
            if (fabs(x0raw) > 1) { clipped++, zero_err = th_fmax(zero_err, fabs(g[i])); continue; }
            double h = 1e-3 * a, lp[2], lm[2];
            if (fabs(x0raw) > 1 - 2e-3) continue; /* the step would cross the clip */
            y[i] = keep + (float)h;
            dd_classifier_grad_x0(&u, &s, yt, eps, t, 1, x0b, g2, lp, NULL);
            y[i] = keep - (float)h;
            dd_classifier_grad_x0(&u, &s, yt, eps, t, 1, x0b, g2, lm, NULL);
            y[i] = keep;
            double fd = (lp[i / per] - lm[i / per]) / (2 * h);
            worst = th_fmax(worst, fabs(fd - g[i]));
        }
        /* the estimate itself: x0 = (y - sqrt(1 - abar) eps) / sqrt(abar), clipped to [-1, 1] */
        double x0err = 0;
        for (size_t i = 0; i < N; i++) x0err = th_fmax(x0err, fabs(x0[i] - fmax(-1.0, fmin(1.0, ((double)y[i] - b * eps[i]) / a))));
        char what[200];
        snprintf(what, sizeof what, "classifier on the x0 estimate (t %d): d cross-entropy / d y_t matches central differences (normalized < 2e-2)", t);
        CHECK(what, gmax > 0 && worst / gmax < 2e-2 && x0err < 1e-5, "error %.3g of %.3g, x0 error %.3g", worst, gmax, x0err);
        snprintf(what, sizeof what, "classifier on the x0 estimate (t %d): no gradient where the clip holds (%zu checked)", t, clipped);
        CHECK(what, clipped > 0 && zero_err == 0, "%zu clipped, largest gradient there %.3g", clipped, zero_err);
    }
    free(y), free(eps), free(x0), free(g), free(g2), free(x0b);
    unet_free(&u);
    dd_schedule_free(&s);
}

/* data x0 ~ N(m, s^2): the exact eps predictor is E[eps | x_t] = b (x_t - a m) / (a^2 s^2 + b^2) */
typedef struct {
    const dd_schedule *s;
    double m, sd;
} gauss_ctx;
static int gauss_eps(void *vc, const float *x, int B, int t, float *eps, ts_err *err) {
    (void)err;
    gauss_ctx *c = vc;
    double a = c->s->sqrt_abar[t], b = c->s->sqrt_1m_abar[t], den = a * a * c->sd * c->sd + b * b;
    for (int i = 0; i < B; i++) eps[i] = (float)(b * (x[i] - a * c->m) / den);
    return TS_OK;
}

static void sampler_distribution_cases(void) {
    dd_schedule s;
    ts_err e = {0};
    dd_schedule_init(&s, 1000, &e);
    gauss_ctx g = {&s, 0.2, 0.15};
    enum { NS = 20000 };
    double mean[3], var[3];
    const char *names[] = {"DDPM (small variance)", "DDPM (large variance)", "DDIM, eta 1, every step"};
    for (int k = 0; k < 3; k++) {
        dd_sampler sp = {.sched = &s, .sampler = k == 2 ? DD_SAMPLER_DDIM : DD_SAMPLER_DDPM, .var_kind = k == 1 ? DD_VAR_LARGE : DD_VAR_SMALL,
                         .ddim_eta = 1.0, .ddim_steps = 1000, .eps = gauss_eps, .ctx = &g};
        float *x = malloc(NS * sizeof *x);
        ts_rng *rn = malloc(NS * sizeof *rn);
        for (int i = 0; i < NS; i++) rng_stream(&rn[i], 77, (uint64_t)i), x[i] = (float)rng_normal(&rn[i]);
        int rc = dd_sample(&sp, x, NS, 1, s.T - 1, rn, &e);
        double a = 0, b = 0;
        for (int i = 0; i < NS; i++) a += x[i];
        a /= NS;
        for (int i = 0; i < NS; i++) b += (x[i] - a) * (x[i] - a);
        mean[k] = a, var[k] = b / (NS - 1);
        printf("  %s: mean %.4f (data 0.2), sd %.4f (data 0.15)\n", names[k], mean[k], sqrt(var[k]));
        char what[200];
        /* standard error of the mean 0.15 / sqrt(20000) ~ 0.001 */
        snprintf(what, sizeof what, "%s with the exact eps of a Gaussian ends at N(0.2, 0.15^2): mean within 0.005, sd within 5%%", names[k]);
        CHECK(what, rc == 0 && fabs(a - 0.2) < 0.005 && fabs(sqrt(var[k]) - 0.15) < 0.0075, "mean %.4f sd %.4f", a, sqrt(var[k]));
        free(x), free(rn);
    }
    CHECK("DDIM eta 1 on every step and DDPM agree in mean (< 0.005) and sd (< 4%)",
          fabs(mean[2] - mean[0]) < 0.005 && fabs(sqrt(var[2]) / sqrt(var[0]) - 1) < 0.04, "%.4f/%.4f %.4f/%.4f", mean[0], mean[2], sqrt(var[0]),
          sqrt(var[2]));
    int ts[101];
    dd_sampler sp = {.sched = &s, .sampler = DD_SAMPLER_DDIM, .ddim_steps = 10};
    int n = dd_sampler_timesteps(&sp, 99, ts);
    CHECK("DDIM 10 of 100 steps: space_timesteps' 99, 88, ..., 0", n == 10 && ts[0] == 99 && ts[1] == 88 && ts[9] == 0 && ts[5] == 44, "%d: %d %d %d",
          n, ts[0], ts[1], ts[9]);
    dd_schedule_free(&s);
}

static void nan_cases(void) {
    float ref[4] = {1, 2, 3, 4}, got[4] = {NAN, NAN, NAN, NAN}, inf[4] = {1, 2, INFINITY, 4};
    CHECK("th_normalized_error: an all-NaN output is an infinite error, not 0", isinf(th_normalized_error(got, ref, 4)), "%g",
          th_normalized_error(got, ref, 4));
    CHECK("th_normalized_error: one Inf is an infinite error", isinf(th_normalized_error(inf, ref, 4)), "%g", th_normalized_error(inf, ref, 4));
    CHECK("th_fmax keeps NaN (so `err < tol` fails)", !(th_fmax(0, NAN) < 1) && !(th_fmax(NAN, 0) < 1), "dropped");
}

/* The focused timestep draw against its closed form: P(t < F) = f + (1 - f) F / T,
 * and inside [0, F) and [F, T) uniform; no focus is rng_int's own stream. */
static void draw_t_cases(void) {
    dd_schedule s;
    ts_err e = {0};
    if (dd_schedule_init(&s, 1000, &e)) { CHECK("dd_schedule_init", 0, "%s", e.msg); return; }
    const int n = 200000, F = 150;
    const double fr[] = {0, 0.5, 0.8, 1};
    for (int k = 0; k < 4; k++) {
        ts_rng r;
        rng_seed(&r, 7);
        long below = 0, low_half = 0, out_of_range = 0;
        for (int i = 0; i < n; i++) {
            int t = dd_draw_t(&s, &r, F, fr[k]);
            out_of_range += t < 0 || t >= s.T;
            below += t < F, low_half += t < F / 2;
        }
        double p = fr[k] + (1 - fr[k]) * F / s.T, sd = sqrt(p * (1 - p) / n) + 1e-12, got = (double)below / n;
        double in_half = below ? (double)low_half / below : 0; /* within [0, F): uniform, so half of it below F/2 */
        char what[160];
        snprintf(what, sizeof what, "dd_draw_t focus %d, fraction %.1f: P(t < %d) = %.4f within 5 sd, uniform within it, t in [0, T)", F, fr[k], F, p);
        CHECK(what, fabs(got - p) < 5 * sd + 1e-9 && fabs(in_half - 0.5) < 0.01 && !out_of_range, "P %.4f, half %.4f, out %ld", got, in_half, out_of_range);
    }
    ts_rng a, b;
    rng_seed(&a, 3), rng_seed(&b, 3);
    int same = 1;
    for (int i = 0; i < 1000; i++) same = same && dd_draw_t(&s, &a, 0, 0.9) == rng_int(&b, 0, s.T - 1);
    CHECK("dd_draw_t without a focus is rng_int(0, T - 1)'s stream (old models retrain to the same bytes)", same, "differs");
    dd_schedule_free(&s);
}

/* v with a data deviation d != 1 is EDM's preconditioning (Karras et al. 2022, Table 1), checked
 * against its variance-exploding form: sigma from abar alone, x = x0 + sigma eps, c_skip, c_out and
 * the F target as the paper writes them (our output is -F). Also: the target's variance is 1 at
 * every t for data of deviation d (EDM's design), the eps a sampler takes gives back the noise, and
 * sigma_data 1 is plain v to the bit. */
static void edm_cases(void) {
    dd_schedule s;
    ts_err e = {0};
    if (dd_schedule_init(&s, 1000, &e)) { CHECK("dd_schedule_init", 0, "%s", e.msg); return; }
    CHECK("dd_schedule_init: sigma_data 1 (plain v)", s.sigma_data == 1, "%g", s.sigma_data);
    enum { n = 8192 };
    float *x0 = malloc(n * sizeof *x0), *eps = malloc(n * sizeof *eps), *xt = malloc(n * sizeof *xt), *out = malloc(n * sizeof *out),
          *back = malloc(n * sizeof *back), *plain = malloc(n * sizeof *plain), *ref = malloc(n * sizeof *ref);
    const double ds[] = {0.3, 0.5, 2};
    const int ts[] = {0, 5, 40, 150, 500, 999};
    for (int di = 0; di < 3; di++)
        for (int ti = 0; ti < 6; ti++) {
            double d = ds[di];
            int t = ts[ti];
            ts_rng r;
            rng_stream(&r, 11, (uint64_t)(di * 16 + ti));
            for (int i = 0; i < n; i++) x0[i] = (float)(d * rng_normal(&r)), eps[i] = (float)rng_normal(&r);
            dd_q_sample(&s, t, x0, eps, xt, n);
            double ab = s.abar[t], sigma = sqrt((1 - ab) / ab);
            double c_skip = d * d / (sigma * sigma + d * d), c_out = sigma * d / sqrt(sigma * sigma + d * d);
            s.sigma_data = d;
            dd_target(&s, DD_PRED_V, t, x0, eps, out, n);
            double var = 0;
            for (int i = 0; i < n; i++) {
                double x = (double)x0[i] + sigma * eps[i];
                ref[i] = (float)(-((double)x0[i] - c_skip * x) / c_out);
                var += (double)out[i] * out[i];
            }
            var /= n;
            char what[200];
            double er = th_normalized_error(out, ref, n);
            snprintf(what, sizeof what, "sigma_data %.1f, t %d: the v target is EDM's -F (normalized error < 1e-5)", d, t);
            CHECK(what, er < 1e-5, "error %.3g", er);
            snprintf(what, sizeof what, "sigma_data %.1f, t %d: the target's variance is 1 for data of deviation %.1f (within 0.06)", d, t, d);
            CHECK(what, fabs(var - 1) < 0.06, "variance %.4f", var);
            /* an arbitrary output: EDM's x0 = c_skip x + c_out F with F = -output, against the sampler's eps turned back into x0 */
            for (int i = 0; i < n; i++) out[i] = (float)(0.7 * out[i] + 0.3 * rng_normal(&r));
            dd_eps_of_output(&s, DD_PRED_V, t, xt, out, back, n);
            dd_predict_x0(&s, t, xt, back, back, n, 0);
            for (int i = 0; i < n; i++) ref[i] = (float)(c_skip * ((double)xt[i] / sqrt(ab)) - c_out * out[i]);
            er = th_normalized_error(back, ref, n);
            /* at t = 0 the eps divides by sigma = 0.01 and x0 multiplies it back: float rounding of eps, magnified */
            snprintf(what, sizeof what, "sigma_data %.1f, t %d: the sampler's x0 from a v output is EDM's c_skip x + c_out F (normalized error < 1e-4)", d, t);
            CHECK(what, er < 1e-4, "error %.3g", er);
            dd_target(&s, DD_PRED_V, t, x0, eps, out, n);
            dd_eps_of_output(&s, DD_PRED_V, t, xt, out, back, n);
            er = th_normalized_error(back, eps, n);
            snprintf(what, sizeof what, "sigma_data %.1f, t %d: the exact target's eps is the noise (normalized error < 1e-3)", d, t);
            CHECK(what, er < 1e-3, "error %.3g", er);
            s.sigma_data = 1;
        }
    ts_rng r;
    rng_seed(&r, 5);
    for (int i = 0; i < n; i++) x0[i] = (float)(0.3 * rng_normal(&r)), eps[i] = (float)rng_normal(&r);
    dd_q_sample(&s, 200, x0, eps, xt, n);
    double a = s.sqrt_abar[200], b = s.sqrt_1m_abar[200];
    for (int i = 0; i < n; i++) plain[i] = (float)(a * eps[i] - b * x0[i]);
    dd_target(&s, DD_PRED_V, 200, x0, eps, out, n);
    int same = !memcmp(out, plain, n * sizeof *out);
    for (int i = 0; i < n; i++) plain[i] = (float)(a * out[i] + b * xt[i]);
    dd_eps_of_output(&s, DD_PRED_V, 200, xt, out, back, n);
    same = same && !memcmp(back, plain, n * sizeof *back);
    CHECK("sigma_data 1: the v target and its eps are plain v's, bit for bit (models of before it sample the same)", same, "differ");
    free(x0), free(eps), free(xt), free(out), free(back), free(plain), free(ref);
    dd_schedule_free(&s);
}

/* The mirror-averaged prediction against two plain forwards of the batch (x and M x, each its own
 * call), exact equivariance out(M x) = M out(x), and a plain model that is not equivariant (so the
 * check can fail), in both plane modes. */
static void mirror_average_cases(void) {
    for (int cross = 1; cross >= 0; cross--) {
        int C = 4, R = 8, B = 2;
        unet_config c = {0};
        c.in_channels = c.out_channels = cross ? C : 3 * C;
        c.model_channels = 32, c.num_res_blocks = 1, c.levels = 2, c.channel_mult[0] = 1, c.channel_mult[1] = 1;
        c.n_attention = 1, c.attention_ds[0] = 2, c.num_head_channels = 16, c.use_scale_shift_norm = 1, c.cross = cross;
        unet u;
        ts_err e = {0};
        if (unet_build(&u, &c, &e) || unet_reserve(&u, 2 * B, R, 0, &e)) { CHECK("model builds", 0, "%s", e.msg); return; }
        unet_reset(&u, 13);
        ts_rng r;
        rng_seed(&r, 29);
        /* the zero-initialised output conv would make every prediction 0 */
        for (size_t i = 0; i < u.arena.total; i++) u.arena.params[i] += 0.05f * (float)rng_normal(&r);
        size_t per = 3 * (size_t)C * R * R, n = (size_t)B * per;
        float *x = malloc(n * sizeof *x), *mx = malloc(n * sizeof *mx), *plain = malloc(n * sizeof *plain), *plain_m = malloc(n * sizeof *plain_m),
              *ref = malloc(n * sizeof *ref), *out = malloc(n * sizeof *out), *out_m = malloc(n * sizeof *out_m),
              *work = malloc(dd_mirror_work_size(&u, B, R) * sizeof *work), tt[2] = {37, 512};
        for (size_t i = 0; i < n; i++) x[i] = (float)rng_normal(&r);
        for (int b = 0; b < B; b++) triplane_mirror_x(mx + b * per, x + b * per, C, R);
        t4 in = {x, cross ? 3 * B : B, c.in_channels, R, R}, in_m = in;
        in_m.d = mx;
        memcpy(plain, unet_forward(&u, in, tt, NULL).d, n * sizeof *plain);
        memcpy(plain_m, unet_forward(&u, in_m, tt, NULL).d, n * sizeof *plain_m);
        for (int b = 0; b < B; b++) triplane_mirror_x(ref + b * per, plain_m + b * per, C, R);
        for (size_t i = 0; i < n; i++) ref[i] = 0.5f * (plain[i] + ref[i]);
        int rc = dd_mirror_averaged_forward(&u, x, B, R, tt, out, work) | dd_mirror_averaged_forward(&u, mx, B, R, tt, out_m, work);
        double scale = 0, avg_err = 0, equi_err = 0, plain_err = 0;
        for (size_t i = 0; i < n; i++) scale = th_fmax(scale, fabs(ref[i]));
        for (size_t i = 0; i < n; i++) avg_err = th_fmax(avg_err, fabs(out[i] - ref[i]));
        for (int b = 0; b < B; b++) { /* M out(x) against out(M x), and the same for the plain model */
            triplane_mirror_x(work, out + b * per, C, R);
            triplane_mirror_x(work + per, plain + b * per, C, R);
            for (size_t i = 0; i < per; i++)
                equi_err = th_fmax(equi_err, fabs(work[i] - out_m[b * per + i])), plain_err = th_fmax(plain_err, fabs(work[per + i] - plain_m[b * per + i]));
        }
        char what[200];
        snprintf(what, sizeof what, "mirror average (%s): (u(x) + M u(M x)) / 2 of two separate forwards (normalized < 1e-5)", cross ? "crossplane" : "concat");
        CHECK(what, !rc && scale > 0 && avg_err / scale < 1e-5, "error %.3g of %.3g", avg_err, scale);
        snprintf(what, sizeof what, "mirror average (%s): out(M x) = M out(x) (normalized < 1e-5), where the plain model is 1e-2 off or more",
                 cross ? "crossplane" : "concat");
        CHECK(what, !rc && equi_err / scale < 1e-5 && plain_err / scale > 1e-2, "averaged %.3g, plain %.3g of %.3g", equi_err, plain_err, scale);
        free(x), free(mx), free(plain), free(plain_m), free(ref), free(out), free(out_m), free(work);
        unet_free(&u);
    }
}

/* Self-conditioning's input: each image's x channels then the estimate's,
 * zeros before the first estimate; a step reads the estimate made at the
 * step before it, also when it is asked twice at its t (a guidance gradient,
 * then the step), and a reset forgets it. Against the layout written out. */
static int estimate_part_is(const float *in, int images, size_t len, const float *want) {
    for (int i = 0; i < images; i++)
        for (size_t j = 0; j < len; j++)
            if (in[(2 * (size_t)i + 1) * len + j] != (want ? want[(size_t)i * len + j] : 0.0f)) return 0;
    return 1;
}

static void selfcond_cases(void) {
    enum { B = 2, IMAGES = 3, LEN = 5 };
    size_t per = (size_t)IMAGES * LEN, n = (size_t)B * per;
    float x[B * IMAGES * LEN], e1[B * IMAGES * LEN], e2[B * IMAGES * LEN], e3[B * IMAGES * LEN];
    for (size_t i = 0; i < n; i++) x[i] = (float)i + 0.5f, e1[i] = 100.0f + (float)i, e2[i] = 200.0f + (float)i, e3[i] = 300.0f + (float)i;
    float in[2 * B * IMAGES * LEN];
    dd_selfcond_concat(in, x, e1, B * IMAGES, LEN);
    int layout = 1;
    for (int i = 0; i < B * IMAGES; i++)
        for (int j = 0; j < LEN; j++)
            layout &= in[(2 * i) * LEN + j] == x[i * LEN + j] && in[(2 * i + 1) * LEN + j] == e1[i * LEN + j];
    CHECK("self-conditioning input: image i is x's channels, then the estimate's ([image][2C][R][R])", layout, "layout differs");
    dd_selfcond s;
    if (dd_selfcond_init(&s, B, per, IMAGES)) { CHECK("self-conditioning state allocates", 0, "out of memory"); return; }
    const float *a = dd_selfcond_input(&s, x, B, 40);
    int first_zero = estimate_part_is(a, B * IMAGES, LEN, NULL), x_kept = !memcmp(a, x, LEN * sizeof *x);
    dd_selfcond_record(&s, e1, B, 40);
    int again_zero = estimate_part_is(dd_selfcond_input(&s, x, B, 40), B * IMAGES, LEN, NULL); /* the same t: still what came before it */
    dd_selfcond_record(&s, e2, B, 40);
    int next_e2 = estimate_part_is(dd_selfcond_input(&s, x, B, 30), B * IMAGES, LEN, e2);
    dd_selfcond_record(&s, e3, B, 30);
    int same_t_e2 = estimate_part_is(dd_selfcond_input(&s, x, B, 30), B * IMAGES, LEN, e2);
    int then_e3 = estimate_part_is(dd_selfcond_input(&s, x, B, 20), B * IMAGES, LEN, e3);
    dd_selfcond_reset(&s);
    int reset_zero = estimate_part_is(dd_selfcond_input(&s, x, B, 999), B * IMAGES, LEN, NULL);
    CHECK("self-conditioning: zeros at a trajectory's first step, x kept", first_zero && x_kept, "zero %d, x %d", first_zero, x_kept);
    CHECK("self-conditioning: a second call at the same t reads what the step before made, not its own", again_zero && same_t_e2, "%d %d", again_zero,
          same_t_e2);
    CHECK("self-conditioning: each step reads the last estimate of the step before it", next_e2 && then_e3, "%d %d", next_e2, then_e3);
    CHECK("self-conditioning: a reset starts a trajectory with zeros", reset_zero, "not zero");
    dd_selfcond_free(&s);
}

int main(void) {
    TEST_BEGIN();
    draw_t_cases();
    edm_cases();
    h5file f;
    ts_err e = {0};
    if (h5_open_read(&f, FIX, &e)) { printf("FAIL fixture: %s\n", e.msg); return 1; }
    schedule_cases(&f, 1000);
    schedule_cases(&f, 50);
    lowpass_cases(&f);
    h5_close(&f);
    structure_grad_cases();
    classifier_grad_cases();
    classifier_grad_x0_cases();
    mirror_average_cases();
    selfcond_cases();
    sampler_distribution_cases();
    nan_cases();
    return TEST_END();
}
