/* The objective: a batch of points per shape, the data term through the decoder, the plane regularisers, and a shape's held-out score. */
#include "fit.h"

#include <stdlib.h>
#include <string.h>

#include "nn/ops.h"
#include "nn/optim.h"
#include "nn/triplane.h"

/* ------------------------------------------------------------ the objective */


int batch_reserve(batch_buf *b, size_t n, ts_err *err) {
    if (n <= b->cap) return TS_OK;
    free(b->bp), free(b->bo), free(b->dy);
    b->cap = 0;
    b->bp = ts_malloc(3 * n * sizeof(float), err), b->bo = ts_malloc(n * sizeof(float), err), b->dy = ts_malloc(n * sizeof(float), err);
    if (!b->bp || !b->bo || !b->dy) return ts_wrap(err, "a batch of %zu points", n);
    b->cap = n;
    return TS_OK;
}

void batch_free(batch_buf *b) { free(b->bp), free(b->bo), free(b->dy), free(b->noisy); }

/* P points drawn from the fitting pool: everything but the held-out uniform ones */
void draw_batch(const shape *s, size_t P, ts_rng *r, batch_buf *b) {
    size_t pool = s->n - s->nh, cut = s->nu - s->nh;
    for (size_t i = 0; i < P; i++) {
        size_t k = (size_t)(rng_u64(r) % pool);
        if (k >= cut) k += s->nh;
        memcpy(b->bp + 3 * i, s->pts + 3 * k, 3 * sizeof(float));
        b->bo[i] = s->occ[k];
    }
}

/* data term of one shape's batch (mean, into *loss), adding scale * its
 * gradient to the decoder (unless frozen) and to dplanes */
int data_term(decoder *d, const float *planes, float *dplanes, batch_buf *b, size_t P, const fit_cfg *c, float scale, double *loss,
                     ts_rng *r, ts_err *err) {
    if (c->feature_noise > 0) { /* decoded through noisy planes, so the decoder learns to tolerate the error a sampler leaves */
        if (!b->noisy && !(b->noisy = ts_malloc(c->plane_len * sizeof *b->noisy, err))) return ts_wrap(err, "the noisy planes");
        for (size_t i = 0; i < c->plane_len; i++) b->noisy[i] = planes[i] + (float)(c->feature_noise * rng_normal(r));
        planes = b->noisy;
    }
    float *y = decoder_forward(d, planes, b->bp, P);
    if (!y) return nn_out_of_memory(err, "the decoder's forward");
    memset(b->dy, 0, P * sizeof(float));
    if (c->bce) {
        *loss = bce_logits_forward(y, b->bo, P);
        bce_logits_backward(b->dy, y, b->bo, P, scale);
    } else {
        *loss = mse_forward(y, b->bo, P);
        mse_backward(b->dy, y, b->bo, P, scale);
    }
    if (decoder_backward(d, b->dy, dplanes)) return nn_out_of_memory(err, "the decoder's backward");
    return TS_OK;
}

double plane_regs(const float *p, float *g, const fit_cfg *c, float scale) { return triplane_regs(p, g, c->C, c->R, c->tv, c->l2, scale); }

/* the rate of step `step` (from 0) of a stage of `total` steps */
float scheduled_lr(const fit_cfg *c, float base, long step, long total) { return c->cosine ? lr_cosine_at(base, step, 0, total) : base; }

void init_planes(float *p, const shape *s, const fit_cfg *c) {
    ts_rng r;
    rng_stream(&r, c->seed, hash64_str(s->id) ^ 0x706c616e6573ull);
    for (size_t i = 0; i < c->plane_len; i++) p[i] = (float)(c->init_std * rng_normal(&r));
}

/* Final scores: the data loss over (up to EVAL_POINTS of) the fitting pool
 * and the IoU of the decoded occupancy on the held-out uniform points. */
int score(decoder *d, const float *planes, const shape *s, const fit_cfg *c, batch_buf *b, double *loss, double *iou, ts_err *err) {
    size_t pool = s->n - s->nh, P = pool < EVAL_POINTS ? pool : EVAL_POINTS, cut = s->nu - s->nh;
    int rc = batch_reserve(b, P > s->nh ? P : s->nh + 1, err);
    if (rc) return rc;
    for (size_t i = 0; i < P; i++) {
        size_t k = i * pool / P;
        if (k >= cut) k += s->nh;
        memcpy(b->bp + 3 * i, s->pts + 3 * k, 3 * sizeof(float));
        b->bo[i] = s->occ[k];
    }
    float *y = decoder_forward(d, planes, b->bp, P);
    if (!y) return nn_out_of_memory(err, "the decoder's final score");
    *loss = c->bce ? bce_logits_forward(y, b->bo, P) : mse_forward(y, b->bo, P);
    size_t inter = 0, uni = 0;
    if (s->nh) {
        y = decoder_forward(d, planes, s->pts + 3 * cut, s->nh);
        if (!y) return nn_out_of_memory(err, "the decoder's held-out IoU");
        for (size_t i = 0; i < s->nh; i++) {
            int pred = c->bce ? y[i] > 0 : y[i] > 0.5f, gt = s->occ[cut + i] > 0.5f;
            inter += pred && gt, uni += pred || gt;
        }
    }
    *iou = uni ? (double)inter / (double)uni : 1.0;
    return TS_OK;
}
