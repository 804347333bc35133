/* mlp.h — the two point-wise models.
 *
 * PointNet classifier: a shared per-point MLP (widths mlp[0..2], default
 * 64-128-1024; ReLU after the first two, none before the pool, as
 * PointNet's feature net), max over the points, then FC fc[0], fc[1]
 * (default 512-256) with ReLU and a final FC to k classes. The pooled
 * global feature and the last hidden layer are kept for FID-style scores.
 *
 * Occupancy decoder (docs/conventions.md §1): the triplane feature of a point (sum of
 * the three bilinear samples), Fourier features [sin 2 pi f B, cos 2 pi f B]
 * with a fixed Gaussian B (scale 1; a parameter never given a gradient),
 * three FC layers of `hidden` with ReLU, and one output value (occupancy
 * or logit). Backward gives the gradient to the MLP and to the planes. */
#ifndef TS_NN_MLP_H
#define TS_NN_MLP_H

#include "core/err.h"
#include "nn/layers.h"

typedef struct {
    int mlp[3], fc[2], classes;
    nn_arena arena;
    nn_linear l[3], f[3];
    int B, N;
    nn_buf h[5], dh[5], pooled, dpooled, argmax;
    float *hidden; /* [B][fc[1]] after ReLU */
} pointnet;
int pointnet_build(pointnet *p, const int mlp[3], const int fc[2], int classes, uint64_t seed, ts_err *err);
void pointnet_free(pointnet *p);
/* pts[B][N][3] -> logits[B][classes]; p->pooled.d holds [B][mlp[2]].
 * NULL when its buffers cannot grow (nn_out_of_memory says so). */
float *pointnet_forward(pointnet *p, const float *pts, int B, int N);
/* 0, or -1 out of memory */
int pointnet_backward(pointnet *p, const float *dlogits);

typedef struct {
    int C, R, M, hidden;
    nn_arena *a;      /* where its weights live (owned only when built by decoder_build) */
    nn_arena own;
    size_t basis;
    nn_linear l[4];
    int frozen;       /* backward gives no weight gradients (fitting planes to a fixed decoder) */
    const float *planes, *pts;
    size_t N;
    nn_buf feat, four, a1[3], dfeat, dh;
} decoder;
/* Registers the weights (fourier.basis, fc1, fc2, fc3, out) in an arena that
 * is allocated afterwards; decoder_reset then draws them. */
void decoder_register(decoder *d, nn_arena *a, int C, int R, int M, int hidden);
void decoder_reset(decoder *d, uint64_t seed);
/* The decoder in an arena of its own. */
int decoder_build(decoder *d, int C, int R, int M, int hidden, uint64_t seed, ts_err *err);
/* A second decoder over the same weights with buffers of its own (one per thread). */
void decoder_view(decoder *dst, const decoder *src);
void decoder_free(decoder *d);
/* planes[3][C][R][R], pts[N][3] -> out[N]; NULL out of memory */
float *decoder_forward(decoder *d, const float *planes, const float *pts, size_t N);
/* weight gradients into the arena unless frozen; dplanes[3][C][R][R] += (if not NULL).
 * 0, or -1 out of memory */
int decoder_backward(decoder *d, const float *dout, float *dplanes);

#endif
