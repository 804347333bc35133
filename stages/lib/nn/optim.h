/* optim.h — parameter updates over flat arrays (a model's parameters,
 * gradients and moments each live in one contiguous block of its arena).
 * Adam and AdamW follow torch.optim exactly: Adam adds weight_decay * p to
 * the gradient, AdamW shrinks p by lr * weight_decay before the step. */
#ifndef TS_NN_OPTIM_H
#define TS_NN_OPTIM_H

#include <stddef.h>

typedef struct {
    float lr, beta1, beta2, eps, weight_decay;
    int decoupled; /* 1: AdamW */
} adam_config;

adam_config adam_defaults(float lr); /* betas (0.9, 0.999), eps 1e-8, no decay */
/* One step (step counts from 1) over n parameters. */
void adam_step(float *p, const float *g, float *m, float *v, size_t n, const adam_config *c, long step);
/* ema = rate * ema + (1 - rate) * p */
void ema_update(float *ema, const float *p, size_t n, float rate);
/* Scales g so its 2-norm is at most max_norm (torch's clip_grad_norm_:
 * factor max_norm / (norm + 1e-6) when below 1); returns the norm before. */
double clip_grad_norm(float *g, size_t n, double max_norm);
/* Linear warm-up over `warmup` steps, then linear anneal to 0 at `total`
 * (total 0: constant after warm-up). */
float lr_at(float base, long step, long warmup, long total);
/* The same warm-up, then a half cosine from base to 0 at `total`. */
float lr_cosine_at(float base, long step, long warmup, long total);
/* The EMA rate after `step` optimisation steps (from 1) with warm-up:
 * min(rate, (1 + step) / (10 + step)), so the average forgets the
 * initialisation early (rate itself when warmup is 0). */
float ema_rate_at(float rate, long step, int warmup);

#endif
