/* diffusion.h — DDPM with guided-diffusion's linear schedule: betas from
 * 1e-4 to 0.02 for T = 1000, both scaled by 1000 / T otherwise; epsilon
 * prediction; ancestral sampling with the posterior variance ("fixed
 * small") and the predicted x0 clipped to [-1, 1]. Schedule in double. */
#ifndef TS_NN_DIFFUSION_H
#define TS_NN_DIFFUSION_H

#include <stddef.h>

#include "core/rng.h"

typedef struct {
    int T;
    double *beta, *abar;      /* [T]: beta_t and alpha-bar_t = prod (1 - beta) */
} ddpm;

int ddpm_init(ddpm *d, int T);
void ddpm_free(ddpm *d);
/* x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps, over n values */
void ddpm_q_sample(const ddpm *d, int t, const float *x0, const float *eps, float *xt, size_t n);
/* One reverse step from x_t given the predicted eps: x_{t-1} into out
 * (noise from r unless t = 0). */
void ddpm_p_step(const ddpm *d, int t, const float *xt, const float *eps, float *out, size_t n, ts_rng *r);

#endif
