#include "nn/optim.h"

#include <math.h>

adam_config adam_defaults(float lr) {
    adam_config c = {lr, 0.9f, 0.999f, 1e-8f, 0.0f, 0};
    return c;
}

void adam_step(float *p, const float *g, float *m, float *v, size_t n, const adam_config *c, long step) {
    /* PyTorch's single-tensor path, in its order of float operations */
    float bc1 = 1.0f - powf(c->beta1, (float)step), bc2 = 1.0f - powf(c->beta2, (float)step);
    float step_size = c->lr / bc1, bc2_sqrt = sqrtf(bc2);
    for (size_t i = 0; i < n; i++) {
        float gi = g[i];
        if (c->decoupled) p[i] *= 1.0f - c->lr * c->weight_decay;
        else if (c->weight_decay != 0.0f) gi += c->weight_decay * p[i];
        m[i] += (gi - m[i]) * (1.0f - c->beta1);
        v[i] = v[i] * c->beta2 + (1.0f - c->beta2) * gi * gi;
        float denom = sqrtf(v[i]) / bc2_sqrt + c->eps;
        p[i] -= step_size * (m[i] / denom);
    }
}

void ema_update(float *ema, const float *p, size_t n, float rate) {
    for (size_t i = 0; i < n; i++) ema[i] = rate * ema[i] + (1.0f - rate) * p[i];
}

double clip_grad_norm(float *g, size_t n, double max_norm) {
    double s = 0;
    for (size_t i = 0; i < n; i++) s += (double)g[i] * g[i];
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
