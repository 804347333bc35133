#include "diffusion/guidance.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>


int dd_lowpass_init(dd_lowpass *f, int R, int k, int kind, ts_err *err) {
    if (k < 1 || R % k) return ts_fail(err, TS_EINPUT, "filter_factor %d must divide the plane resolution %d", k, R);
    f->R = R, f->k = k, f->kind = kind;
    return TS_OK;
}

void dd_lowpass_down(const dd_lowpass *f, const float *x, float *lo, size_t n) {
    int R = f->R, k = f->k, r = R / k;
    double inv = 1.0 / ((double)k * k);
    for (size_t c = 0; c < n; c++) {
        const float *xi = x + c * (size_t)R * R;
        float *o = lo + c * (size_t)r * r;
        for (int a = 0; a < r; a++)
            for (int b = 0; b < r; b++) {
                double s = 0;
                for (int i = 0; i < k; i++)
                    for (int j = 0; j < k; j++) s += xi[(size_t)(a * k + i) * R + b * k + j];
                o[a * r + b] = (float)(s * inv);
            }
    }
}

void dd_lowpass_down_t(const dd_lowpass *f, const float *dlo, float *dx, size_t n) {
    int R = f->R, k = f->k, r = R / k;
    float inv = (float)(1.0 / ((double)k * k));
    for (size_t c = 0; c < n; c++) {
        const float *d = dlo + c * (size_t)r * r;
        float *o = dx + c * (size_t)R * R;
        for (int i = 0; i < R; i++)
            for (int j = 0; j < R; j++) o[(size_t)i * R + j] = d[(i / k) * r + j / k] * inv;
    }
}

/* the two taps and the weight of the second for output index i (bilinear, align_corners=False) */
static void bilinear_taps(int i, int k, int r, int *i0, int *i1, double *w1) {
    double src = (i + 0.5) / k - 0.5;
    if (src < 0) src = 0;
    int a = (int)floor(src);
    if (a > r - 1) a = r - 1;
    *i0 = a;
    *i1 = a + 1 < r ? a + 1 : r - 1;
    *w1 = src - a;
}

void dd_lowpass_up(const dd_lowpass *f, const float *lo, float *y, size_t n) {
    int R = f->R, k = f->k, r = R / k;
    for (size_t c = 0; c < n; c++) {
        const float *l = lo + c * (size_t)r * r;
        float *o = y + c * (size_t)R * R;
        for (int i = 0; i < R; i++) {
            if (f->kind == DD_FILTER_BOX) {
                for (int j = 0; j < R; j++) o[(size_t)i * R + j] = l[(i / k) * r + j / k];
                continue;
            }
            int a0, a1, b0, b1;
            double wa, wb;
            bilinear_taps(i, k, r, &a0, &a1, &wa);
            for (int j = 0; j < R; j++) {
                bilinear_taps(j, k, r, &b0, &b1, &wb);
                double top = (1 - wb) * l[a0 * r + b0] + wb * l[a0 * r + b1], bot = (1 - wb) * l[a1 * r + b0] + wb * l[a1 * r + b1];
                o[(size_t)i * R + j] = (float)((1 - wa) * top + wa * bot);
            }
        }
    }
}

void dd_lowpass_up_t(const dd_lowpass *f, const float *dy, float *dlo, size_t n) {
    int R = f->R, k = f->k, r = R / k;
    memset(dlo, 0, n * (size_t)r * r * sizeof *dlo);
    for (size_t c = 0; c < n; c++) {
        const float *d = dy + c * (size_t)R * R;
        float *l = dlo + c * (size_t)r * r;
        for (int i = 0; i < R; i++) {
            if (f->kind == DD_FILTER_BOX) {
                for (int j = 0; j < R; j++) l[(i / k) * r + j / k] += d[(size_t)i * R + j];
                continue;
            }
            int a0, a1, b0, b1;
            double wa, wb;
            bilinear_taps(i, k, r, &a0, &a1, &wa);
            for (int j = 0; j < R; j++) {
                bilinear_taps(j, k, r, &b0, &b1, &wb);
                double g = d[(size_t)i * R + j];
                l[a0 * r + b0] += (float)((1 - wa) * (1 - wb) * g);
                l[a0 * r + b1] += (float)((1 - wa) * wb * g);
                l[a1 * r + b0] += (float)(wa * (1 - wb) * g);
                l[a1 * r + b1] += (float)(wa * wb * g);
            }
        }
    }
}

double dd_structure_loss(const dd_lowpass *f, const float *y, const float *ref_lo, size_t n, int reduction, float *grad, float *work) {
    int R = f->R, r = R / f->k;
    size_t nl = n * (size_t)r * r, nh = n * (size_t)R * R;
    float *ylo = work, *dlo = work + nl, *diff = work + 2 * nl;
    dd_lowpass_down(f, y, ylo, n);
    for (size_t i = 0; i < nl; i++) dlo[i] = ylo[i] - ref_lo[i];
    dd_lowpass_up(f, dlo, diff, n); /* F(y) - F(f), F being linear */
    double loss = 0, scale = reduction == DD_REDUCE_MEAN ? 1.0 / (double)nh : 1.0;
    for (size_t i = 0; i < nh; i++) loss += (double)diff[i] * diff[i];
    for (size_t i = 0; i < nh; i++) diff[i] = (float)(2 * scale * diff[i]);
    dd_lowpass_up_t(f, diff, dlo, n);
    dd_lowpass_down_t(f, dlo, grad, n);
    return loss * scale;
}

static void softmax_row(const float *z, int K, double *p) {
    double m = z[0], s = 0;
    for (int k = 1; k < K; k++) m = fmax(m, z[k]);
    for (int k = 0; k < K; k++) s += (p[k] = exp(z[k] - m));
    for (int k = 0; k < K; k++) p[k] /= s;
}

#define CLS_MAX_CLASSES 64

/* the classifier's logits for B triplanes at t (NULL when out of memory) */
static t4 logits_at(unet *cls, t4 x, int t, int *B) {
    int planes = cls->cfg.cross ? 3 : 1;
    *B = x.n / planes;
    float *tt = malloc((size_t)(*B > 0 ? *B : 1) * sizeof *tt);
    t4 none = {0};
    if (!tt) return none;
    for (int b = 0; b < *B; b++) tt[b] = (float)t;
    t4 lg = unet_forward(cls, x, tt, NULL);
    free(tt);
    return lg;
}

int dd_classifier_prob(unet *cls, t4 x, int t, int label, double *prob) {
    int B, K = cls->cfg.out_channels;
    t4 lg = logits_at(cls, x, t, &B);
    double p[CLS_MAX_CLASSES];
    for (int b = 0; b < B; b++) {
        if (!lg.d || K > CLS_MAX_CLASSES) { prob[b] = NAN; continue; }
        softmax_row(lg.d + (size_t)b * K, K, p);
        prob[b] = p[label];
    }
    return lg.d ? 0 : -1;
}

int dd_classifier_grad(unet *cls, t4 x, int t, int label, float *grad, double *loss, double *prob) {
    int B, K = cls->cfg.out_channels;
    t4 lg = logits_at(cls, x, t, &B);
    float *dl = malloc(((size_t)B * K + 1) * sizeof *dl);
    if (!lg.d || !dl || K > CLS_MAX_CLASSES) {
        for (size_t i = 0; i < t4_len(x); i++) grad[i] = NAN; /* never used as a gradient */
        free(dl);
        return K > CLS_MAX_CLASSES ? -2 : -1;
    }
    double p[CLS_MAX_CLASSES];
    /* d(-log p_label)/dz = softmax - onehot, for each triplane on its own */
    for (int b = 0; b < B; b++) {
        softmax_row(lg.d + (size_t)b * K, K, p);
        for (int k = 0; k < K; k++) dl[(size_t)b * K + k] = (float)(p[k] - (k == label));
        if (loss) loss[b] = -log(fmax(p[label], 1e-300));
        if (prob) prob[b] = p[label];
    }
    t4 dy = lg;
    dy.d = dl;
    t4 dx = unet_backward(cls, dy);
    free(dl);
    if (!dx.d) return -1;
    memcpy(grad, dx.d, t4_len(x) * sizeof *grad);
    return 0;
}

int dd_classifier_grad_x0(unet *cls, const dd_schedule *s, t4 y, const float *eps, int t, int label, float *x0, float *grad, double *loss,
                          double *prob) {
    size_t n = t4_len(y);
    double ra = s->sqrt_recip_abar[t], rm = s->sqrt_recipm1_abar[t];
    dd_predict_x0(s, t, y.d, eps, x0, n, 1);
    t4 in = y;
    in.d = x0;
    int rc = dd_classifier_grad(cls, in, 0, label, grad, loss, prob);
    if (rc) return rc;
    for (size_t i = 0; i < n; i++) {
        double raw = ra * y.d[i] - rm * eps[i];
        grad[i] = fabs(raw) > 1 ? 0.0f : (float)(ra * grad[i]);
    }
    return 0;
}
