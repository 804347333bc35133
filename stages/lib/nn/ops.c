#include "nn/ops.h"

#include "nn/gemm.h"
#include <math.h>
#include <string.h>

double nn_forward_flops;

/* ---------------------------------------------------------------- linear */

void linear_forward(float *out, const float *in, const float *w, const float *b, int N, int In, int O) {
    /* out[N][O] = in[N][In] . w^T */
    nn_forward_flops += 2.0 * N * O * In;
    gemm(0, 1, N, O, In, 1.0f, in, In, w, In, 0.0f, out, O);
    if (b)
        for (int n = 0; n < N; n++)
            for (int o = 0; o < O; o++) out[(size_t)n * O + o] += b[o];
}

void linear_backward(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, int N, int In, int O) {
    /* din[N][In] += dout[N][O] . w[O][In];  dw[O][In] += dout^T . in */
    if (din) gemm(0, 0, N, In, O, 1.0f, dout, O, w, In, 1.0f, din, In);
    if (dw) gemm(1, 0, O, In, N, 1.0f, dout, O, in, In, 1.0f, dw, In);
    if (db)
        for (int n = 0; n < N; n++)
            for (int o = 0; o < O; o++) db[o] += dout[(size_t)n * O + o];
}

/* ---------------------------------------------------------------- conv2d */

conv_dims conv_dims_make(int B, int C, int H, int W, int O, int k, int stride, int pad) {
    conv_dims d = {B, C, H, W, O, k, stride, pad, (H + 2 * pad - k) / stride + 1, (W + 2 * pad - k) / stride + 1};
    return d;
}

static int conv_is_pointwise(const conv_dims *d) { return d->k == 1 && d->stride == 1 && d->pad == 0; }

size_t conv2d_scratch_size(const conv_dims *d) {
    if (conv_is_pointwise(d)) return 0;
    return 2 * (size_t)d->C * d->k * d->k * (size_t)d->Ho * d->Wo; /* im2col and its gradient */
}

/* the output columns [ox0, ox1) whose input column ox*stride - pad + kx is inside the image */
static void valid_cols(const conv_dims *d, int kx, int *ox0, int *ox1) {
    int off = kx - d->pad, lo = 0, hi = d->Wo;
    while (lo < hi && lo * d->stride + off < 0) lo++;
    while (hi > lo && (hi - 1) * d->stride + off >= d->W) hi--;
    *ox0 = lo, *ox1 = hi;
}

/* col[C*k*k][Ho*Wo] of one image; zero where the window leaves the image */
static void im2col(float *col, const float *img, const conv_dims *d) {
    size_t P = (size_t)d->Ho * d->Wo;
    for (int c = 0; c < d->C; c++)
        for (int ky = 0; ky < d->k; ky++)
            for (int kx = 0; kx < d->k; kx++) {
                float *row = col + ((size_t)(c * d->k + ky) * d->k + kx) * P;
                const float *plane = img + (size_t)c * d->H * d->W;
                int ox0, ox1, off = kx - d->pad;
                valid_cols(d, kx, &ox0, &ox1);
                for (int oy = 0; oy < d->Ho; oy++) {
                    int iy = oy * d->stride - d->pad + ky;
                    float *r = row + (size_t)oy * d->Wo;
                    if (iy < 0 || iy >= d->H || ox0 >= ox1) { memset(r, 0, (size_t)d->Wo * sizeof *r); continue; }
                    const float *src = plane + (size_t)iy * d->W;
                    for (int ox = 0; ox < ox0; ox++) r[ox] = 0.0f;
                    if (d->stride == 1) memcpy(r + ox0, src + ox0 + off, (size_t)(ox1 - ox0) * sizeof *r);
                    else
                        for (int ox = ox0; ox < ox1; ox++) r[ox] = src[ox * d->stride + off];
                    for (int ox = ox1; ox < d->Wo; ox++) r[ox] = 0.0f;
                }
            }
}

/* img += the columns scattered back (the adjoint of im2col) */
static void col2im_add(float *img, const float *col, const conv_dims *d) {
    size_t P = (size_t)d->Ho * d->Wo;
    for (int c = 0; c < d->C; c++)
        for (int ky = 0; ky < d->k; ky++)
            for (int kx = 0; kx < d->k; kx++) {
                const float *row = col + ((size_t)(c * d->k + ky) * d->k + kx) * P;
                float *plane = img + (size_t)c * d->H * d->W;
                int ox0, ox1, off = kx - d->pad;
                valid_cols(d, kx, &ox0, &ox1);
                for (int oy = 0; oy < d->Ho; oy++) {
                    int iy = oy * d->stride - d->pad + ky;
                    if (iy < 0 || iy >= d->H) continue;
                    const float *r = row + (size_t)oy * d->Wo;
                    float *dst = plane + (size_t)iy * d->W;
                    for (int ox = ox0; ox < ox1; ox++) dst[ox * d->stride + off] += r[ox];
                }
            }
}

void conv2d_forward(float *out, const float *in, const float *w, const float *b, const conv_dims *d, float *scratch) {
    conv2d_forward_ld(out, in, w, d->C * d->k * d->k, b, d, scratch);
}

void conv2d_forward_ld(float *out, const float *in, const float *w, int ldw, const float *b, const conv_dims *d, float *scratch) {
    int K = d->C * d->k * d->k, P = d->Ho * d->Wo;
    nn_forward_flops += 2.0 * d->B * d->O * (double)K * P;
    for (int n = 0; n < d->B; n++) {
        const float *img = in + (size_t)n * d->C * d->H * d->W;
        float *o = out + (size_t)n * d->O * P;
        const float *col = img;
        if (!conv_is_pointwise(d)) { im2col(scratch, img, d); col = scratch; }
        /* o[O][P] = w[O][K] . col[K][P] */
        gemm(0, 0, d->O, P, K, 1.0f, w, ldw, col, P, 0.0f, o, P);
        if (b)
            for (int c = 0; c < d->O; c++)
                for (int p = 0; p < P; p++) o[(size_t)c * P + p] += b[c];
    }
}

void conv2d_backward(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, const conv_dims *d, float *scratch) {
    conv2d_backward_ld(din, dw, db, dout, in, w, d->C * d->k * d->k, d, scratch);
}

void conv2d_backward_ld(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, int ldw, const conv_dims *d,
                        float *scratch) {
    int K = d->C * d->k * d->k, P = d->Ho * d->Wo;
    int pointwise = conv_is_pointwise(d);
    float *col = scratch, *dcol = scratch ? scratch + (size_t)K * P : NULL;
    for (int n = 0; n < d->B; n++) {
        const float *img = in + (size_t)n * d->C * d->H * d->W;
        const float *g = dout + (size_t)n * d->O * P;
        if (db)
            for (int c = 0; c < d->O; c++) {
                float s = 0;
                for (int p = 0; p < P; p++) s += g[(size_t)c * P + p];
                db[c] += s;
            }
        if (dw) {
            const float *cm = img;
            if (!pointwise) { im2col(col, img, d); cm = col; }
            /* dw[O][K] += g[O][P] . col^T */
            gemm(0, 1, d->O, K, P, 1.0f, g, P, cm, P, 1.0f, dw, ldw);
        }
        if (din) {
            float *di = din + (size_t)n * d->C * d->H * d->W;
            /* dcol[K][P] = w^T . g */
            if (pointwise) gemm(1, 0, K, P, d->O, 1.0f, w, ldw, g, P, 1.0f, di, P);
            else {
                gemm(1, 0, K, P, d->O, 1.0f, w, ldw, g, P, 0.0f, dcol, P);
                col2im_add(di, dcol, d);
            }
        }
    }
}

/* ------------------------------------------------------------ group norm */

void groupnorm_forward(float *out, float *mean, float *rstd, const float *in, const float *gamma, const float *beta, int B, int C, int S, int G,
                       float eps) {
    int cg = C / G;
    size_t m = (size_t)cg * S;
    for (int b = 0; b < B; b++)
        for (int g = 0; g < G; g++) {
            const float *x = in + ((size_t)b * C + (size_t)g * cg) * S;
            float *y = out + ((size_t)b * C + (size_t)g * cg) * S;
            double s = 0, s2 = 0;
            for (size_t i = 0; i < m; i++) s += x[i];
            double mu = s / (double)m;
            for (size_t i = 0; i < m; i++) { double e = x[i] - mu; s2 += e * e; }
            double r = 1.0 / sqrt(s2 / (double)m + eps); /* biased variance, as PyTorch */
            mean[b * G + g] = (float)mu;
            rstd[b * G + g] = (float)r;
            for (int c = 0; c < cg; c++) {
                int ch = g * cg + c;
                float ga = gamma ? gamma[ch] : 1.0f, be = beta ? beta[ch] : 0.0f;
                for (int i = 0; i < S; i++) {
                    size_t k = (size_t)c * S + i;
                    y[k] = (float)((x[k] - mu) * r) * ga + be;
                }
            }
        }
}

void groupnorm_backward(float *din, float *dgamma, float *dbeta, const float *dout, const float *in, const float *mean, const float *rstd,
                        const float *gamma, int B, int C, int S, int G) {
    int cg = C / G;
    size_t m = (size_t)cg * S;
    for (int b = 0; b < B; b++)
        for (int g = 0; g < G; g++) {
            size_t base = ((size_t)b * C + (size_t)g * cg) * S;
            const float *x = in + base, *dy = dout + base;
            double mu = mean[b * G + g], r = rstd[b * G + g];
            double sum_dxh = 0, sum_dxh_xh = 0;
            for (int c = 0; c < cg; c++) {
                int ch = g * cg + c;
                double ga = gamma ? gamma[ch] : 1.0, sg = 0, sgx = 0;
                for (int i = 0; i < S; i++) {
                    size_t k = (size_t)c * S + i;
                    double xh = (x[k] - mu) * r;
                    sg += dy[k];
                    sgx += dy[k] * xh;
                }
                if (dbeta) dbeta[ch] += (float)sg;
                if (dgamma) dgamma[ch] += (float)sgx;
                sum_dxh += ga * sg;
                sum_dxh_xh += ga * sgx;
            }
            if (!din) continue;
            double a = sum_dxh / (double)m, bb = sum_dxh_xh / (double)m;
            for (int c = 0; c < cg; c++) {
                int ch = g * cg + c;
                double ga = gamma ? gamma[ch] : 1.0;
                for (int i = 0; i < S; i++) {
                    size_t k = (size_t)c * S + i;
                    double xh = (x[k] - mu) * r;
                    din[base + k] += (float)(r * (ga * dy[k] - a - xh * bb));
                }
            }
        }
}

/* ----------------------------------------------------------- activations */

void silu_forward(float *out, const float *in, size_t n) {
    for (size_t i = 0; i < n; i++) out[i] = in[i] / (1.0f + expf(-in[i]));
}

void silu_backward(float *din, const float *dout, const float *in, size_t n) {
    for (size_t i = 0; i < n; i++) {
        float s = 1.0f / (1.0f + expf(-in[i]));
        din[i] += dout[i] * s * (1.0f + in[i] * (1.0f - s));
    }
}

void relu_forward(float *out, const float *in, size_t n) {
    for (size_t i = 0; i < n; i++) out[i] = in[i] > 0 ? in[i] : 0.0f;
}

void relu_backward(float *din, const float *dout, const float *in, size_t n) {
    for (size_t i = 0; i < n; i++) din[i] += in[i] > 0 ? dout[i] : 0.0f;
}

/* ------------------------------------------------------------ resampling */

void upsample2x_forward(float *out, const float *in, int BC, int H, int W) {
    for (size_t p = 0; p < (size_t)BC; p++)
        for (int y = 0; y < 2 * H; y++)
            for (int x = 0; x < 2 * W; x++) out[(p * 2 * H + y) * 2 * W + x] = in[(p * H + y / 2) * W + x / 2];
}

void upsample2x_backward(float *din, const float *dout, int BC, int H, int W) {
    for (size_t p = 0; p < (size_t)BC; p++)
        for (int y = 0; y < 2 * H; y++)
            for (int x = 0; x < 2 * W; x++) din[(p * H + y / 2) * W + x / 2] += dout[(p * 2 * H + y) * 2 * W + x];
}

void avgpool2x_forward(float *out, const float *in, int BC, int H, int W) {
    int h = H / 2, w = W / 2;
    for (size_t p = 0; p < (size_t)BC; p++)
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                const float *s = in + (p * H + 2 * y) * W + 2 * x;
                out[(p * h + y) * w + x] = 0.25f * (s[0] + s[1] + s[W] + s[W + 1]);
            }
}

void avgpool2x_backward(float *din, const float *dout, int BC, int H, int W) {
    int h = H / 2, w = W / 2;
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

/* -------------------------------------------------------------- attention */

size_t attention_scratch_size(int T) { return (size_t)T * T; }

void attention_forward(float *out, float *wsave, const float *qkv, int B, int heads, int ch, int T) {
    float scale = 1.0f / sqrtf((float)ch);
    nn_forward_flops += 4.0 * B * heads * (double)ch * T * T;
    for (int n = 0; n < B * heads; n++) {
        const float *q = qkv + (size_t)n * 3 * ch * T, *k = q + (size_t)ch * T, *v = k + (size_t)ch * T;
        float *w = wsave + (size_t)n * T * T, *o = out + (size_t)n * ch * T;
        /* w[T][T] = q^T k / sqrt(ch) */
        gemm(1, 0, T, T, ch, scale, q, T, k, T, 0.0f, w, T);
        for (int t = 0; t < T; t++) {
            float *r = w + (size_t)t * T, mx = r[0];
            for (int s = 1; s < T; s++) mx = r[s] > mx ? r[s] : mx;
            double sum = 0;
            for (int s = 0; s < T; s++) { r[s] = expf(r[s] - mx); sum += r[s]; }
            float inv = (float)(1.0 / sum);
            for (int s = 0; s < T; s++) r[s] *= inv;
        }
        /* o[ch][T] = v[ch][T] . w^T */
        gemm(0, 1, ch, T, T, 1.0f, v, T, w, T, 0.0f, o, T);
    }
}

void attention_backward(float *dqkv, const float *dout, const float *qkv, const float *wsave, int B, int heads, int ch, int T, float *scratch) {
    float scale = 1.0f / sqrtf((float)ch);
    for (int n = 0; n < B * heads; n++) {
        const float *q = qkv + (size_t)n * 3 * ch * T, *k = q + (size_t)ch * T, *v = k + (size_t)ch * T;
        float *dq = dqkv + (size_t)n * 3 * ch * T, *dk = dq + (size_t)ch * T, *dv = dk + (size_t)ch * T;
        const float *w = wsave + (size_t)n * T * T, *g = dout + (size_t)n * ch * T;
        float *ds = scratch;
        /* dv[ch][T] += g[ch][T] . w[T][T];  dw[T][T] = g^T . v */
        gemm(0, 0, ch, T, T, 1.0f, g, T, w, T, 1.0f, dv, T);
        gemm(1, 0, T, T, ch, 1.0f, g, T, v, T, 0.0f, ds, T);
        /* through the softmax: ds = w * (dw - sum_s w dw) */
        for (int t = 0; t < T; t++) {
            const float *wr = w + (size_t)t * T;
            float *r = ds + (size_t)t * T;
            double dot = 0;
            for (int s = 0; s < T; s++) dot += (double)wr[s] * r[s];
            for (int s = 0; s < T; s++) r[s] = wr[s] * (r[s] - (float)dot);
        }
        /* dq[ch][T] += k . ds^T / sqrt(ch);  dk[ch][T] += q . ds / sqrt(ch) */
        gemm(0, 1, ch, T, T, scale, k, T, ds, T, 1.0f, dq, T);
        gemm(0, 0, ch, T, T, scale, q, T, ds, T, 1.0f, dk, T);
    }
}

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

/* ------------------------------------------- conv of a broadcast input */

/* bit k set: tap k of the 3 lands inside [0, n) for output index o */
static unsigned tap_mask(int o, int stride, int pad, int n) {
    unsigned m = 0;
    for (int k = 0; k < 3; k++) {
        int i = o * stride - pad + k;
        if (i >= 0 && i < n) m |= 1u << k;
    }
    return m;
}

/* A 3x3 conv whose input channel c is constant along one axis: along_rows
 * (value at (i, j) is v[c][i]) or along columns (v[c][j]). Its output
 * depends on one index only, plus which taps of the other axis fall
 * inside the image, so it costs O C 9 R instead of O C 9 R^2.
 * w: [O][..][3][3] with row stride ldw (the block of these C channels).
 * y[O][Ho][Wo] += ... */
void conv3_broadcast_forward(float *y, const float *v, int along_rows, const float *w, int ldw, int C, int R, int O, int stride, int pad, int Ho,
                             int Wo, float *scratch) {
    int No = along_rows ? Ho : Wo, Nb = along_rows ? Wo : Ho; /* outputs along v's axis, along the broadcast axis */
    float *z = scratch; /* [8 masks][O][No] */
    unsigned seen = 0;
    for (int q = 0; q < Nb; q++) seen |= 1u << tap_mask(q, stride, pad, R);
    for (unsigned msk = 0; msk < 8; msk++) {
        if (!(seen >> msk & 1)) continue;
        float *zm = z + (size_t)msk * O * No;
        for (int o = 0; o < O; o++)
            for (int a = 0; a < No; a++) {
                double s = 0;
                for (int c = 0; c < C; c++) {
                    const float *wc = w + (size_t)o * ldw + (size_t)c * 9;
                    for (int t = 0; t < 3; t++) {
                        int i = a * stride - pad + t;
                        if (i < 0 || i >= R) continue;
                        float ws = 0; /* the taps of the broadcast axis that land inside */
                        for (int u = 0; u < 3; u++)
                            if (msk >> u & 1) ws += along_rows ? wc[t * 3 + u] : wc[u * 3 + t];
                        s += (double)ws * v[(size_t)c * R + i];
                    }
                }
                zm[(size_t)o * No + a] = (float)s;
            }
    }
    for (int o = 0; o < O; o++)
        for (int io = 0; io < Ho; io++)
            for (int jo = 0; jo < Wo; jo++) {
                unsigned msk = tap_mask(along_rows ? jo : io, stride, pad, R);
                y[((size_t)o * Ho + io) * Wo + jo] += z[((size_t)msk * O + o) * No + (along_rows ? io : jo)];
            }
}

size_t conv3_broadcast_scratch(int O, int R) { return (size_t)8 * O * R + (size_t)3 * O * R; }

void conv3_broadcast_backward(float *dv, float *dw, int ldw, const float *dy, const float *v, int along_rows, const float *w, int C, int R, int O,
                              int stride, int pad, int Ho, int Wo, float *scratch) {
    int No = along_rows ? Ho : Wo;
    /* G[u][o][a]: dy summed over the broadcast-axis outputs whose tap u lands inside */
    float *G = scratch;
    memset(G, 0, (size_t)3 * O * No * sizeof *G);
    for (int o = 0; o < O; o++)
        for (int io = 0; io < Ho; io++)
            for (int jo = 0; jo < Wo; jo++) {
                unsigned msk = tap_mask(along_rows ? jo : io, stride, pad, R);
                float g = dy[((size_t)o * Ho + io) * Wo + jo];
                int a = along_rows ? io : jo;
                for (int u = 0; u < 3; u++)
                    if (msk >> u & 1) G[((size_t)u * O + o) * No + a] += g;
            }
    for (int o = 0; o < O; o++)
        for (int c = 0; c < C; c++) {
            const float *wc = w + (size_t)o * ldw + (size_t)c * 9;
            float *dwc = dw ? dw + (size_t)o * ldw + (size_t)c * 9 : NULL;
            for (int t = 0; t < 3; t++)
                for (int u = 0; u < 3; u++) {
                    int widx = along_rows ? t * 3 + u : u * 3 + t;
                    double s = 0;
                    for (int a = 0; a < No; a++) {
                        int i = a * stride - pad + t;
                        if (i < 0 || i >= R) continue;
                        float g = G[((size_t)u * O + o) * No + a];
                        s += (double)g * v[(size_t)c * R + i];
                        if (dv) dv[(size_t)c * R + i] += wc[widx] * g;
                    }
                    if (dwc) dwc[widx] += (float)s;
                }
        }
}
