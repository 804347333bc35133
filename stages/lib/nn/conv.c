/* 2-D convolution: im2col, the grouped-GEMM and shifted-GEMM "same" paths, forward and backward, and the choice of Winograd (winograd.c) for the 3x3 same convs it serves (declared in nn/ops.h) */
#include "nn/ops.h"

#include "nn/gemm.h"
#include "nn/vmath.h"

#include <math.h>
#include <omp.h>
#include <string.h>

/* ---------------------------------------------------------------- conv2d */

conv_dims conv_dims_make(int B, int C, int H, int W, int O, int k, int stride, int pad) {
    conv_dims d = {B, C, H, W, O, k, stride, pad, (H + 2 * pad - k) / stride + 1, (W + 2 * pad - k) / stride + 1};
    return d;
}

static int conv_is_pointwise(const conv_dims *d) { return d->k == 1 && d->stride == 1 && d->pad == 0; }

/* stride 1 and an output the input's size: the input gradient is the same
 * conv of dy with the kernel flipped and in/out swapped, so the backward
 * pass needs no scatter (col2im) */
static int conv_is_same(const conv_dims *d) { return d->stride == 1 && d->Ho == d->H && d->Wo == d->W; }

/* Images per GEMM: as many as keep the column matrix under CONV_COLS_MAX
 * floats, so small images make one wide GEMM (which threads well) and the
 * workspace stays bounded for large ones. */
#define CONV_COLS_MAX ((size_t)1 << 22)
int nn_conv_group_cap = 0;

static int capped(size_t nb, int B) {
    if (nn_conv_group_cap > 0 && nb > (size_t)nn_conv_group_cap) nb = (size_t)nn_conv_group_cap;
    return nb < 1 ? 1 : nb > (size_t)B ? B : (int)nb;
}

static int conv_group(const conv_dims *d) {
    if (omp_get_max_threads() == 1) return 1; /* one thread runs small GEMMs as fast; the copies would cost */
    size_t kk = (size_t)d->k * d->k, per = (d->C > d->O ? d->C : d->O) * kk * (size_t)d->Ho * d->Wo;
    return capped(per ? CONV_COLS_MAX / per : 1, d->B);
}

/* workspace layout of one group of nb images (NP = nb*P columns):
 *   col [C*kk][NP]   im2col of x (or x gathered, pointwise)
 *   aux [max(C,O)*kk][NP]   im2col of dy (same conv) or the columns' gradient
 *   gath [O][NP]     dy gathered / the output before the scatter
 *   tmp [max(C,O)][NP]   the input gradient before the scatter; dy transposed
 *   wt  [C][O*kk]    the flipped kernel (same conv)
 *   dwt [C*kk][O]    the weight gradient transposed */
typedef struct {
    float *col, *aux, *gath, *tmp, *wt, *dwt;
} conv_ws;

static conv_ws conv_ws_layout(float *ws, const conv_dims *d) {
    size_t kk = (size_t)d->k * d->k, NP = (size_t)conv_group(d) * d->Ho * d->Wo, mx = d->C > d->O ? d->C : d->O;
    conv_ws w;
    w.col = ws;
    w.aux = w.col + d->C * kk * NP;
    w.gath = w.aux + mx * kk * NP;
    w.tmp = w.gath + d->O * NP;
    w.wt = w.tmp + mx * NP;
    w.dwt = w.wt + kk * d->C * d->O;
    return w;
}

static size_t same_scratch_size(const conv_dims *d);

size_t conv2d_scratch_size(const conv_dims *d) {
    if (winograd3_applies(d)) return winograd3_scratch_size(d);
    if (conv_is_same(d) && !conv_is_pointwise(d)) return same_scratch_size(d);
    size_t kk = (size_t)d->k * d->k, NP = (size_t)conv_group(d) * d->Ho * d->Wo, mx = d->C > d->O ? d->C : d->O;
    return (d->C * kk + mx * kk + d->O + mx) * NP + 2 * kk * d->C * d->O;
}

/* dst[c][r] = src[r][c] for src[R][C] (row strides lds, ldd), in 16 x 16 tiles */
ISA_INLINE void transpose_body(float *dst, size_t ldd, const float *src, size_t lds, int R, int C) {
    for (int r0 = 0; r0 < R; r0 += 16)
        for (int c0 = 0; c0 < C; c0 += 16) {
            int r1 = NN_MIN(r0 + 16, R), c1 = NN_MIN(c0 + 16, C);
            for (int c = c0; c < c1; c++)
                for (int r = r0; r < r1; r++) dst[(size_t)c * ldd + r] = src[(size_t)r * lds + c];
        }
}
ISA_VARIANTS(transpose, (float *dst, size_t ldd, const float *src, size_t lds, int R, int C), (dst, ldd, src, lds, R, C))

/* dst[q][r] = src[r * lds + off + q], q < Q: rows of a strided matrix transposed */
ISA_INLINE void transpose_rows_body(float *dst, size_t ldd, const float *src, size_t lds, size_t off, int R, int Q) {
    for (int q0 = 0; q0 < Q; q0 += 16)
        for (int r0 = 0; r0 < R; r0 += 16) {
            int q1 = NN_MIN(q0 + 16, Q), r1 = NN_MIN(r0 + 16, R);
            for (int q = q0; q < q1; q++)
                for (int r = r0; r < r1; r++) dst[(size_t)q * ldd + r] = src[(size_t)r * lds + off + q];
        }
}
ISA_VARIANTS(transpose_rows, (float *dst, size_t ldd, const float *src, size_t lds, size_t off, int R, int Q), (dst, ldd, src, lds, off, R, Q))

/* The same two transposes over column blocks, threaded: each block is one
 * thread's copy, so the result does not depend on the split. */
#define TRANSPOSE_BLOCK 1024
static void transpose_par(float *dst, size_t ldd, const float *src, size_t lds, int R, int C) {
#pragma omp parallel for schedule(static) if ((size_t)R * C > 4 * NN_GRAIN)
    for (int c0 = 0; c0 < C; c0 += TRANSPOSE_BLOCK) transpose_isa(dst + (size_t)c0 * ldd, ldd, src + c0, lds, R, NN_MIN(TRANSPOSE_BLOCK, C - c0));
}

static void transpose_rows_par(float *dst, size_t ldd, const float *src, size_t lds, size_t off, int R, int Q) {
#pragma omp parallel for schedule(static) if ((size_t)R * Q > 4 * NN_GRAIN)
    for (int q0 = 0; q0 < Q; q0 += TRANSPOSE_BLOCK)
        transpose_rows_isa(dst + (size_t)q0 * ldd, ldd, src, lds, off + q0, R, NN_MIN(TRANSPOSE_BLOCK, Q - q0));
}

/* dst[c][r] += src[r][c] */
ISA_INLINE void transpose_add_body(float *dst, size_t ldd, const float *src, size_t lds, int R, int C) {
    for (int r0 = 0; r0 < R; r0 += 16)
        for (int c0 = 0; c0 < C; c0 += 16) {
            int r1 = NN_MIN(r0 + 16, R), c1 = NN_MIN(c0 + 16, C);
            for (int c = c0; c < c1; c++)
                for (int r = r0; r < r1; r++) dst[(size_t)c * ldd + r] += src[(size_t)r * lds + c];
        }
}
ISA_VARIANTS(transpose_add, (float *dst, size_t ldd, const float *src, size_t lds, int R, int C), (dst, ldd, src, lds, R, C))

void conv_tap_range(int tap, int stride, int pad, int n_in, int n_out, int *lo, int *hi) {
    int off = tap - pad, a = 0, b = n_out;
    while (a < b && a * stride + off < 0) a++;
    while (b > a && (b - 1) * stride + off >= n_in) b--;
    *lo = a, *hi = b;
}

/* the output columns [ox0, ox1) whose input column ox*stride - pad + kx is inside the image */
static void valid_cols(const conv_dims *d, int kx, int *ox0, int *ox1) { conv_tap_range(kx, d->stride, d->pad, d->W, d->Wo, ox0, ox1); }

/* rows of col[C*k*k][ldc] (one image's Ho*Wo values each) for channel c;
 * zero where the window leaves the image */
ISA_INLINE void im2col_channel_body(float *col, size_t ldc, const float *plane, const conv_dims *d, int c) {
    int Wo = d->Wo, st = d->stride;
    for (int ky = 0; ky < d->k; ky++)
        for (int kx = 0; kx < d->k; kx++) {
            float *row = col + ((size_t)(c * d->k + ky) * d->k + kx) * ldc;
            int ox0, ox1, off = kx - d->pad;
            valid_cols(d, kx, &ox0, &ox1);
            for (int oy = 0; oy < d->Ho; oy++) {
                int iy = oy * st - d->pad + ky;
                float *r = row + (size_t)oy * Wo;
                if (iy < 0 || iy >= d->H || ox0 >= ox1) {
                    for (int ox = 0; ox < Wo; ox++) r[ox] = 0.0f;
                    continue;
                }
                const float *src = plane + (size_t)iy * d->W + off;
                for (int ox = 0; ox < ox0; ox++) r[ox] = 0.0f;
                if (st == 1)
                    for (int ox = ox0; ox < ox1; ox++) r[ox] = src[ox];
                else
                    for (int ox = ox0; ox < ox1; ox++) r[ox] = src[ox * st];
                for (int ox = ox1; ox < Wo; ox++) r[ox] = 0.0f;
            }
        }
}
ISA_VARIANTS(im2col_channel, (float *col, size_t ldc, const float *plane, const conv_dims *d, int c), (col, ldc, plane, d, c))

/* col[C*k*k][ldc]: image j of nb at column j*P */
static void im2col(float *col, size_t ldc, const float *img, int nb, const conv_dims *d) {
    size_t P = (size_t)d->Ho * d->Wo, plane = (size_t)d->H * d->W;
#pragma omp parallel for collapse(2) schedule(static) if ((size_t)nb * d->C * P * d->k * d->k > 4 * NN_GRAIN)
    for (int j = 0; j < nb; j++)
        for (int c = 0; c < d->C; c++) im2col_channel_isa(col + j * P, ldc, img + ((size_t)j * d->C + c) * plane, d, c);
}

/* plane c += its rows of col scattered back (the adjoint of im2col) */
ISA_INLINE void col2im_channel_body(float *plane, const float *col, size_t ldc, const conv_dims *d, int c) {
    int st = d->stride;
    for (int ky = 0; ky < d->k; ky++)
        for (int kx = 0; kx < d->k; kx++) {
            const float *row = col + ((size_t)(c * d->k + ky) * d->k + kx) * ldc;
            int ox0, ox1, off = kx - d->pad;
            valid_cols(d, kx, &ox0, &ox1);
            for (int oy = 0; oy < d->Ho; oy++) {
                int iy = oy * st - d->pad + ky;
                if (iy < 0 || iy >= d->H) continue;
                const float *r = row + (size_t)oy * d->Wo;
                float *dst = plane + (size_t)iy * d->W + off;
                if (st == 1)
                    for (int ox = ox0; ox < ox1; ox++) dst[ox] += r[ox];
                else
                    for (int ox = ox0; ox < ox1; ox++) dst[ox * st] += r[ox];
            }
        }
}
ISA_VARIANTS(col2im_channel, (float *plane, const float *col, size_t ldc, const conv_dims *d, int c), (plane, col, ldc, d, c))

static void col2im_add(float *img, const float *col, size_t ldc, int nb, const conv_dims *d) {
    size_t P = (size_t)d->Ho * d->Wo, plane = (size_t)d->H * d->W;
#pragma omp parallel for collapse(2) schedule(static) if ((size_t)nb * d->C * P * d->k * d->k > 4 * NN_GRAIN)
    for (int j = 0; j < nb; j++)
        for (int c = 0; c < d->C; c++) col2im_channel_isa(img + ((size_t)j * d->C + c) * plane, col + j * P, ldc, d, c);
}

/* m[R][nb*P] <-> nb images [R][P]: gather, scatter (with a bias), scatter-add */
static void gather_images(float *m, const float *img, int nb, int R, size_t P) {
#pragma omp parallel for collapse(2) schedule(static) if ((size_t)nb * R * P > 4 * NN_GRAIN)
    for (int j = 0; j < nb; j++)
        for (int r = 0; r < R; r++) memcpy(m + (size_t)r * nb * P + j * P, img + ((size_t)j * R + r) * P, P * sizeof *m);
}

ISA_INLINE void row_copy_bias_body(float *dst, const float *src, float b, size_t P) {
    for (size_t p = 0; p < P; p++) dst[p] = src[p] + b;
}
ISA_VARIANTS(row_copy_bias, (float *dst, const float *src, float b, size_t P), (dst, src, b, P))

ISA_INLINE void row_add_body(float *dst, const float *src, size_t P) {
    for (size_t p = 0; p < P; p++) dst[p] += src[p];
}
ISA_VARIANTS(row_add, (float *dst, const float *src, size_t P), (dst, src, P))

static void scatter_images(float *img, const float *m, const float *bias, int add, int nb, int R, size_t P) {
#pragma omp parallel for collapse(2) schedule(static) if ((size_t)nb * R * P > 4 * NN_GRAIN)
    for (int j = 0; j < nb; j++)
        for (int r = 0; r < R; r++) {
            float *dst = img + ((size_t)j * R + r) * P;
            const float *src = m + (size_t)r * nb * P + j * P;
            if (add) row_add_isa(dst, src, P);
            else row_copy_bias_isa(dst, src, bias ? bias[r] : 0.0f, P);
        }
}

/* ---- "same" convs (stride 1, output the input's size) by shifted GEMMs.
 *
 * The nb images of a group lie in one padded row per channel: image j's
 * pixel (y, x) at lead + j*Sp + y*Wp + x, with p zero columns after each
 * image row (Wp = W + p), p zero rows after each image (Sp = (H + p) Wp),
 * lead = p*Wp + p zeros first and zeros after up to a multiple of 16: a
 * row's right padding is the next row's left padding, an image's bottom rows
 * the next image's top rows, so the padding costs about half the work it
 * would with a full frame per image. Output pixel (y, x) of image j is
 * computed at q = j*Sp + y*Wp + x, from the input at q + ky*Wp + kx: each
 * kernel tap is one GEMM reading the padded row at that offset or, for
 * narrow inputs, each kernel row one GEMM over k row-shifted copies (k, not
 * k*k, copies as im2col makes). The q between rows and images are computed
 * and dropped; they read only padding and other rows, never outside the
 * buffer. */
typedef struct {
    int nb, Wp;
    size_t Sp, lead, ld, nq; /* padded image, zeros first, row length of a shifted copy, output positions */
} same_geo;

static same_geo same_geometry(const conv_dims *d, int nb) {
    same_geo g;
    g.nb = nb, g.Wp = d->W + d->pad;
    g.Sp = (size_t)(d->H + d->pad) * g.Wp;
    g.lead = (size_t)d->pad * g.Wp + d->pad;
    g.ld = (g.lead + (size_t)nb * g.Sp + 15) / 16 * 16; /* rows 64-byte aligned */
    g.nq = (size_t)(nb - 1) * g.Sp + (size_t)(d->H - 1) * g.Wp + d->W;
    return g;
}

/* Inputs of this many channels or more skip the shifted copies: k*k GEMMs
 * over K = C, each at its own offset, run within a few percent of k GEMMs
 * over K = C*k, and the copies cost more than that (measured here from 16
 * channels up: convs 5-35% faster; below 16 the short GEMMs lose). */
#define SAME_COPIES_BELOW 16
static int same_shifts(int channels, int k) { return channels < SAME_COPIES_BELOW ? k : 1; }

/* The workspace of a same conv, as offsets in floats: xs [C*Sx][ld] (the
 * input's copies), ys [O*Sy][ld] (the output gradient's), acc [max(C,O)][ld],
 * wk [k*k][C*O], dwk [k*k][C*O], dyt [nq][O]; Sx, Sy from same_shifts. */
typedef struct {
    size_t xs, ys, acc, wk, dwk, dyt, size;
} same_ws;

static same_ws same_layout(const conv_dims *d, const same_geo *g) {
    size_t mx = d->C > d->O ? d->C : d->O, kk = (size_t)d->k * d->k;
    same_ws w;
    w.xs = 0;
    w.ys = w.xs + (size_t)d->C * same_shifts(d->C, d->k) * g->ld;
    w.acc = w.ys + (size_t)d->O * same_shifts(d->O, d->k) * g->ld;
    w.wk = w.acc + mx * g->ld;
    w.dwk = w.wk + kk * d->C * d->O;
    w.dyt = w.dwk + kk * d->C * d->O;
    w.size = w.dyt + g->nq * d->O;
    return w;
}

/* images per group: the padded rows of the largest block of xs, ys and acc
 * under CONV_COLS_MAX floats */
static int same_group(const conv_dims *d) {
    same_geo g1 = same_geometry(d, 1);
    same_ws w = same_layout(d, &g1);
    size_t rows = w.ys - w.xs;
    if (w.acc - w.ys > rows) rows = w.acc - w.ys;
    if (w.wk - w.acc > rows) rows = w.wk - w.acc;
    rows /= g1.ld;
    size_t per = rows * g1.Sp;
    return capped(CONV_COLS_MAX / (per ? per : 1), d->B);
}

static size_t same_scratch_size(const conv_dims *d) {
    same_geo g = same_geometry(d, same_group(d));
    return same_layout(d, &g).size;
}

/* rows [ch*S + s][ld] for s < S: channel ch of the nb images, padded, shifted
 * left by s. Shift 0 is written in one pass, zeros only into the padding;
 * the others are one copy of it each, offset by s. */
static void shifted_copies(float *xs, const float *img, int nb, int Cn, int S, const conv_dims *d, const same_geo *g) {
    int p = d->pad, H = d->H, W = d->W;
    size_t plane = (size_t)H * W;
#pragma omp parallel for schedule(static) if ((size_t)Cn * S * g->ld > 4 * NN_GRAIN)
    for (int ch = 0; ch < Cn; ch++) {
        float *row = xs + (size_t)ch * S * g->ld, *at = row + g->lead;
        memset(row, 0, g->lead * sizeof *row);
        for (int j = 0; j < nb; j++) {
            const float *src = img + ((size_t)j * Cn + ch) * plane;
            for (int y = 0; y < H; y++, at += g->Wp) {
                memcpy(at, src + (size_t)y * W, (size_t)W * sizeof *at);
                for (int z = 0; z < p; z++) at[W + z] = 0.0f;
            }
            memset(at, 0, (size_t)p * g->Wp * sizeof *at);
            at += (size_t)p * g->Wp;
        }
        memset(at, 0, (size_t)(row + g->ld - at) * sizeof *at);
        for (int sft = 1; sft < S; sft++) {
            float *dst = row + (size_t)sft * g->ld;
            memcpy(dst, row + sft, (g->ld - sft) * sizeof *dst);
            memset(dst + g->ld - sft, 0, (size_t)sft * sizeof *dst);
        }
    }
}

/* The output positions go in column blocks, all k*k GEMMs of a block before
 * the next: its accumulator and the input columns its taps read (about
 * (R + K) * 1,100 floats, 140-520 KB here) stay in a core's L2 cache through
 * the k*k accumulations, where a GEMM over all positions streams the whole
 * accumulator (6.7 MB for the cross-plane demo model's 32 channels of 48
 * images) through memory k*k times. Measured on the cross-plane demo model's
 * step at one thread: its 32-channel taps ran at 66 GFLOP/s, blocked at 157,
 * and the step takes 0.90x the time; at two threads, and for the concat
 * model, the step is within the machine's noise of before. 512 to 2,048
 * columns are alike; 1,024 is taken. The blocks go over the threads, each
 * GEMM single threaded, and a GEMM's sum over K does not depend on its
 * number of columns, so the bits are those of one GEMM over all positions,
 * threaded or not (tested). */
int nn_same_block_cols = 1024;

/* acc[R][q0..q0+n) (R = O or C) = sum over ky and kx groups j of
 * wk[ky][j][R][Cn*S] . xs[Cn*S][ld] at column offset ky*Wp + j*S (S shifted
 * copies: k GEMMs over K = Cn*k, or k*k over K = Cn when S = 1) */
static void shifted_block(float *acc, const float *wk, const float *xs, int R, int K, int S, size_t q0, int n, const conv_dims *d, const same_geo *g) {
    int nj = d->k / S;
    for (int ky = 0; ky < d->k; ky++)
        for (int j = 0; j < nj; j++)
            gemm(0, 0, R, n, K, 1.0f, wk + ((size_t)ky * nj + j) * R * K, K, xs + q0 + (size_t)ky * g->Wp + (size_t)j * S, (int)g->ld, ky || j ? 1.0f : 0.0f,
                 acc + q0, (int)g->ld);
}

/* The block width: at most nn_same_block_cols, the blocks as many as a
 * multiple of the threads and as wide as each other (to 16 columns), so the
 * threads get equal shares: with 13 blocks of 1,024 for 12 images of 32 x 32,
 * one of two threads waited a tenth of the GEMMs' time for the other. */
size_t nn_same_block_width(size_t nq, int threads) {
    if (nn_same_block_cols <= 0) return nq;
    size_t bc = (size_t)nn_same_block_cols, nblk = (nq + bc - 1) / bc;
    if (nblk == 1 || threads < 2) return bc;
    nblk = (nblk + threads - 1) / threads * threads;
    return ((nq + nblk - 1) / nblk + 15) / 16 * 16;
}

/* the same over all nq positions, block by block */
static void shifted_gemms(float *acc, const float *wk, const float *xs, int R, int Cn, int S, const conv_dims *d, const same_geo *g) {
    size_t bc = nn_same_block_width(g->nq, omp_get_max_threads());
    int nblk = (int)((g->nq + bc - 1) / bc);
    if (nblk == 1) { /* outside a parallel region, so that the GEMMs may thread */
        shifted_block(acc, wk, xs, R, Cn * S, S, 0, (int)g->nq, d, g);
        return;
    }
#pragma omp parallel for schedule(static) if (omp_get_max_threads() > 1)
    for (int bi = 0; bi < nblk; bi++)
        shifted_block(acc, wk, xs, R, Cn * S, S, (size_t)bi * bc, (int)NN_MIN(bc, g->nq - (size_t)bi * bc), d, g);
}

/* images[j][r] (+)= acc[r][j*Sp + y*Wp + x] (+ bias[r]) */
static void unpad_images(float *img, const float *acc, const float *bias, int add, int R, const conv_dims *d, const same_geo *g) {
    int H = d->H, W = d->W;
#pragma omp parallel for collapse(2) schedule(static) if ((size_t)g->nb * R * H * W > 4 * NN_GRAIN)
    for (int j = 0; j < g->nb; j++)
        for (int r = 0; r < R; r++) {
            float *dst = img + ((size_t)j * R + r) * H * W;
            const float *src = acc + (size_t)r * g->ld + (size_t)j * g->Sp;
            for (int y = 0; y < H; y++) {
                if (add) row_add_isa(dst + (size_t)y * W, src + (size_t)y * g->Wp, (size_t)W);
                else row_copy_bias_isa(dst + (size_t)y * W, src + (size_t)y * g->Wp, bias ? bias[r] : 0.0f, (size_t)W);
            }
        }
}

static void same_forward(float *out, const float *in, const float *w, int ldw, const float *b, const conv_dims *d, float *scratch) {
    int k = d->k, kk = k * k, group = same_group(d), S = same_shifts(d->C, k), nj = k / S;
    same_geo g0 = same_geometry(d, group);
    same_ws ws = same_layout(d, &g0);
    float *xs = scratch + ws.xs, *acc = scratch + ws.acc, *wk = scratch + ws.wk;
    /* wk[ky][j][o][c*S + s] = w[o][c][ky][j*S + s] */
#pragma omp parallel for schedule(static) if ((size_t)d->O * d->C * kk > NN_GRAIN)
    for (int o = 0; o < d->O; o++)
        for (int ky = 0; ky < k; ky++)
            for (int c = 0; c < d->C; c++)
                for (int kx = 0; kx < k; kx++)
                    wk[(((size_t)ky * nj + kx / S) * d->O + o) * d->C * S + (size_t)c * S + kx % S] = w[(size_t)o * ldw + (size_t)c * kk + ky * k + kx];
    for (int n0 = 0; n0 < d->B; n0 += group) {
        same_geo g = same_geometry(d, NN_MIN(group, d->B - n0));
        shifted_copies(xs, in + (size_t)n0 * d->C * d->H * d->W, g.nb, d->C, S, d, &g);
        shifted_gemms(acc, wk, xs, d->O, d->C, S, d, &g);
        unpad_images(out + (size_t)n0 * d->O * d->H * d->W, acc, b, 0, d->O, d, &g);
    }
}

static void same_backward(float *din, float *dw, const float *dout, const float *in, const float *w, int ldw, const conv_dims *d, float *scratch) {
    int k = d->k, kk = k * k, group = same_group(d);
    /* shifted copies of dy for the input gradient (over O), of x for the weight gradient (over C) */
    int Sy = din ? same_shifts(d->O, k) : 1, njy = k / Sy, Sx = same_shifts(d->C, k), njx = k / Sx;
    same_geo g0 = same_geometry(d, group);
    same_ws ws = same_layout(d, &g0);
    float *xs = scratch + ws.xs, *ys = scratch + ws.ys, *acc = scratch + ws.acc, *wk = scratch + ws.wk, *dwk = scratch + ws.dwk, *dyt = scratch + ws.dyt;
    /* the input gradient is the same conv of dy with the kernel flipped and in/out
     * swapped: wk[ky][j][c][o*Sy + s] = w[o][c][k-1-ky][k-1-(j*Sy + s)] */
    if (din) {
        /* in blocks of 16 output channels: the reads of w stay within few rows */
#pragma omp parallel for schedule(static) if ((size_t)d->O * d->C * kk > NN_GRAIN)
        for (int o0 = 0; o0 < d->O; o0 += 16)
            for (int ky = 0; ky < k; ky++)
                for (int c = 0; c < d->C; c++)
                    for (int o = o0; o < NN_MIN(o0 + 16, d->O); o++)
                        for (int kx = 0; kx < k; kx++)
                            wk[(((size_t)ky * njy + kx / Sy) * d->C + c) * d->O * Sy + (size_t)o * Sy + kx % Sy] =
                                w[(size_t)o * ldw + (size_t)c * kk + (k - 1 - ky) * k + (k - 1 - kx)];
    }
    for (int n0 = 0; n0 < d->B; n0 += group) {
        same_geo g = same_geometry(d, NN_MIN(group, d->B - n0));
        shifted_copies(ys, dout + (size_t)n0 * d->O * d->H * d->W, g.nb, d->O, Sy, d, &g);
        if (dw) {
            /* dy at the output positions q is the unshifted padded dy at q + lead
             * (zero at the dropped q); dwk[ky][j][c*Sx + s][o] += xs[c*Sx + s][q + ky*Wp + j*Sx] . dy[o][q] */
            shifted_copies(xs, in + (size_t)n0 * d->C * d->H * d->W, g.nb, d->C, Sx, d, &g);
            /* dy rows are the rows o*Sy (shift 0) of ys */
            transpose_rows_par(dyt, (size_t)d->O, ys, (size_t)Sy * g.ld, g.lead, d->O, (int)g.nq);
            for (int ky = 0; ky < k; ky++)
                for (int j = 0; j < njx; j++)
                    gemm(0, 0, d->C * Sx, d->O, (int)g.nq, 1.0f, xs + (size_t)ky * g.Wp + (size_t)j * Sx, (int)g.ld, dyt, d->O, n0 ? 1.0f : 0.0f,
                         dwk + ((size_t)ky * njx + j) * d->C * Sx * d->O, d->O);
        }
        if (din) {
            shifted_gemms(acc, wk, ys, d->C, d->O, Sy, d, &g);
            unpad_images(din + (size_t)n0 * d->C * d->H * d->W, acc, NULL, 1, d->C, d, &g);
        }
    }
    /* dw[o][c][ky][kx] += dwk[ky][kx / Sx][c*Sx + kx % Sx][o] */
    if (dw)
#pragma omp parallel for schedule(static) if ((size_t)d->O * d->C * kk > NN_GRAIN)
        for (int o0 = 0; o0 < d->O; o0 += 16)
            for (int ky = 0; ky < k; ky++)
                for (int c = 0; c < d->C; c++)
                    for (int kx = 0; kx < k; kx++) {
                        const float *src = dwk + ((((size_t)ky * njx + kx / Sx) * d->C + c) * Sx + kx % Sx) * d->O;
                        for (int o = o0; o < NN_MIN(o0 + 16, d->O); o++) dw[(size_t)o * ldw + (size_t)c * kk + ky * k + kx] += src[o];
                    }
}

void conv2d_forward(float *out, const float *in, const float *w, const float *b, const conv_dims *d, float *scratch) {
    conv2d_forward_ld(out, in, w, d->C * d->k * d->k, b, d, scratch);
}

void conv2d_forward_ld(float *out, const float *in, const float *w, int ldw, const float *b, const conv_dims *d, float *scratch) {
    conv2d_forward_keep(out, in, w, ldw, b, d, scratch, NULL);
}

size_t conv2d_keep_size(const conv_dims *d) { return winograd3_applies(d) ? winograd3_keep_size(d) : 0; }

void conv2d_forward_keep(float *out, const float *in, const float *w, int ldw, const float *b, const conv_dims *d, float *scratch, float *keep) {
    int K = d->C * d->k * d->k;
    size_t P = (size_t)d->Ho * d->Wo, plane = (size_t)d->H * d->W;
    nn_forward_flops += 2.0 * d->B * d->O * (double)K * P;
    int pointwise = conv_is_pointwise(d), group = conv_group(d);
    if (winograd3_applies(d)) { winograd3_forward(out, in, w, ldw, b, d, scratch, keep); return; }
    if (!pointwise && conv_is_same(d)) { same_forward(out, in, w, ldw, b, d, scratch); return; }
    conv_ws ws = conv_ws_layout(scratch, d);
    for (int n0 = 0; n0 < d->B; n0 += group) {
        int nb = NN_MIN(group, d->B - n0);
        size_t NP = (size_t)nb * P;
        const float *img = in + (size_t)n0 * d->C * plane, *col = img;
        if (pointwise && nb > 1) gather_images(ws.col, img, nb, d->C, P), col = ws.col;
        else if (!pointwise) im2col(ws.col, NP, img, nb, d), col = ws.col;
        float *o = out + (size_t)n0 * d->O * P;
        /* o[O][NP] = w[O][K] . col[K][NP] */
        if (nb == 1) {
            gemm(0, 0, d->O, (int)P, K, 1.0f, w, ldw, col, (int)P, 0.0f, o, (int)P);
            if (b) scatter_images(o, o, b, 0, 1, d->O, P);
        } else {
            gemm(0, 0, d->O, (int)NP, K, 1.0f, w, ldw, col, (int)NP, 0.0f, ws.gath, (int)NP);
            scatter_images(o, ws.gath, b, 0, nb, d->O, P);
        }
    }
}

void conv2d_backward(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, const conv_dims *d, float *scratch) {
    conv2d_backward_ld(din, dw, db, dout, in, w, d->C * d->k * d->k, d, scratch);
}

void conv2d_backward_ld(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, int ldw, const conv_dims *d,
                        float *scratch) {
    conv2d_backward_keep(din, dw, db, dout, in, w, ldw, d, scratch, NULL);
}

void conv2d_backward_keep(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, int ldw, const conv_dims *d,
                          float *scratch, const float *kept) {
    int K = d->C * d->k * d->k;
    size_t P = (size_t)d->Ho * d->Wo, plane = (size_t)d->H * d->W;
    int pointwise = conv_is_pointwise(d), group = conv_group(d);
    conv_ws ws = conv_ws_layout(scratch, d);
    if (db)
        for (int c = 0; c < d->O; c++) {
            double s = 0;
            for (int n = 0; n < d->B; n++) s += vsum(dout + ((size_t)n * d->O + c) * P, P);
            db[c] += (float)s;
        }
    if (winograd3_applies(d)) { winograd3_backward(din, dw, dout, in, w, ldw, d, scratch, kept); return; }
    if (!pointwise && conv_is_same(d)) { same_backward(din, dw, dout, in, w, ldw, d, scratch); return; }
    for (int n0 = 0; n0 < d->B; n0 += group) {
        int nb = NN_MIN(group, d->B - n0);
        int NP = (int)(nb * P);
        const float *img = in + (size_t)n0 * d->C * plane, *g = dout + (size_t)n0 * d->O * P;
        float *di = din ? din + (size_t)n0 * d->C * plane : NULL;
        if (nb > 1) gather_images(ws.gath, g, nb, d->O, P), g = ws.gath; /* g[O][NP] */
        if (dw) {
            const float *cm = img;
            if (pointwise && nb > 1) gather_images(ws.col, img, nb, d->C, P), cm = ws.col;
            else if (!pointwise) im2col(ws.col, NP, img, nb, d), cm = ws.col;
            /* dw[O][K] += g[O][NP] . col^T, as dwt[K][O] = col[K][NP] . g^T[NP][O]:
             * oneDNN's sgemm runs the plain-layout product 1.3-2.5x faster */
            transpose_par(ws.tmp, (size_t)d->O, g, (size_t)NP, d->O, NP);
            gemm(0, 0, K, d->O, NP, 1.0f, cm, NP, ws.tmp, d->O, n0 ? 1.0f : 0.0f, ws.dwt, d->O);
        }
        if (!din) continue;
        /* the input gradient as [C][NP]: straight into din for one image, else via tmp */
        float *dst = nb == 1 ? di : ws.tmp;
        float beta = nb == 1 ? 1.0f : 0.0f;
        if (pointwise) {
            gemm(1, 0, d->C, NP, d->O, 1.0f, w, ldw, g, NP, beta, dst, NP);
        } else {
            /* aux[K][NP] = w^T . g, scattered back */
            gemm(1, 0, K, NP, d->O, 1.0f, w, ldw, g, NP, 0.0f, ws.aux, NP);
            col2im_add(di, ws.aux, NP, nb, d);
            continue;
        }
        if (nb > 1) scatter_images(di, ws.tmp, NULL, 1, nb, d->C, P);
    }
    if (dw) transpose_add_isa(dw, (size_t)ldw, ws.dwt, (size_t)d->O, K, d->O);
}
