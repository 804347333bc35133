/* schedule.h — the DDPM arithmetic of guided-diffusion's GaussianDiffusion
 * (linear beta schedule, epsilon prediction, sigma not learned), in double:
 * the schedule and posterior coefficients, q_sample and the forward chain,
 * p_mean_variance from an epsilon prediction with the fixed small or fixed
 * large variance, ancestral DDPM steps and DDIM steps on any decreasing
 * sub-sequence of timesteps.
 *
 * Timesteps are guided-diffusion's indices 0..T-1: index t is the paper's
 * step t+1 (x at index t has had t+1 noising steps). */
#ifndef TS_DIFFUSION_SCHEDULE_H
#define TS_DIFFUSION_SCHEDULE_H

#include <stddef.h>

#include "core/err.h"
#include "core/rng.h"

enum { DD_VAR_SMALL = 0, DD_VAR_LARGE = 1 };
/* What the network predicts: the noise (DDPM), the clean planes (Sin3DM's
 * choice for little data) or v = sqrt(abar) eps - sqrt(1 - abar) x0. v is
 * Karras et al.'s (EDM, 2022) preconditioned output for data of standard
 * deviation 1; with the schedule's sigma_data d != 1 it is EDM's for data of
 * deviation d: x0 = c_skip x_t / sqrt(abar) - c_out v with sigma^2 =
 * 1/abar - 1, c_skip = d^2 / (sigma^2 + d^2), c_out = sigma d / sqrt(sigma^2 + d^2),
 * so the estimate passes x_t through below the noise level of the data and
 * predicts x0 above it, and the target has unit variance at every t. */
enum { DD_PRED_EPS = 0, DD_PRED_X0 = 1, DD_PRED_V = 2 };

typedef struct {
    int T;
    /* [T] each, as the arrays of GaussianDiffusion.__init__ */
    double *beta, *abar, *abar_prev, *sqrt_abar, *sqrt_1m_abar, *sqrt_recip_abar, *sqrt_recipm1_abar;
    double *post_var, *post_log_var_clipped, *post_coef1, *post_coef2;
    double sigma_data; /* v's data deviation (EDM's sigma_data): 1 after init */
} dd_schedule;

/* guided-diffusion's "linear" schedule: betas from 1e-4 to 0.02 for
 * T = 1000, both scaled by 1000 / T otherwise (numpy.linspace). */
int dd_schedule_init(dd_schedule *s, int T, ts_err *err);
void dd_schedule_free(dd_schedule *s);

/* The model's variance at t: small = the posterior variance, large = beta_t
 * with index 0 replaced by the posterior variance at 1 (log variance clipped
 * the same way guided-diffusion does). */
double dd_model_variance(const dd_schedule *s, int t, int kind);

/* x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps */
void dd_q_sample(const dd_schedule *s, int t, const float *x0, const float *eps, float *xt, size_t n);
/* one forward step of the chain: x_t = sqrt(1 - beta_t) x_{t-1} + sqrt(beta_t) eps */
void dd_q_step(const dd_schedule *s, int t, const float *xprev, const float *eps, float *xt, size_t n);
/* x0 = sqrt(1/abar_t) x_t - sqrt(1/abar_t - 1) eps, clipped to [-1, 1] if clip */
void dd_predict_x0(const dd_schedule *s, int t, const float *xt, const float *eps, float *x0, size_t n, int clip);
/* posterior q(x_{t-1} | x_t, x0): mean = coef1 x0 + coef2 x_t */
void dd_posterior_mean(const dd_schedule *s, int t, const float *x0, const float *xt, float *mean, size_t n);
/* p_mean_variance: the mean of p(x_{t-1} | x_t) from eps (x0 predicted and clipped); returns the variance */
double dd_p_mean(const dd_schedule *s, int t, const float *xt, const float *eps, float *mean, size_t n, int var_kind);

/* An ancestral step x_t -> x_{t-1}: mean (+ shift[i] * variance if shift is
 * not NULL: guided-diffusion's condition_mean with shift = grad log p) plus
 * sqrt(variance) noise from r unless t = 0. */
void dd_ddpm_step(const dd_schedule *s, int t, const float *xt, const float *eps, const float *shift, float *out, size_t n, int var_kind,
                  ts_rng *r);
/* A DDIM step from index t to index t_prev (< t; -1: to x0), as
 * guided-diffusion's ddim_sample on a respaced schedule: x0 predicted and
 * clipped, eps re-derived from it, sigma = eta sqrt((1 - abar') / (1 - abar))
 * sqrt(1 - abar / abar'), noise from r where sigma > 0 and t_prev >= 0. */
void dd_ddim_step(const dd_schedule *s, int t, int t_prev, const float *xt, const float *eps, float *out, size_t n, double eta, ts_rng *r);
/* `count` timesteps spaced evenly over [0, last] as guided-diffusion's
 * space_timesteps(T, "ddimN") does for last = T - 1 (always including 0),
 * written in decreasing order; returns how many (duplicates removed). */
int dd_spaced_timesteps(int last, int count, int *out);

/* "eps", "x0" or "v" -> DD_PRED_*; -1 for any other name. */
int dd_prediction_of(const char *name);
const char *dd_prediction_name(int pred);
/* The regression target at t of a network that predicts `pred`, from the
 * clean planes and the noise that made x_t. */
void dd_target(const dd_schedule *s, int pred, int t, const float *x0, const float *eps, float *target, size_t n);
/* The network's output at (x_t, t) as the eps prediction every sampler step
 * takes (guided-diffusion's _predict_eps_from_xstart for x0; for v,
 * eps = sqrt(abar) v + sqrt(1 - abar) x_t, or through EDM's x0 where
 * sigma_data != 1). out may equal eps. */
void dd_eps_of_output(const dd_schedule *s, int pred, int t, const float *xt, const float *out, float *eps, size_t n);
/* The Min-SNR-gamma weight of the loss on `pred`'s target at t (Hang et al.
 * 2023): min(SNR, gamma) / SNR for eps, min(SNR, gamma) for x0,
 * min(SNR, gamma) / (SNR + 1) for v, SNR = abar / (1 - abar); gamma <= 0: 1. */
double dd_loss_weight(const dd_schedule *s, int pred, int t, double gamma);

/* A training timestep: uniform in [0, T), or, with probability
 * focus_fraction, uniform in [0, focus_t) (focus_t <= 0: no focus and no
 * extra draw, so the stream is rng_int(r, 0, T - 1)'s). The draws a
 * translation from N makes are t < N; a focus there buys them training. */
int dd_draw_t(const dd_schedule *s, ts_rng *r, int focus_t, double focus_fraction);

#endif
