/* guidance.h — the two gradients that steer a reverse step (paper §4.3,
 * eq. 12): the structure term ||F(y) - F(f)||^2 through a fixed linear
 * low-pass filter F, and the classifier's cross-entropy for the target
 * domain, each with its gradient with respect to y.
 *
 * F works per plane and channel on R x R images: down by an average over
 * k x k blocks, then up to R x R again, by repeating each block's value
 * (box) or by bilinear interpolation with half-pixel centres and clamped
 * borders (bilinear: PyTorch's interpolate(mode="bilinear",
 * align_corners=False)). Its gradient uses the exact transpose. */
#ifndef TS_DIFFUSION_GUIDANCE_H
#define TS_DIFFUSION_GUIDANCE_H

#include <stddef.h>

#include "core/err.h"
#include "diffusion/schedule.h"
#include "nn/unet.h"

enum { DD_FILTER_BOX = 0, DD_FILTER_BILINEAR = 1 };
enum { DD_REDUCE_SUM = 0, DD_REDUCE_MEAN = 1 };

typedef struct {
    int R, k, kind; /* R divisible by k */
} dd_lowpass;

/* A filter F = up . down on images of R x R, down by k; the message names the param. */
int dd_lowpass_init(dd_lowpass *f, int R, int k, int kind, ts_err *err);
static inline int dd_lowpass_r(const dd_lowpass *f) { return f->R / f->k; }
/* x[n][R][R] -> lo[n][R/k][R/k]: the block averages */
void dd_lowpass_down(const dd_lowpass *f, const float *x, float *lo, size_t n);
/* lo[n][R/k][R/k] -> y[n][R][R] */
void dd_lowpass_up(const dd_lowpass *f, const float *lo, float *y, size_t n);
/* the transposes: dx[n][R][R] = down^T dlo, dlo[n][R/k][R/k] = up^T dy (both overwrite) */
void dd_lowpass_down_t(const dd_lowpass *f, const float *dlo, float *dx, size_t n);
void dd_lowpass_up_t(const dd_lowpass *f, const float *dy, float *dlo, size_t n);

/* The structure loss of one triplane y[n images][R][R] against the
 * low-passed reference given by its down-sampled form ref_lo (F(f) =
 * up(ref_lo)): L = sum (or mean over the n R R values) of (F(y) - F(f))^2.
 * grad[n][R][R] = dL/dy (overwritten). work holds 2 n (R/k)^2 + n R^2 floats. */
double dd_structure_loss(const dd_lowpass *f, const float *y, const float *ref_lo, size_t n, int reduction, float *grad, float *work);

/* The classifier's cross-entropy for `label` of each of B triplanes at
 * timestep t, and its gradient to the input: x holds B triplanes in the
 * classifier's layout (images per triplane: 3 in cross-plane mode, 1 in
 * concat). grad[B][per] overwritten; loss[b] and the target probability
 * prob[b] written if not NULL. The classifier's own gradients accumulate in
 * its arena and are not used. 0; -1 out of memory (nn_out_of_memory says
 * so); -2 more classes than it handles. */
int dd_classifier_grad(unet *cls, t4 x, int t, int label, float *grad, double *loss, double *prob);
/* The same cross-entropy read on the model's estimate of y_0 instead of y_t:
 * x0 = clip((y_t - sqrt(1 - abar_t) eps) / sqrt(abar_t)) with the model's
 * eps held fixed, the classifier at t 0. grad = dL/dy_t through that map:
 * the classifier's gradient at x0 times 1 / sqrt(abar_t), zero where the
 * clip is active. x0[B][per] receives the estimate. Returns as above. */
int dd_classifier_grad_x0(unet *cls, const dd_schedule *s, t4 y, const float *eps, int t, int label, float *x0, float *grad, double *loss,
                          double *prob);
/* The probability of `label` only (no backward pass); 0 or -1 as above. */
int dd_classifier_prob(unet *cls, t4 x, int t, int label, double *prob);

#endif
