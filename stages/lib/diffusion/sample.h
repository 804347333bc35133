/* sample.h — the reverse process over a batch of triplanes, shared by
 * train's samples and translate: DDPM ancestral steps on every timestep or
 * DDIM steps on a spaced sub-sequence, from index `from` down to x0, with
 * an optional guidance gradient at each step.
 *
 * Guidance (paper eq. 12): guide() returns g = sum of eta * grad L (the
 * gradient of the weighted guidance losses at x_t). Form "paper": x_t <- x_t
 * - g, then the ordinary step from the guided x_t. Form "variance"
 * (guided-diffusion's condition_mean, condition_score for DDIM): the step's
 * mean moves by variance * (-g), i.e. by Sigma_t grad log p.
 *
 * Each triplane b draws its noise from rngs[b] alone, so its result does
 * not depend on which others share its batch. */
#ifndef TS_DIFFUSION_SAMPLE_H
#define TS_DIFFUSION_SAMPLE_H

#include <stddef.h>

#include "core/err.h"
#include "core/progress.h"
#include "core/rng.h"
#include "diffusion/schedule.h"

enum { DD_SAMPLER_DDPM = 0, DD_SAMPLER_DDIM = 1 };
enum { DD_GUIDE_PAPER = 0, DD_GUIDE_VARIANCE = 1 };

/* eps[B][per] = the model's prediction at (x, t) */
typedef int (*dd_eps_fn)(void *ctx, const float *x, int B, int t, float *eps, ts_err *err);
/* g[B][per] = the weighted guidance gradient at (x, t); *active = 0 when there is none at this t */
typedef int (*dd_guide_fn)(void *ctx, const float *x, int B, int t, float *g, int *active, ts_err *err);
/* called after each step with the new x at index t_next (-1: x0); it may
 * change x (a projection such as ILVR's) */
typedef void (*dd_step_cb)(void *ctx, float *x, int B, int t_next);

typedef struct {
    const dd_schedule *sched;
    int sampler, var_kind, guidance_form;
    double ddim_eta;
    int ddim_steps;        /* DDIM: timesteps over [0, from] */
    dd_eps_fn eps;
    dd_guide_fn guide;     /* NULL: unguided */
    dd_step_cb after_step; /* NULL: none */
    void *ctx;
    ts_progress *progress; /* advanced by one per step if not NULL */
    long *progress_done;
    const char *progress_extra;
} dd_sampler;

/* The timesteps the sampler visits from `from` (descending, into out[from + 1]); returns their count. */
int dd_sampler_timesteps(const dd_sampler *s, int from, int *out);
/* x[B][per] at index `from` -> x0 in place. */
int dd_sample(const dd_sampler *s, float *x, int B, size_t per, int from, ts_rng *rngs, ts_err *err);

#endif
