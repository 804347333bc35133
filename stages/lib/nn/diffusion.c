#include "nn/diffusion.h"

#include <math.h>
#include <stdlib.h>

int ddpm_init(ddpm *d, int T) {
    d->T = T;
    d->beta = malloc((size_t)T * sizeof *d->beta);
    d->abar = malloc((size_t)T * sizeof *d->abar);
    if (!d->beta || !d->abar) return -1;
    double scale = 1000.0 / T, b0 = scale * 1e-4, b1 = scale * 0.02, a = 1;
    for (int t = 0; t < T; t++) {
        d->beta[t] = T > 1 ? b0 + (b1 - b0) * t / (T - 1) : b0; /* numpy.linspace */
        a *= 1 - d->beta[t];
        d->abar[t] = a;
    }
    return 0;
}

void ddpm_free(ddpm *d) {
    free(d->beta);
    free(d->abar);
    d->beta = d->abar = NULL;
}

void ddpm_q_sample(const ddpm *d, int t, const float *x0, const float *eps, float *xt, size_t n) {
    double a = sqrt(d->abar[t]), b = sqrt(1 - d->abar[t]);
    for (size_t i = 0; i < n; i++) xt[i] = (float)(a * x0[i] + b * eps[i]);
}

void ddpm_p_step(const ddpm *d, int t, const float *xt, const float *eps, float *out, size_t n, ts_rng *r) {
    double ab = d->abar[t], abp = t > 0 ? d->abar[t - 1] : 1.0, beta = d->beta[t];
    /* posterior q(x_{t-1} | x_t, x0): mean c0 x0 + c1 x_t, variance beta (1 - abar_{t-1}) / (1 - abar_t) */
    double c0 = beta * sqrt(abp) / (1 - ab), c1 = (1 - abp) * sqrt(1 - beta) / (1 - ab);
    double var = beta * (1 - abp) / (1 - ab), sd = t > 0 ? sqrt(var) : 0;
    double s_recip = sqrt(1 / ab), s_recipm1 = sqrt(1 / ab - 1);
    for (size_t i = 0; i < n; i++) {
        double x0 = s_recip * xt[i] - s_recipm1 * eps[i];
        x0 = x0 < -1 ? -1 : x0 > 1 ? 1 : x0;
        double m = c0 * x0 + c1 * xt[i];
        out[i] = (float)(t > 0 ? m + sd * rng_normal(r) : m);
    }
}
