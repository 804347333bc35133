/* The share of a 3x3 conv that comes from input channels constant along one
 * axis (the cross-plane conv's aggregated channels, docs/conventions.md §1). Such a
 * channel is a vector v[R]; at output (io, jo) the taps along the constant
 * axis only decide which kernel entries fall inside the image, so the conv
 * is a 1-D conv of v with the kernel summed over those taps. There are at
 * most three such tap sets (first row, inner rows, last row), so the work is
 * a few GEMMs of O x 3C by 3C x (images * R): O C 9 R per image instead of
 * the O C 9 R^2 of convolving the broadcast channels. */
#include "nn/ops.h"

#include "nn/gemm.h"
#include "nn/vmath.h"

#include <assert.h>
#include <string.h>

#define MAX_TAP_SETS 4

/* bit k set: tap k of the 3 lands inside [0, n) for output index o */
static unsigned tap_mask(int o, int stride, int pad, int n) {
    unsigned m = 0;
    for (int k = 0; k < 3; k++) {
        int i = o * stride - pad + k;
        if (i >= 0 && i < n) m |= 1u << k;
    }
    return m;
}

/* The tap sets of the Nb outputs along the constant axis: set[q] indexes masks[]. */
static int tap_sets(unsigned masks[MAX_TAP_SETS], int *set, int Nb, int stride, int pad, int R) {
    int ns = 0;
    for (int q = 0; q < Nb; q++) {
        unsigned m = tap_mask(q, stride, pad, R);
        int k = 0;
        while (k < ns && masks[k] != m) k++;
        if (k == ns) assert(ns < MAX_TAP_SETS), masks[ns++] = m;
        set[q] = k;
    }
    return ns;
}

/* The outputs along the broadcast axis as runs of one tap set: outputs
 * [lo, hi) all take set `set`. An image's edges differ, its inside is one run,
 * so the scatter loops below add a run's one value (or vector) without
 * looking a set up per element. */
typedef struct {
    int lo, hi, set;
} tap_run;

static int tap_runs(tap_run *runs, const int *set, int Nb) {
    int nr = 0;
    for (int q = 0; q < Nb; q++) {
        if (nr && runs[nr - 1].set == set[q]) runs[nr - 1].hi = q + 1;
        else runs[nr++] = (tap_run){q, q + 1, set[q]};
    }
    return nr;
}

size_t conv3_broadcast_scratch(int n, int C, int R, int O) {
    /* the 1-D im2col and its gradient, the summed kernels, the per-set outputs or gradients, the summed kernels' gradient */
    size_t cols = (size_t)3 * C * n * R;
    return 2 * cols + (size_t)2 * MAX_TAP_SETS * O * 3 * C + (size_t)MAX_TAP_SETS * O * n * R;
}

/* One slot's images whose vectors run along the same axis. */
typedef struct {
    int ng, No, Nb, ns, along;
    int *img; /* [ng] image index */
    int *set; /* [Nb] tap set of each output along the constant axis */
    unsigned masks[MAX_TAP_SETS];
} bgroup;

static int group_make(bgroup *g, int *img, int *set, const unsigned char *along, int period, int n, int S, int s, int a, int R, int stride, int pad,
                      int Ho, int Wo) {
    g->ng = 0, g->along = a, g->img = img, g->set = set;
    for (int k = 0; k < n; k++)
        if (along[(k % period) * S + s] == a) img[g->ng++] = k;
    g->No = a ? Ho : Wo, g->Nb = a ? Wo : Ho;
    g->ns = tap_sets(g->masks, set, g->Nb, stride, pad, R);
    return g->ng;
}

/* col[c*3+t][g*No+q] = v_img(g)[c][q*stride-pad+t], zero outside */
static void im2col_1d(float *col, const float *v, size_t vstride, const bgroup *g, int C, int R, int stride, int pad) {
    size_t ld = (size_t)g->ng * g->No;
    int No = g->No, q0[3], q1[3];
    for (int t = 0; t < 3; t++) conv_tap_range(t, stride, pad, R, No, &q0[t], &q1[t]);
#pragma omp parallel for schedule(static) if ((size_t)C * ld * 3 > 4 * NN_GRAIN)
    for (int c = 0; c < C; c++)
        for (int t = 0; t < 3; t++) {
            float *row = col + ((size_t)c * 3 + t) * ld;
            for (int k = 0; k < g->ng; k++) {
                const float *vc = v + (size_t)g->img[k] * vstride + (size_t)c * R;
                float *out = row + (size_t)k * No;
                int off = t - pad;
                for (int q = 0; q < q0[t]; q++) out[q] = 0.0f;
                if (stride == 1)
                    for (int q = q0[t]; q < q1[t]; q++) out[q] = vc[q + off];
                else
                    for (int q = q0[t]; q < q1[t]; q++) out[q] = vc[q * stride + off];
                for (int q = q1[t]; q < No; q++) out[q] = 0.0f;
            }
        }
}

/* wr[set][o][c*3+t]: the kernel of channel c summed over the taps of the
 * constant axis in the set. The set's taps are 0/1 factors so the loop has no
 * branch; adding a masked tap's +-0 leaves the sum's bits as skipping it would. */
static void reduce_weights(float *wr, const float *w, int ldw, const bgroup *g, int C, int O) {
    float on[MAX_TAP_SETS][3];
    for (int k = 0; k < g->ns; k++)
        for (int u = 0; u < 3; u++) on[k][u] = (float)(g->masks[k] >> u & 1);
    /* the taps of kernel entry t along the constant axis: a row (along) or a column of the 3x3 */
    int tap_step = g->along ? 1 : 3, entry_step = g->along ? 3 : 1;
#pragma omp parallel for schedule(static) if ((size_t)g->ns * O * C * 9 > 4 * NN_GRAIN)
    for (int o = 0; o < O; o++)
        for (int k = 0; k < g->ns; k++) {
            float *wro = wr + ((size_t)k * O + o) * C * 3;
            const float *wo = w + (size_t)o * ldw;
            float m0 = on[k][0], m1 = on[k][1], m2 = on[k][2];
            for (int c = 0; c < C; c++)
                for (int t = 0; t < 3; t++) {
                    const float *e = wo + (size_t)c * 9 + t * entry_step;
                    wro[c * 3 + t] = 0.0f + m0 * e[0] + m1 * e[tap_step] + m2 * e[2 * tap_step];
                }
        }
}

/* scratch: col [3C][n R], dcol [3C][n R], wr [sets][O][3C], per-set outputs or
 * gradients [sets][O][n R], the summed kernels' gradient [sets][O][3C] */
typedef struct {
    float *col, *dcol, *wr, *zs, *dwr;
} bscratch;

/* Slot s's images whose vectors run along axis a: their 1-D columns and the
 * summed kernels; returns how many there are. */
static int group_prepare(bgroup *g, bscratch *b, int *img, int *set, const float *v, const float *w, const bconv_dims *d, float *scratch, int s, int a) {
    int n = d->n, S = d->S, C = d->C, R = d->R, O = d->O, stride = d->stride, pad = d->pad, ldw = d->ldw;
    if (!group_make(g, img, set, d->along, d->period, n, S, s, a, R, stride, pad, d->Ho, d->Wo)) return 0;
    size_t cols = (size_t)3 * C * n * R, K = (size_t)3 * C;
    b->col = scratch, b->dcol = b->col + cols, b->wr = b->dcol + cols, b->zs = b->wr + (size_t)MAX_TAP_SETS * O * K;
    b->dwr = b->zs + (size_t)g->ns * O * g->ng * g->No;
    im2col_1d(b->col, v + (size_t)s * C * R, (size_t)S * C * R, g, C, R, stride, pad);
    reduce_weights(b->wr, w + (size_t)s * C * 9, ldw, g, C, O);
    return g->ng;
}

void conv3_broadcast_forward(float *y, const float *v, const float *w, const bconv_dims *d, float *scratch) {
    int n = d->n, S = d->S, C = d->C, R = d->R, O = d->O, Ho = d->Ho, Wo = d->Wo;
    int img[n], set[R + 1];
    tap_run runs[R + 1];
    size_t P = (size_t)Ho * Wo;
    for (int s = 0; s < S; s++)
        for (int a = 0; a < 2; a++) {
            bgroup g;
            bscratch b;
            if (!group_prepare(&g, &b, img, set, v, w, d, scratch, s, a)) continue;
            int K = 3 * C, NQ = g.ng * g.No;
            float *col = b.col, *wr = b.wr, *z = b.zs;
            nn_forward_flops += 2.0 * g.ns * O * K * NQ;
            /* z[set][o][k*No+q] = wr[set][o][K] . col[K][NQ] */
            gemm(0, 0, g.ns * O, NQ, K, 1.0f, wr, K, col, NQ, 0.0f, z, NQ);
            int nr = tap_runs(runs, set, g.Nb);
            size_t zset = (size_t)O * NQ;
            /* y[io][jo] += z[set][k*No + q]: q runs along the vector (jo when a is 0, io when 1), set along the broadcast axis */
#pragma omp parallel for collapse(2) schedule(static) if ((size_t)g.ng * O * P > 2 * NN_GRAIN)
            for (int k = 0; k < g.ng; k++)
                for (int o = 0; o < O; o++) {
                    float *yo = y + ((size_t)g.img[k] * O + o) * P;
                    const float *zo = z + (size_t)o * NQ + (size_t)k * g.No;
                    for (int io = 0; io < Ho; io++) {
                        float *yr = yo + (size_t)io * Wo;
                        if (!a) {
                            const float *zr = zo + set[io] * zset;
                            for (int jo = 0; jo < Wo; jo++) yr[jo] += zr[jo];
                        } else
                            for (int r = 0; r < nr; r++) {
                                float v = zo[runs[r].set * zset + io];
                                for (int jo = runs[r].lo; jo < runs[r].hi; jo++) yr[jo] += v;
                            }
                    }
                }
        }
}

void conv3_broadcast_backward(float *dv, float *dw, const float *dy, const float *v, const float *w, const bconv_dims *d, float *scratch) {
    int n = d->n, S = d->S, C = d->C, R = d->R, O = d->O, stride = d->stride, pad = d->pad, Ho = d->Ho, Wo = d->Wo, ldw = d->ldw;
    int img[n], set[R + 1];
    tap_run runs[R + 1];
    size_t P = (size_t)Ho * Wo;
    for (int s = 0; s < S; s++)
        for (int a = 0; a < 2; a++) {
            bgroup g;
            bscratch b;
            if (!group_prepare(&g, &b, img, set, v, w, d, scratch, s, a)) continue;
            int K = 3 * C, NQ = g.ng * g.No;
            float *col = b.col, *dcol = b.dcol, *wr = b.wr, *gs = b.zs;
            size_t gset = (size_t)O * NQ;
            /* gs[set][o][k*No+q]: dy summed over the outputs of each tap set */
            memset(gs, 0, (size_t)g.ns * gset * sizeof *gs);
            int nr = tap_runs(runs, set, g.Nb);
            /* each sum takes its terms in the order of the outputs (io, then jo), as the forward's transpose read row by row */
#pragma omp parallel for collapse(2) schedule(static) if ((size_t)g.ng * O * P > 2 * NN_GRAIN)
            for (int k = 0; k < g.ng; k++)
                for (int o = 0; o < O; o++) {
                    const float *dyo = dy + ((size_t)g.img[k] * O + o) * P;
                    float *go = gs + (size_t)o * NQ + (size_t)k * g.No;
                    for (int io = 0; io < Ho; io++) {
                        const float *dr = dyo + (size_t)io * Wo;
                        if (!a) {
                            float *gr = go + set[io] * gset;
                            for (int jo = 0; jo < Wo; jo++) gr[jo] += dr[jo];
                        } else
                            for (int r = 0; r < nr; r++) {
                                float *acc = go + runs[r].set * gset + io, sum = *acc;
                                for (int jo = runs[r].lo; jo < runs[r].hi; jo++) sum += dr[jo];
                                *acc = sum;
                            }
                    }
                }
            if (dw) {
                /* dwr[set][o][K] = gs[set][o][NQ] . col^T */
                float *dwr = b.dwr;
                gemm(0, 1, g.ns * O, K, NQ, 1.0f, gs, NQ, col, NQ, 0.0f, dwr, K);
#pragma omp parallel for schedule(static) if ((size_t)O * C * 9 * g.ns > 4 * NN_GRAIN)
                for (int o = 0; o < O; o++)
                    for (int c = 0; c < C; c++)
                        for (int t = 0; t < 3; t++)
                            for (int u = 0; u < 3; u++) {
                                float sum = 0;
                                for (int k = 0; k < g.ns; k++)
                                    if (g.masks[k] >> u & 1) sum += dwr[(((size_t)k * O + o) * C + c) * 3 + t];
                                dw[(size_t)o * ldw + (size_t)s * C * 9 + (size_t)c * 9 + (a ? t * 3 + u : u * 3 + t)] += sum;
                            }
            }
            if (!dv) continue;
            /* dcol[K][NQ] = wr^T[K][ns O] . gs[ns O][NQ], then the 1-D col2im */
            gemm(1, 0, K, NQ, g.ns * O, 1.0f, wr, K, gs, NQ, 0.0f, dcol, NQ);
            int q0[3], q1[3];
            for (int t = 0; t < 3; t++) conv_tap_range(t, stride, pad, R, g.No, &q0[t], &q1[t]);
#pragma omp parallel for schedule(static) if ((size_t)C * NQ * 3 > 4 * NN_GRAIN)
            for (int c = 0; c < C; c++)
                for (int k = 0; k < g.ng; k++) {
                    float *dvc = dv + (size_t)g.img[k] * S * C * R + (size_t)s * C * R + (size_t)c * R;
                    for (int t = 0; t < 3; t++) {
                        const float *row = dcol + ((size_t)c * 3 + t) * NQ + (size_t)k * g.No;
                        int off = t - pad;
                        if (stride == 1)
                            for (int q = q0[t]; q < q1[t]; q++) dvc[q + off] += row[q];
                        else
                            for (int q = q0[t]; q < q1[t]; q++) dvc[q * stride + off] += row[q];
                    }
                }
        }
}
