#include "nn/ops.h"

#include "nn/gemm.h"
#include "nn/vmath.h"

#include <math.h>
#include <omp.h>
#include <string.h>

_Atomic double nn_forward_flops;


/* ---------------------------------------------------------------- linear */

/* Rows and stripes of a [N][O] matrix over the threads above this many
 * values: the bias loops were serial, a tenth of a fitting step at two
 * threads while the second thread waited. */
#define LINEAR_PAR(N, O) ((size_t)(N) * (O) > 2 * NN_GRAIN)

void linear_forward(float *out, const float *in, const float *w, const float *b, int N, int In, int O) {
    /* out[N][O] = in[N][In] . w^T */
    nn_forward_flops += 2.0 * N * O * In;
    gemm(0, 1, N, O, In, 1.0f, in, In, w, In, 0.0f, out, O);
    if (!b) return;
#pragma omp parallel for schedule(static) if (LINEAR_PAR(N, O))
    for (int n = 0; n < N; n++)
        for (int o = 0; o < O; o++) out[(size_t)n * O + o] += b[o];
}

void linear_backward(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, int N, int In, int O) {
    /* din[N][In] += dout[N][O] . w[O][In];  dw[O][In] += dout^T . in */
    if (din) gemm(0, 0, N, In, O, 1.0f, dout, O, w, In, 1.0f, din, In);
    if (dw) gemm(1, 0, O, In, N, 1.0f, dout, O, in, In, 1.0f, dw, In);
    if (!db) return;
    /* stripes of 16 outputs over the threads, each output's sum over n in order */
#pragma omp parallel for schedule(static) if (LINEAR_PAR(N, O))
    for (int o0 = 0; o0 < O; o0 += 16) {
        int o1 = o0 + 16 < O ? o0 + 16 : O;
        for (int n = 0; n < N; n++)
            for (int o = o0; o < o1; o++) db[o] += dout[(size_t)n * O + o];
    }
}

/* ----------------------------------------------------------- activations */

ISA_INLINE void silu_fwd_body(float *out, const float *in, size_t n) {
    for (size_t i = 0; i < n; i++) out[i] = vsiluf(in[i]);
}
ISA_VARIANTS(silu_fwd, (float *out, const float *in, size_t n), (out, in, n))

ISA_INLINE void silu_bwd_body(float *din, const float *dout, const float *in, size_t n) {
    for (size_t i = 0; i < n; i++) din[i] += vsilu_gradf(dout[i], in[i]);
}
ISA_VARIANTS(silu_bwd, (float *din, const float *dout, const float *in, size_t n), (din, dout, in, n))

/* d = d * silu'(in): the gradient through SiLU in place */
ISA_INLINE void silu_bwd_inplace_body(float *d, const float *in, size_t n) {
    for (size_t i = 0; i < n; i++) d[i] = vsilu_gradf(d[i], in[i]);
}
ISA_VARIANTS(silu_bwd_inplace, (float *d, const float *in, size_t n), (d, in, n))

ISA_INLINE void relu_fwd_body(float *out, const float *in, size_t n) {
    for (size_t i = 0; i < n; i++) out[i] = in[i] > 0 ? in[i] : 0.0f;
}
ISA_VARIANTS(relu_fwd, (float *out, const float *in, size_t n), (out, in, n))

ISA_INLINE void relu_bwd_body(float *din, const float *dout, const float *in, size_t n) {
    for (size_t i = 0; i < n; i++) din[i] += in[i] > 0 ? dout[i] : 0.0f;
}
ISA_VARIANTS(relu_bwd, (float *din, const float *dout, const float *in, size_t n), (din, dout, in, n))

void silu_forward(float *out, const float *in, size_t n) {
    NN_CHUNKS(n, silu_fwd_isa(out + lo, in + lo, len));
}

void silu_backward(float *din, const float *dout, const float *in, size_t n) {
    NN_CHUNKS(n, silu_bwd_isa(din + lo, dout + lo, in + lo, len));
}

void silu_backward_inplace(float *d, const float *in, size_t n) {
    NN_CHUNKS(n, silu_bwd_inplace_isa(d + lo, in + lo, len));
}

void relu_forward(float *out, const float *in, size_t n) {
    NN_CHUNKS(n, relu_fwd_isa(out + lo, in + lo, len));
}

void relu_backward(float *din, const float *dout, const float *in, size_t n) {
    NN_CHUNKS(n, relu_bwd_isa(din + lo, dout + lo, in + lo, len));
}

/* ------------------------------------------------------------ resampling */

void upsample2x_forward(float *out, const float *in, int BC, int H, int W) {
#pragma omp parallel for schedule(static) if ((size_t)BC * H * W > NN_GRAIN)
    for (size_t p = 0; p < (size_t)BC; p++)
        for (int y = 0; y < 2 * H; y++)
            for (int x = 0; x < 2 * W; x++) out[(p * 2 * H + y) * 2 * W + x] = in[(p * H + y / 2) * W + x / 2];
}

void upsample2x_backward(float *din, const float *dout, int BC, int H, int W) {
#pragma omp parallel for schedule(static) if ((size_t)BC * H * W > NN_GRAIN)
    for (size_t p = 0; p < (size_t)BC; p++)
        for (int y = 0; y < 2 * H; y++)
            for (int x = 0; x < 2 * W; x++) din[(p * H + y / 2) * W + x / 2] += dout[(p * 2 * H + y) * 2 * W + x];
}

void avgpool2x_forward(float *out, const float *in, int BC, int H, int W) {
    int h = H / 2, w = W / 2;
#pragma omp parallel for schedule(static) if ((size_t)BC * H * W > NN_GRAIN)
    for (size_t p = 0; p < (size_t)BC; p++)
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                const float *s = in + (p * H + 2 * y) * W + 2 * x;
                out[(p * h + y) * w + x] = 0.25f * (s[0] + s[1] + s[W] + s[W + 1]);
            }
}

void avgpool2x_backward(float *din, const float *dout, int BC, int H, int W) {
    int h = H / 2, w = W / 2;
#pragma omp parallel for schedule(static) if ((size_t)BC * H * W > NN_GRAIN)
    for (size_t p = 0; p < (size_t)BC; p++)
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                float g = 0.25f * dout[(p * h + y) * w + x];
                float *s = din + (p * H + 2 * y) * W + 2 * x;
                s[0] += g, s[1] += g, s[W] += g, s[W + 1] += g;
            }
}

/* ------------------------------------------------------ timestep embedding */

void timestep_embedding(float *out, const float *t, int N, int dim, float max_period) {
    int half = dim / 2;
    for (int n = 0; n < N; n++) {
        float *o = out + (size_t)n * dim;
        for (int i = 0; i < half; i++) {
            /* in double: float32 rounding of t * f alone is ~1e-4 rad at t ~ 1000 */
            double f = exp(-log((double)max_period) * i / half), a = (double)t[n] * f;
            o[i] = (float)cos(a);
            o[half + i] = (float)sin(a);
        }
        if (dim % 2) o[dim - 1] = 0.0f;
    }
}
