#include "diffusion/schedule.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int dd_schedule_init(dd_schedule *s, int T, ts_err *err) {
    memset(s, 0, sizeof *s);
    if (T < 2) return ts_fail(err, TS_EINPUT, "diffusion steps: %d, at least 2 needed", T);
    double **arr[] = {&s->beta, &s->abar, &s->abar_prev, &s->sqrt_abar, &s->sqrt_1m_abar, &s->sqrt_recip_abar, &s->sqrt_recipm1_abar,
                      &s->post_var, &s->post_log_var_clipped, &s->post_coef1, &s->post_coef2};
    for (size_t i = 0; i < sizeof arr / sizeof *arr; i++)
        if (!(*arr[i] = malloc((size_t)T * sizeof(double)))) {
            dd_schedule_free(s);
            return ts_fail(err, TS_EINTERNAL, "out of memory for a schedule of %d steps", T);
        }
    s->T = T;
    s->sigma_data = 1;
    double scale = 1000.0 / T, b0 = scale * 1e-4, b1 = scale * 0.02, a = 1;
    for (int t = 0; t < T; t++) {
        s->beta[t] = b0 + (b1 - b0) * t / (T - 1); /* numpy.linspace */
        s->abar_prev[t] = a;
        a *= 1 - s->beta[t];
        s->abar[t] = a;
    }
    for (int t = 0; t < T; t++) {
        double ab = s->abar[t], abp = s->abar_prev[t], b = s->beta[t];
        s->sqrt_abar[t] = sqrt(ab);
        s->sqrt_1m_abar[t] = sqrt(1 - ab);
        s->sqrt_recip_abar[t] = sqrt(1 / ab);
        s->sqrt_recipm1_abar[t] = sqrt(1 / ab - 1);
        s->post_var[t] = b * (1 - abp) / (1 - ab);
        s->post_coef1[t] = b * sqrt(abp) / (1 - ab);
        s->post_coef2[t] = (1 - abp) * sqrt(1 - b) / (1 - ab);
    }
    /* log of the posterior variance with index 0 (variance 0) replaced by index 1 */
    for (int t = 0; t < T; t++) s->post_log_var_clipped[t] = log(s->post_var[t ? t : 1]);
    return TS_OK;
}

void dd_schedule_free(dd_schedule *s) {
    double *arr[] = {s->beta, s->abar, s->abar_prev, s->sqrt_abar, s->sqrt_1m_abar, s->sqrt_recip_abar, s->sqrt_recipm1_abar,
                     s->post_var, s->post_log_var_clipped, s->post_coef1, s->post_coef2};
    for (size_t i = 0; i < sizeof arr / sizeof *arr; i++) free(arr[i]);
    memset(s, 0, sizeof *s);
}

double dd_model_variance(const dd_schedule *s, int t, int kind) {
    if (kind == DD_VAR_LARGE) return t ? s->beta[t] : s->post_var[1];
    return s->post_var[t];
}

void dd_q_sample(const dd_schedule *s, int t, const float *x0, const float *eps, float *xt, size_t n) {
    double a = s->sqrt_abar[t], b = s->sqrt_1m_abar[t];
    for (size_t i = 0; i < n; i++) xt[i] = (float)(a * x0[i] + b * eps[i]);
}

void dd_q_step(const dd_schedule *s, int t, const float *xprev, const float *eps, float *xt, size_t n) {
    double a = sqrt(1 - s->beta[t]), b = sqrt(s->beta[t]);
    for (size_t i = 0; i < n; i++) xt[i] = (float)(a * xprev[i] + b * eps[i]);
}

static inline double x0_of(const dd_schedule *s, int t, double xt, double eps, int clip) {
    double x0 = s->sqrt_recip_abar[t] * xt - s->sqrt_recipm1_abar[t] * eps;
    if (clip) x0 = x0 < -1 ? -1 : x0 > 1 ? 1 : x0;
    return x0;
}

void dd_predict_x0(const dd_schedule *s, int t, const float *xt, const float *eps, float *x0, size_t n, int clip) {
    for (size_t i = 0; i < n; i++) x0[i] = (float)x0_of(s, t, xt[i], eps[i], clip);
}

void dd_posterior_mean(const dd_schedule *s, int t, const float *x0, const float *xt, float *mean, size_t n) {
    double c1 = s->post_coef1[t], c2 = s->post_coef2[t];
    for (size_t i = 0; i < n; i++) mean[i] = (float)(c1 * x0[i] + c2 * xt[i]);
}

double dd_p_mean(const dd_schedule *s, int t, const float *xt, const float *eps, float *mean, size_t n, int var_kind) {
    double c1 = s->post_coef1[t], c2 = s->post_coef2[t];
    for (size_t i = 0; i < n; i++) mean[i] = (float)(c1 * x0_of(s, t, xt[i], eps[i], 1) + c2 * xt[i]);
    return dd_model_variance(s, t, var_kind);
}

void dd_ddpm_step(const dd_schedule *s, int t, const float *xt, const float *eps, const float *shift, float *out, size_t n, int var_kind,
                  ts_rng *r) {
    double c1 = s->post_coef1[t], c2 = s->post_coef2[t], var = dd_model_variance(s, t, var_kind);
    /* guided-diffusion draws with exp(0.5 log_variance): the clipped log for "small" */
    double sd = t > 0 ? exp(0.5 * (var_kind == DD_VAR_LARGE ? log(var) : s->post_log_var_clipped[t])) : 0;
    for (size_t i = 0; i < n; i++) {
        double m = c1 * x0_of(s, t, xt[i], eps[i], 1) + c2 * xt[i];
        if (shift) m += var * shift[i];
        out[i] = (float)(t > 0 ? m + sd * rng_normal(r) : m);
    }
}

void dd_ddim_step(const dd_schedule *s, int t, int t_prev, const float *xt, const float *eps, float *out, size_t n, double eta, ts_rng *r) {
    double ab = s->abar[t], abp = t_prev >= 0 ? s->abar[t_prev] : 1.0;
    double sigma = eta * sqrt((1 - abp) / (1 - ab)) * sqrt(1 - ab / abp);
    double ce = sqrt(fmax(0.0, 1 - abp - sigma * sigma)), ca = sqrt(abp);
    int noisy = t_prev >= 0 && sigma > 0;
    for (size_t i = 0; i < n; i++) {
        double x0 = x0_of(s, t, xt[i], eps[i], 1);
        double e = (s->sqrt_recip_abar[t] * xt[i] - x0) / s->sqrt_recipm1_abar[t];
        double m = ca * x0 + ce * e;
        out[i] = (float)(noisy ? m + sigma * rng_normal(r) : m);
    }
}

int dd_spaced_timesteps(int last, int count, int *out) {
    int size = last + 1, n = 0;
    if (count > size) count = size;
    if (count < 1) return 0;
    double stride = count > 1 ? (double)(size - 1) / (count - 1) : 1;
    int prev = -1;
    for (int i = 0; i < count; i++) {
        int v = (int)nearbyint(i * stride); /* Python round(): ties to even */
        if (v != prev) out[n++] = v, prev = v;
    }
    for (int i = 0; i < n / 2; i++) {
        int tmp = out[i];
        out[i] = out[n - 1 - i], out[n - 1 - i] = tmp;
    }
    return n;
}

int dd_prediction_of(const char *name) {
    if (!strcmp(name, "eps")) return DD_PRED_EPS;
    if (!strcmp(name, "x0")) return DD_PRED_X0;
    if (!strcmp(name, "v")) return DD_PRED_V;
    return -1;
}

const char *dd_prediction_name(int pred) { return pred == DD_PRED_X0 ? "x0" : pred == DD_PRED_V ? "v" : "eps"; }

void dd_target(const dd_schedule *s, int pred, int t, const float *x0, const float *eps, float *target, size_t n) {
    if (pred == DD_PRED_EPS) { memmove(target, eps, n * sizeof *target); return; }
    if (pred == DD_PRED_X0) { memmove(target, x0, n * sizeof *target); return; }
    if (s->sigma_data != 1) { /* EDM's -F target: (d^2 eps - sigma x0) / (d sqrt(sigma^2 + d^2)) */
        double d = s->sigma_data, sg = s->sqrt_recipm1_abar[t], q = d * sqrt(sg * sg + d * d);
        for (size_t i = 0; i < n; i++) target[i] = (float)((d * d * eps[i] - sg * x0[i]) / q);
        return;
    }
    double a = s->sqrt_abar[t], b = s->sqrt_1m_abar[t];
    for (size_t i = 0; i < n; i++) target[i] = (float)(a * eps[i] - b * x0[i]);
}

void dd_eps_of_output(const dd_schedule *s, int pred, int t, const float *xt, const float *out, float *eps, size_t n) {
    if (pred == DD_PRED_EPS) {
        if (eps != out) memcpy(eps, out, n * sizeof *eps);
        return;
    }
    if (pred == DD_PRED_X0) {
        double ra = s->sqrt_recip_abar[t], rm = s->sqrt_recipm1_abar[t];
        for (size_t i = 0; i < n; i++) eps[i] = (float)((ra * xt[i] - out[i]) / rm);
        return;
    }
    if (s->sigma_data != 1) { /* EDM's x0 = c_skip x_t / sqrt(abar) - c_out v, then eps as from an x0 prediction */
        double d = s->sigma_data, ra = s->sqrt_recip_abar[t], sg = s->sqrt_recipm1_abar[t];
        double cs = d * d / (sg * sg + d * d), co = sg * d / sqrt(sg * sg + d * d);
        for (size_t i = 0; i < n; i++) {
            double x0 = cs * ra * xt[i] - co * out[i];
            eps[i] = (float)((ra * xt[i] - x0) / sg);
        }
        return;
    }
    double a = s->sqrt_abar[t], b = s->sqrt_1m_abar[t];
    for (size_t i = 0; i < n; i++) eps[i] = (float)(a * out[i] + b * xt[i]);
}

double dd_loss_weight(const dd_schedule *s, int pred, int t, double gamma) {
    if (gamma <= 0) return 1;
    double snr = s->abar[t] / (1 - s->abar[t]), m = snr < gamma ? snr : gamma;
    return pred == DD_PRED_EPS ? m / snr : pred == DD_PRED_X0 ? m : m / (snr + 1);
}

int dd_draw_t(const dd_schedule *s, ts_rng *r, int focus_t, double focus_fraction) {
    if (focus_t > 0 && rng_uniform(r) < focus_fraction) return rng_int(r, 0, (focus_t < s->T ? focus_t : s->T) - 1);
    return rng_int(r, 0, s->T - 1);
}
