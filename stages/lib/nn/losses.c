/* losses: MSE, BCE on logits, cross-entropy (declared in nn/ops.h) */
#include "nn/ops.h"

#include "nn/gemm.h"
#include "nn/vmath.h"

#include <math.h>
#include <omp.h>
#include <string.h>

/* ----------------------------------------------------------------- losses */

double mse_forward(const float *pred, const float *target, size_t n) {
    double s = 0;
    for (size_t i = 0; i < n; i++) { double e = (double)pred[i] - target[i]; s += e * e; }
    return n ? s / (double)n : 0;
}

void mse_backward(float *dpred, const float *pred, const float *target, size_t n, float scale) {
    float c = 2.0f * scale / (float)n;
    for (size_t i = 0; i < n; i++) dpred[i] += c * (pred[i] - target[i]);
}

double bce_logits_forward(const float *logit, const float *target, size_t n) {
    double s = 0;
    for (size_t i = 0; i < n; i++) {
        double x = logit[i], z = target[i];
        s += (x > 0 ? x : 0) - x * z + log1p(exp(-fabs(x)));
    }
    return n ? s / (double)n : 0;
}

void bce_logits_backward(float *dlogit, const float *logit, const float *target, size_t n, float scale) {
    float c = scale / (float)n;
    for (size_t i = 0; i < n; i++) dlogit[i] += c * (1.0f / (1.0f + expf(-logit[i])) - target[i]);
}

double cross_entropy_forward(const float *logits, const int *labels, int N, int K) {
    double s = 0;
    for (int n = 0; n < N; n++) {
        const float *l = logits + (size_t)n * K;
        double mx = l[0], z = 0;
        for (int k = 1; k < K; k++) mx = l[k] > mx ? l[k] : mx;
        for (int k = 0; k < K; k++) z += exp(l[k] - mx);
        s += mx + log(z) - l[labels[n]];
    }
    return N ? s / N : 0;
}

void cross_entropy_backward(float *dlogits, const float *logits, const int *labels, int N, int K, float scale) {
    for (int n = 0; n < N; n++) {
        const float *l = logits + (size_t)n * K;
        float *d = dlogits + (size_t)n * K;
        double mx = l[0], z = 0;
        for (int k = 1; k < K; k++) mx = l[k] > mx ? l[k] : mx;
        for (int k = 0; k < K; k++) z += exp(l[k] - mx);
        for (int k = 0; k < K; k++) d[k] += (float)(scale / N * (exp(l[k] - mx) / z - (k == labels[n])));
    }
}
