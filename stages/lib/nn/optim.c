#include "nn/optim.h"

#include <math.h>
#include <stdlib.h>

#include "core/isa.h"
#include "nn/vmath.h"

adam_config adam_defaults(float lr) {
    adam_config c = {lr, 0.9f, 0.999f, 1e-8f, 0.0f, 0};
    return c;
}

/* The update of one chunk: PyTorch's single-tensor path, in its order of
 * float operations, so the C and PyTorch weights agree to the bit. */
ISA_INLINE void adam_chunk_body(float *p, const float *g, float *m, float *v, size_t n, const adam_config *c, float step_size, float bc2_sqrt) {
    float b1 = c->beta1, b2 = c->beta2, eps = c->eps, wd = c->weight_decay, shrink = 1.0f - c->lr * c->weight_decay;
    int decoupled = c->decoupled;
    for (size_t i = 0; i < n; i++) {
        float gi = g[i], pi = p[i];
        if (decoupled) pi *= shrink;
        else if (wd != 0.0f) gi += wd * pi;
        float mi = m[i] + (gi - m[i]) * (1.0f - b1);
        float vi = v[i] * b2 + (1.0f - b2) * gi * gi;
        float denom = sqrtf(vi) / bc2_sqrt + eps;
        m[i] = mi, v[i] = vi;
        p[i] = pi - step_size * (mi / denom);
    }
}
ISA_VARIANTS(adam_chunk, (float *p, const float *g, float *m, float *v, size_t n, const adam_config *c, float step_size, float bc2_sqrt),
             (p, g, m, v, n, c, step_size, bc2_sqrt))

void adam_step(float *p, const float *g, float *m, float *v, size_t n, const adam_config *c, long step) {
    float bc1 = 1.0f - powf(c->beta1, (float)step), bc2 = 1.0f - powf(c->beta2, (float)step);
    float step_size = c->lr / bc1, bc2_sqrt = sqrtf(bc2);
    NN_CHUNKS(n, adam_chunk_isa(p + lo, g + lo, m + lo, v + lo, len, c, step_size, bc2_sqrt));
}

ISA_INLINE void ema_chunk_body(float *ema, const float *p, size_t n, float rate) {
    for (size_t i = 0; i < n; i++) ema[i] = rate * ema[i] + (1.0f - rate) * p[i];
}
ISA_VARIANTS(ema_chunk, (float *ema, const float *p, size_t n, float rate), (ema, p, n, rate))

void ema_update(float *ema, const float *p, size_t n, float rate) {
    NN_CHUNKS(n, ema_chunk_isa(ema + lo, p + lo, len, rate));
}

ISA_INLINE double sumsq_chunk_body(const float *g, size_t n) {
    double acc[VLANES] = {0};
    size_t i = 0;
    for (; i + VLANES <= n; i += VLANES)
        for (int l = 0; l < VLANES; l++) acc[l] += (double)g[i + l] * g[i + l];
    double s = 0;
    for (; i < n; i++) s += (double)g[i] * g[i];
    for (int l = 0; l < VLANES; l++) s += acc[l];
    return s;
}

/* Squares summed per NN_GRAIN chunk, the chunks in order: the same norm at any
 * thread count. */
double clip_grad_norm(float *g, size_t n, double max_norm) {
    size_t chunks = (n + NN_GRAIN - 1) / NN_GRAIN;
    double *part = malloc((chunks + 1) * sizeof *part), s = 0;
    if (!part) { /* no room for the partial sums: the same sum, chunk by chunk on this thread */
        for (size_t lo = 0; lo < n; lo += NN_GRAIN) s += sumsq_chunk_body(g + lo, NN_MIN(NN_GRAIN, n - lo));
    } else {
#pragma omp parallel for schedule(static) if (n > 2 * NN_GRAIN)
        for (size_t k = 0; k < chunks; k++) part[k] = sumsq_chunk_body(g + k * NN_GRAIN, NN_MIN(NN_GRAIN, n - k * NN_GRAIN));
        for (size_t k = 0; k < chunks; k++) s += part[k];
        free(part);
    }
    double norm = sqrt(s), f = max_norm / (norm + 1e-6);
    if (f < 1)
        for (size_t i = 0; i < n; i++) g[i] = (float)(g[i] * f);
    return norm;
}

float lr_at(float base, long step, long warmup, long total) {
    if (warmup > 0 && step < warmup) return base * (float)(step + 1) / (float)warmup;
    if (total > 0) {
        double frac = (double)step / (double)total;
        return frac >= 1 ? 0.0f : (float)(base * (1.0 - frac));
    }
    return base;
}

float lr_cosine_at(float base, long step, long warmup, long total) {
    if (warmup > 0 && step < warmup) return base * (float)(step + 1) / (float)warmup;
    if (total <= warmup) return base;
    double frac = (double)(step - warmup) / (double)(total - warmup);
    return frac >= 1 ? 0.0f : (float)(base * 0.5 * (1.0 + cos(M_PI * frac)));
}

float ema_rate_at(float rate, long step, int warmup) {
    if (!warmup) return rate;
    double w = (1.0 + (double)step) / (10.0 + (double)step);
    return w < rate ? (float)w : rate;
}
