/* selfcond.h — self-conditioning (Chen, Zhang & Hinton, "Analog Bits", 2022):
 * the model reads, beside x_t, its own previous estimate of x0, so that each
 * reverse step refines the last one's shape instead of guessing it again
 * from x_t alone.
 *
 * The model's input is each image's channels of x_t followed by the same
 * channels of the estimate: [image][2 C][R][R]. In training, the estimate is
 * zero (half of the items) or the model's own clipped x0 estimate from a
 * first forward with a zero estimate, held (no gradient). While sampling, it
 * is the estimate the model made at the previous, larger t of the same
 * trajectory (zero at its first step); two calls at the same t (a guidance
 * gradient and the step after it) both read the one from before that t. */
#ifndef TS_DIFFUSION_SELFCOND_H
#define TS_DIFFUSION_SELFCOND_H

#include <stddef.h>

/* in[i] = [x's image i (len floats) | est's image i (len floats)] for images
 * i < images; est NULL: zeros */
void dd_selfcond_concat(float *in, const float *x, const float *est, int images, size_t len);

typedef struct {
    float *in;     /* the model's input: [B per-item images][2 C][R][R] */
    float *held;   /* the estimate this t reads, [B][per] */
    float *latest; /* the last estimate made, [B][per] */
    int t_latest;  /* the t it was made at (-1: none yet) */
    int t_held;    /* the t of the calls reading `held` (-1: none yet) */
    int has_held;  /* held is an estimate (else the calls at t_held read zeros) */
    size_t per;    /* floats of one item */
    int images_per; /* images per item: 3 (cross-plane) or 1 (concat) */
} dd_selfcond;

/* For up to B items of per floats, each images_per images. Returns 0, -1 out of memory. */
int dd_selfcond_init(dd_selfcond *s, int B, size_t per, int images_per);
void dd_selfcond_free(dd_selfcond *s);
/* a new trajectory: no estimate yet */
void dd_selfcond_reset(dd_selfcond *s);
/* The model's input for the B items x at t: the estimate made at the last
 * larger t (zeros before the first, and always when none is recorded). */
const float *dd_selfcond_input(dd_selfcond *s, const float *x, int B, int t);
/* The estimate the model just made at t (B items), for the steps after it. */
void dd_selfcond_record(dd_selfcond *s, const float *x0_hat, int B, int t);

#endif
