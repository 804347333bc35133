/* multi-head self-attention over a feature map, forward and backward (declared in nn/ops.h) */
#include "nn/ops.h"

#include "nn/gemm.h"
#include "nn/vmath.h"

#include <math.h>
#include <omp.h>
#include <string.h>

/* -------------------------------------------------------------- attention */

/* per thread: the gradient of one head's attention weights */
size_t attention_scratch_size(int T) { return (size_t)T * T * omp_get_max_threads(); }

/* rows of w[T][T] in place: softmax */
ISA_INLINE void softmax_rows_body(float *w, int rows, int T) {
    for (int t = 0; t < rows; t++) {
        float *r = w + (size_t)t * T, mx = r[0];
        for (int s = 1; s < T; s++) mx = r[s] > mx ? r[s] : mx;
        for (int s = 0; s < T; s++) r[s] = vexpf(r[s] - mx);
        float inv = (float)(1.0 / vsum(r, (size_t)T));
        for (int s = 0; s < T; s++) r[s] *= inv;
    }
}
ISA_VARIANTS(softmax_rows, (float *w, int rows, int T), (w, rows, T))

/* ds = w * (ds - rowsum(w * ds)): the softmax's backward, in place */
ISA_INLINE void softmax_rows_bwd_body(float *ds, const float *w, int rows, int T) {
    for (int t = 0; t < rows; t++) {
        const float *wr = w + (size_t)t * T;
        float *r = ds + (size_t)t * T;
        vlanes acc = {0}, wv, rv;
        int s = 0;
        for (; s + VLANES <= T; s += VLANES) {
            VL_LOAD(wv, wr + s), VL_LOAD(rv, r + s);
            acc += wv * rv;
        }
        double dot = 0;
        for (; s < T; s++) dot += (double)wr[s] * r[s];
        for (int l = 0; l < VLANES; l++) dot += acc[l];
        float d = (float)dot;
        for (s = 0; s < T; s++) r[s] = wr[s] * (r[s] - d);
    }
}
ISA_VARIANTS(softmax_rows_bwd, (float *ds, const float *w, int rows, int T), (ds, w, rows, T))

/* Heads go over the threads, each head's GEMMs on its one thread. */
void attention_forward(float *out, float *wsave, const float *qkv, int B, int heads, int ch, int T) {
    float scale = 1.0f / sqrtf((float)ch);
    nn_forward_flops += 4.0 * B * heads * (double)ch * T * T;
#pragma omp parallel for schedule(static) if (B * heads > 1 && (size_t)T * T * ch > NN_GRAIN)
    for (int n = 0; n < B * heads; n++) {
        const float *q = qkv + (size_t)n * 3 * ch * T, *k = q + (size_t)ch * T, *v = k + (size_t)ch * T;
        float *w = wsave + (size_t)n * T * T, *o = out + (size_t)n * ch * T;
        /* w[T][T] = q^T k / sqrt(ch) */
        gemm(1, 0, T, T, ch, scale, q, T, k, T, 0.0f, w, T);
        softmax_rows_isa(w, T, T);
        /* o[ch][T] = v[ch][T] . w^T */
        gemm(0, 1, ch, T, T, 1.0f, v, T, w, T, 0.0f, o, T);
    }
}

void attention_backward(float *dqkv, const float *dout, const float *qkv, const float *wsave, int B, int heads, int ch, int T, float *scratch) {
    float scale = 1.0f / sqrtf((float)ch);
#pragma omp parallel for schedule(static) if (B * heads > 1 && (size_t)T * T * ch > NN_GRAIN)
    for (int n = 0; n < B * heads; n++) {
        const float *q = qkv + (size_t)n * 3 * ch * T, *k = q + (size_t)ch * T, *v = k + (size_t)ch * T;
        float *dq = dqkv + (size_t)n * 3 * ch * T, *dk = dq + (size_t)ch * T, *dv = dk + (size_t)ch * T;
        const float *w = wsave + (size_t)n * T * T, *g = dout + (size_t)n * ch * T;
        float *ds = scratch + (size_t)omp_get_thread_num() * T * T;
        /* dv[ch][T] += g[ch][T] . w[T][T];  dw[T][T] = g^T . v */
        gemm(0, 0, ch, T, T, 1.0f, g, T, w, T, 1.0f, dv, T);
        gemm(1, 0, T, T, ch, 1.0f, g, T, v, T, 0.0f, ds, T);
        softmax_rows_bwd_isa(ds, w, T, T);
        /* dq[ch][T] += k . ds^T / sqrt(ch);  dk[ch][T] += q . ds / sqrt(ch) */
        gemm(0, 1, ch, T, T, scale, k, T, ds, T, 1.0f, dq, T);
        gemm(0, 0, ch, T, T, scale, q, T, ds, T, 1.0f, dk, T);
    }
}
