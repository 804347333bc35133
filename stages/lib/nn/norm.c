/* group normalisation, forward and backward (declared in nn/ops.h) */
#include "nn/ops.h"

#include "nn/gemm.h"
#include "nn/vmath.h"

#include <math.h>
#include <omp.h>
#include <string.h>

/* ------------------------------------------------------------ group norm */

/* one (image, group): statistics over its cg channels of S values, then the
 * normalised, affine output */
ISA_INLINE void gn_fwd_group_body(float *y, float *mean, float *rstd, const float *x, const float *gamma, const float *beta, int cg, int S,
                                  float eps) {
    size_t m = (size_t)cg * S;
    double mu = vsum(x, m) / (double)m;
    float muf = (float)mu;
    vlanes acc = {0}, v;
    size_t i = 0;
    for (; i + VLANES <= m; i += VLANES) {
        VL_LOAD(v, x + i);
        vlanes e = v - muf;
        acc += e * e;
    }
    double s2 = 0;
    for (; i < m; i++) s2 += (double)(x[i] - muf) * (x[i] - muf);
    for (int l = 0; l < VLANES; l++) s2 += acc[l];
    float r = (float)(1.0 / sqrt(s2 / (double)m + eps)); /* biased variance, as PyTorch */
    *mean = muf, *rstd = r;
    for (int c = 0; c < cg; c++) {
        float sc = r * (gamma ? gamma[c] : 1.0f), sh = (beta ? beta[c] : 0.0f) - muf * sc;
        const float *xc = x + (size_t)c * S;
        float *yc = y + (size_t)c * S;
        for (int k = 0; k < S; k++) yc[k] = xc[k] * sc + sh;
    }
}
ISA_VARIANTS(gn_fwd_group,
             (float *y, float *mean, float *rstd, const float *x, const float *gamma, const float *beta, int cg, int S, float eps),
             (y, mean, rstd, x, gamma, beta, cg, S, eps))

void groupnorm_forward(float *out, float *mean, float *rstd, const float *in, const float *gamma, const float *beta, int B, int C, int S, int G,
                       float eps) {
    int cg = C / G;
#pragma omp parallel for schedule(static) if ((size_t)B * C * S > 2 * NN_GRAIN)
    for (int bg = 0; bg < B * G; bg++) {
        int b = bg / G, g = bg % G;
        size_t base = ((size_t)b * C + (size_t)g * cg) * S;
        gn_fwd_group_isa(out + base, mean + bg, rstd + bg, in + base, gamma ? gamma + g * cg : NULL, beta ? beta + g * cg : NULL, cg, S, eps);
    }
}

/* one channel of one image: sums of dy and dy * xhat */
ISA_INLINE void gn_bwd_sums_body(double *sg, double *sgx, const float *x, const float *dy, float mu, float r, int S) {
    vlanes a1 = {0}, a2 = {0}, xv, dv;
    int i = 0;
    for (; i + VLANES <= S; i += VLANES) {
        VL_LOAD(xv, x + i), VL_LOAD(dv, dy + i);
        vlanes xh = (xv - mu) * r;
        a1 += dv;
        a2 += dv * xh;
    }
    double s1 = 0, s2 = 0;
    for (; i < S; i++) s1 += dy[i], s2 += (double)dy[i] * ((x[i] - mu) * r);
    for (int l = 0; l < VLANES; l++) s1 += a1[l], s2 += a2[l];
    *sg = s1, *sgx = s2;
}
ISA_VARIANTS(gn_bwd_sums, (double *sg, double *sgx, const float *x, const float *dy, float mu, float r, int S), (sg, sgx, x, dy, mu, r, S))

ISA_INLINE void gn_bwd_din_body(float *din, const float *x, const float *dy, float mu, float r, float ga, float a, float bb, int S) {
    float rg = r * ga, ra = r * a, rb = r * bb;
    for (int i = 0; i < S; i++) din[i] += rg * dy[i] - ra - ((x[i] - mu) * r) * rb;
}
ISA_VARIANTS(gn_bwd_din, (float *din, const float *x, const float *dy, float mu, float r, float ga, float a, float bb, int S),
             (din, x, dy, mu, r, ga, a, bb, S))

/* one (group, image): the sums over its channels, dgamma and dbeta, then din */
static void gn_bwd_group(float *din, float *dgamma, float *dbeta, const float *x, const float *dy, float mu, float r, const float *gamma, int g,
                         int cg, int S) {
    size_t m = (size_t)cg * S;
    double sum_dxh = 0, sum_dxh_xh = 0;
    for (int c = 0; c < cg; c++) {
        int ch = g * cg + c;
        double ga = gamma ? gamma[ch] : 1.0, sg, sgx;
        gn_bwd_sums_isa(&sg, &sgx, x + (size_t)c * S, dy + (size_t)c * S, mu, r, S);
        if (dbeta) dbeta[ch] += (float)sg;
        if (dgamma) dgamma[ch] += (float)sgx;
        sum_dxh += ga * sg;
        sum_dxh_xh += ga * sgx;
    }
    if (!din) return;
    float a = (float)(sum_dxh / (double)m), bb = (float)(sum_dxh_xh / (double)m);
    for (int c = 0; c < cg; c++)
        gn_bwd_din_isa(din + (size_t)c * S, x + (size_t)c * S, dy + (size_t)c * S, mu, r, gamma ? gamma[g * cg + c] : 1.0f, a, bb, S);
}

void groupnorm_backward(float *din, float *dgamma, float *dbeta, const float *dout, const float *in, const float *mean, const float *rstd,
                        const float *gamma, int B, int C, int S, int G) {
    int cg = C / G;
    /* over groups, images in order inside: a channel's dgamma/dbeta sum is one thread's */
#pragma omp parallel for schedule(static) if ((size_t)B * C * S > 2 * NN_GRAIN)
    for (int g = 0; g < G; g++)
        for (int b = 0; b < B; b++) {
            size_t base = ((size_t)b * C + (size_t)g * cg) * S;
            gn_bwd_group(din ? din + base : NULL, dgamma, dbeta, in + base, dout + base, mean[b * G + g], rstd[b * G + g], gamma, g, cg, S);
        }
}

/* ------------------------------------- group norm, scale-shift and SiLU */

/* one (image, group): gn_fwd_group's y, then the activation channel by
 * channel while the group is still in cache */
ISA_INLINE void gn_silu_fwd_group_body(float *act, float *y, float *mean, float *rstd, const float *x, const float *gamma, const float *beta,
                                       const float *scale, const float *shift, int cg, int S, float eps) {
    gn_fwd_group_body(y, mean, rstd, x, gamma, beta, cg, S, eps);
    for (int c = 0; c < cg; c++) {
        const float *yc = y + (size_t)c * S;
        float *ac = act + (size_t)c * S;
        if (!scale) {
            for (int k = 0; k < S; k++) ac[k] = vsiluf(yc[k]);
            continue;
        }
        float sc = 1.0f + scale[c], sh = shift[c];
        for (int k = 0; k < S; k++) ac[k] = vsiluf(yc[k] * sc + sh);
    }
}
ISA_VARIANTS(gn_silu_fwd_group,
             (float *act, float *y, float *mean, float *rstd, const float *x, const float *gamma, const float *beta, const float *scale,
              const float *shift, int cg, int S, float eps),
             (act, y, mean, rstd, x, gamma, beta, scale, shift, cg, S, eps))

void groupnorm_silu_forward(float *act, float *y, float *mean, float *rstd, const float *in, const float *gamma, const float *beta,
                            const float *mod, int mod_ld, int planes, int B, int C, int S, int G, float eps) {
    int cg = C / G;
#pragma omp parallel for schedule(static) if ((size_t)B * C * S > 2 * NN_GRAIN)
    for (int bg = 0; bg < B * G; bg++) {
        int b = bg / G, g = bg % G;
        size_t base = ((size_t)b * C + (size_t)g * cg) * S;
        const float *e = mod ? mod + (size_t)(b / planes) * mod_ld + g * cg : NULL;
        gn_silu_fwd_group_isa(act + base, y + base, mean + bg, rstd + bg, in + base, gamma ? gamma + g * cg : NULL, beta ? beta + g * cg : NULL, e,
                              e ? e + C : NULL, cg, S, eps);
    }
}

/* one channel: d = d silu'(t), t = y sc + sh (y itself when sc is 1 and sh 0
 * without a scale-shift) */
ISA_INLINE void silu_grad_channel_body(float *d, const float *y, float sc, float sh, int modulated, int S) {
    if (!modulated) {
        for (int k = 0; k < S; k++) d[k] = vsilu_gradf(d[k], y[k]);
        return;
    }
    for (int k = 0; k < S; k++) d[k] = vsilu_gradf(d[k], y[k] * sc + sh);
}
ISA_VARIANTS(silu_grad_channel, (float *d, const float *y, float sc, float sh, int modulated, int S), (d, y, sc, sh, modulated, S))

ISA_INLINE void scale_channel_body(float *d, float sc, int S) {
    for (int k = 0; k < S; k++) d[k] = d[k] * sc;
}
ISA_VARIANTS(scale_channel, (float *d, float sc, int S), (d, sc, S))

void groupnorm_silu_backward(float *din, float *dgamma, float *dbeta, float *dmod, float *d, const float *in, const float *y, const float *mean,
                             const float *rstd, const float *gamma, const float *mod, int mod_ld, int planes, int B, int C, int S, int G) {
    int cg = C / G;
    /* over groups, images in order inside: a channel's dgamma, dbeta and
     * dmod sums are one thread's, in image order */
#pragma omp parallel for schedule(static) if ((size_t)B * C * S > 2 * NN_GRAIN)
    for (int g = 0; g < G; g++)
        for (int b = 0; b < B; b++) {
            size_t base = ((size_t)b * C + (size_t)g * cg) * S;
            const float *e = mod ? mod + (size_t)(b / planes) * mod_ld : NULL;
            float *de = mod && dmod ? dmod + (size_t)(b / planes) * mod_ld : NULL;
            for (int c = 0; c < cg; c++) {
                int ch = g * cg + c;
                float *dc = d + base + (size_t)c * S;
                const float *yc = y + base + (size_t)c * S;
                float sc = e ? 1.0f + e[ch] : 1.0f;
                silu_grad_channel_isa(dc, yc, sc, e ? e[C + ch] : 0.0f, e != NULL, S);
                if (!e) continue;
                /* the scale's and shift's sums before d becomes y's gradient */
                double ds = 0, dsh = 0;
                for (int k = 0; k < S; k++) {
                    ds += (double)dc[k] * yc[k];
                    dsh += dc[k];
                }
                if (de) de[ch] += (float)ds, de[C + ch] += (float)dsh;
                scale_channel_isa(dc, sc, S);
            }
            gn_bwd_group(din ? din + base : NULL, dgamma, dbeta, in + base, d + base, mean[b * G + g], rstd[b * G + g], gamma, g, cg, S);
        }
}
