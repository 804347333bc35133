/* 3x3 "same" convolution (stride 1, padding 1) by Winograd's minimal
 * filtering F(4x4, 3x3) (Lavin & Gray, "Fast Algorithms for Convolutional
 * Neural Networks", 2016), forward and both backward products (declared in
 * nn/ops.h, chosen by conv.c).
 *
 * Each image is cut into 4x4 output tiles; tile (ty, tx) reads the 6x6
 * input patch at rows 4ty-1.., columns 4tx-1.. (zero outside the image).
 * With the transforms V = B^T d B (input), U = G g G^T (kernel) and
 * Y = A^T M A (output), the conv is, per tile, Y = A^T (U .* V) A, and over
 * channels and tiles 36 GEMMs M[xi] = U[xi] . V[xi] (O x C by C x tiles):
 * 36 multiplies per 16 outputs instead of 144, a quarter of the direct
 * conv's GEMM work, for three passes over memory (the transforms).
 *
 * The backward products are the exact adjoints of that forward, so the
 * gradients are those of the function computed:
 *   dM = A dY A^T,  dU[xi] = dM[xi] . V[xi]^T,  dg = G^T dU G,
 *   dV[xi] = U[xi]^T . dM[xi],  dd += B dV B^T (overlapping patches summed).
 *
 * Every transform works on up to 64 tiles of one plane at a time, lanes
 * over the tiles, so the compiler vectorises the arithmetic; the gathers of
 * the patches and the scatters of the outputs are scalar. A plane (image,
 * channel) is one thread's work, so the scatter of the input gradient never
 * races and its sums run in one order. The 36 GEMMs go over the threads,
 * each single
 * threaded, so the result does not depend on the thread count. */
#include "nn/ops.h"

#include "nn/gemm.h"
#include "nn/vmath.h"

#include <omp.h>
#include <string.h>

#define WG_M 4     /* outputs per tile side */
#define WG_A 6     /* input patch side: WG_M + 3 - 1 */
#define WG_XI 36   /* WG_A * WG_A transformed positions */

int nn_conv_winograd = 1;

/* Below this many input or output channels the GEMMs are too short (K or M)
 * to pay for the transforms (measured on 32x32 images, forward + backward
 * against the direct path: 32 channels 0.9x, 48 about 1x, 64 1.7x). */
#define WG_MIN_CHANNELS 48

int winograd3_applies(const conv_dims *d) {
    return nn_conv_winograd && d->k == 3 && d->stride == 1 && d->pad == 1 && d->Ho == d->H && d->Wo == d->W && d->C >= WG_MIN_CHANNELS &&
           d->O >= WG_MIN_CHANNELS;
}

/* the lanes of a loop are independent: its stores never overlap its loads
 * (clang has no GCC ivdep; its loop hint says the same) */
#ifdef __clang__
#define LANES _Pragma("clang loop vectorize(assume_safety)")
#else
#define LANES _Pragma("GCC ivdep")
#endif

/* ---- the one-dimensional transforms over n lanes (a row of tiles); each
 * vector's elements are `s` floats apart, a lane's values consecutive */

/* o = B^T v (6 -> 6) */
ISA_INLINE void bt6(float *restrict o, size_t os, const float *restrict v, size_t vs, int n) {
    LANES
    for (int l = 0; l < n; l++) {
        float v0 = v[l], v1 = v[vs + l], v2 = v[2 * vs + l], v3 = v[3 * vs + l], v4 = v[4 * vs + l], v5 = v[5 * vs + l];
        o[l] = 4.0f * v0 - 5.0f * v2 + v4;
        o[os + l] = -4.0f * (v1 + v2) + (v3 + v4);
        o[2 * os + l] = 4.0f * (v1 - v2) + (v4 - v3);
        o[3 * os + l] = 2.0f * (v3 - v1) + (v4 - v2);
        o[4 * os + l] = 2.0f * (v1 - v3) + (v4 - v2);
        o[5 * os + l] = 4.0f * v1 - 5.0f * v3 + v5;
    }
}

/* o = B u (6 -> 6), the adjoint of bt6 */
ISA_INLINE void b6(float *restrict o, size_t os, const float *restrict u, size_t us, int n) {
    LANES
    for (int l = 0; l < n; l++) {
        float u0 = u[l], u1 = u[us + l], u2 = u[2 * us + l], u3 = u[3 * us + l], u4 = u[4 * us + l], u5 = u[5 * us + l];
        o[l] = 4.0f * u0;
        o[os + l] = 4.0f * (u2 - u1) + 2.0f * (u4 - u3) + 4.0f * u5;
        o[2 * os + l] = -5.0f * u0 - 4.0f * (u1 + u2) - (u3 + u4);
        o[3 * os + l] = (u1 - u2) + 2.0f * (u3 - u4) - 5.0f * u5;
        o[4 * os + l] = u0 + (u1 + u2) + (u3 + u4);
        o[5 * os + l] = u5;
    }
}

/* o = A^T m (6 -> 4) */
ISA_INLINE void at6(float *restrict o, size_t os, const float *restrict m, size_t ms, int n) {
    LANES
    for (int l = 0; l < n; l++) {
        float m0 = m[l], m1 = m[ms + l], m2 = m[2 * ms + l], m3 = m[3 * ms + l], m4 = m[4 * ms + l], m5 = m[5 * ms + l];
        float p12 = m1 + m2, d12 = m1 - m2, p34 = m3 + m4, d34 = m3 - m4;
        o[l] = m0 + p12 + p34;
        o[os + l] = d12 + 2.0f * d34;
        o[2 * os + l] = p12 + 4.0f * p34;
        o[3 * os + l] = d12 + 8.0f * d34 + m5;
    }
}

/* o = A y (4 -> 6), the adjoint of at6 */
ISA_INLINE void a4(float *restrict o, size_t os, const float *restrict y, size_t ys, int n) {
    LANES
    for (int l = 0; l < n; l++) {
        float y0 = y[l], y1 = y[ys + l], y2 = y[2 * ys + l], y3 = y[3 * ys + l];
        float e = y0 + y2, od = y1 + y3, e4 = y0 + 4.0f * y2, o8 = 2.0f * y1 + 8.0f * y3;
        o[l] = y0;
        o[os + l] = e + od;
        o[2 * os + l] = e - od;
        o[3 * os + l] = e4 + o8;
        o[4 * os + l] = e4 - o8;
        o[5 * os + l] = y3;
    }
}

/* ---- tiles */

typedef struct {
    int tw, T;     /* tile columns and tiles per image */
    int nb;        /* images in the group */
    size_t ldn;    /* row length of V and M: nb * T rounded up to 16 */
} wg_geo;

static wg_geo wg_geometry(const conv_dims *d, int nb) {
    wg_geo g;
    g.tw = (d->W + WG_M - 1) / WG_M, g.T = (d->H + WG_M - 1) / WG_M * g.tw, g.nb = nb;
    g.ldn = ((size_t)nb * g.T + 15) / 16 * 16;
    return g;
}

/* The workspace, as offsets in floats: U and dU [36][O][C], V [36][C][ldn], M [36][O][ldn]. */
typedef struct {
    size_t U, dU, V, M, size;
} wg_ws;

static wg_ws wg_layout(const conv_dims *d, const wg_geo *g) {
    wg_ws w;
    size_t oc = (size_t)WG_XI * d->O * d->C;
    w.U = 0, w.dU = oc, w.V = 2 * oc, w.M = w.V + (size_t)WG_XI * d->C * g->ldn;
    w.size = w.M + (size_t)WG_XI * d->O * g->ldn;
    return w;
}

/* Images per group: V and M under about 2^23 floats (32 MB) together. */
#define WG_COLS_MAX ((size_t)1 << 23)
static int wg_group(const conv_dims *d) {
    wg_geo g1 = wg_geometry(d, 1);
    size_t per = (size_t)WG_XI * (d->C + d->O) * g1.T, nb = WG_COLS_MAX / (per ? per : 1);
    if (nn_conv_group_cap > 0 && nb > (size_t)nn_conv_group_cap) nb = (size_t)nn_conv_group_cap;
    return nb < 1 ? 1 : nb > (size_t)d->B ? d->B : (int)nb;
}

size_t winograd3_scratch_size(const conv_dims *d) {
    wg_geo g = wg_geometry(d, wg_group(d));
    return wg_layout(d, &g).size;
}

/* What a forward keeps for its backward: U [36][O][C], then each group's V
 * [36][C][ldn], a full group's size apart. */
static size_t wg_v_stride(const conv_dims *d, const wg_geo *g0) { return (size_t)WG_XI * d->C * g0->ldn; }

size_t winograd3_keep_size(const conv_dims *d) {
    int group = wg_group(d);
    wg_geo g0 = wg_geometry(d, group);
    size_t groups = ((size_t)d->B + group - 1) / group;
    return (size_t)WG_XI * d->O * d->C + groups * wg_v_stride(d, &g0);
}

/* A plane's tiles go in chunks of up to WG_CHUNK, lanes over consecutive
 * tiles (across tile rows): the gathers and scatters of the patches are
 * scalar, the arithmetic between them runs over full vectors. */
#define WG_CHUNK 64

/* p[6r + s][l] = the patch value (r, s) of tile t0 + l: row 4ty - 1 + r, column 4tx - 1 + s, zero outside */
ISA_INLINE void gather_patches(float p[WG_XI][WG_CHUNK], const float *plane, int H, int W, int t0, int n, int tw) {
    for (int l = 0, ty = t0 / tw, tx = t0 % tw; l < n; l++, tx = tx + 1 < tw ? tx + 1 : (ty++, 0)) {
        int y0 = WG_M * ty - 1, x0 = WG_M * tx - 1;
        if (y0 >= 0 && y0 + WG_A <= H && x0 >= 0 && x0 + WG_A <= W) { /* inside: no checks */
            const float *at = plane + (size_t)y0 * W + x0;
            for (int r = 0; r < WG_A; r++)
                for (int s = 0; s < WG_A; s++) p[r * WG_A + s][l] = at[(size_t)r * W + s];
            continue;
        }
        for (int r = 0; r < WG_A; r++)
            for (int s = 0; s < WG_A; s++) {
                int iy = y0 + r, ix = x0 + s;
                p[r * WG_A + s][l] = iy >= 0 && iy < H && ix >= 0 && ix < W ? plane[(size_t)iy * W + ix] : 0.0f;
            }
    }
}

/* V[xi][l] (xi floats apart: xs) = B^T d B for the tiles t0.. of one plane */
ISA_INLINE void input_tiles_body(float *V, size_t xs, const float *plane, int H, int W, int t0, int n, int tw) {
    float p[WG_XI][WG_CHUNK], t[WG_XI][WG_CHUNK];
    gather_patches(p, plane, H, W, t0, n, tw);
    for (int r = 0; r < WG_A; r++) bt6(t[r * WG_A], WG_CHUNK, p[r * WG_A], WG_CHUNK, n); /* t[r][b] = (d B)[r][b] */
    for (int b = 0; b < WG_A; b++) bt6(V + b * xs, WG_A * xs, t[b], WG_A * WG_CHUNK, n); /* V[a][b] = (B^T t)[a][b] */
}
ISA_VARIANTS(input_tiles, (float *V, size_t xs, const float *plane, int H, int W, int t0, int n, int tw), (V, xs, plane, H, W, t0, n, tw))

/* plane = A^T M A + bias for the tiles t0.. */
ISA_INLINE void output_tiles_body(float *plane, const float *M, size_t xs, float bias, int H, int W, int t0, int n, int tw) {
    float t[WG_M * WG_A][WG_CHUNK], y[WG_M * WG_M][WG_CHUNK];
    for (int b = 0; b < WG_A; b++) at6(t[b], WG_A * WG_CHUNK, M + b * xs, WG_A * xs, n);  /* t[x][b] = (A^T M)[x][b] */
    for (int x = 0; x < WG_M; x++) at6(y[x * WG_M], WG_CHUNK, t[x * WG_A], WG_CHUNK, n); /* y[x][s] = (t A)[x][s] */
    for (int l = 0; l < n; l++) {
        int ty = (t0 + l) / tw, tx = (t0 + l) % tw;
        for (int x = 0; x < WG_M && WG_M * ty + x < H; x++) {
            float *row = plane + (size_t)(WG_M * ty + x) * W + WG_M * tx;
            for (int s = 0; s < WG_M && WG_M * tx + s < W; s++) row[s] = y[x * WG_M + s][l] + bias;
        }
    }
}
ISA_VARIANTS(output_tiles, (float *plane, const float *M, size_t xs, float bias, int H, int W, int t0, int n, int tw), (plane, M, xs, bias, H, W, t0, n, tw))

/* dM[xi][l] = (A dY A^T)[xi] for the tiles t0.. of an output-gradient plane */
ISA_INLINE void output_grad_tiles_body(float *dM, size_t xs, const float *plane, int H, int W, int t0, int n, int tw) {
    float y[WG_M * WG_M][WG_CHUNK], t[WG_M * WG_A][WG_CHUNK];
    for (int l = 0; l < n; l++) {
        int ty = (t0 + l) / tw, tx = (t0 + l) % tw;
        for (int x = 0; x < WG_M; x++) {
            int iy = WG_M * ty + x;
            for (int s = 0; s < WG_M; s++) y[x * WG_M + s][l] = iy < H && WG_M * tx + s < W ? plane[(size_t)iy * W + WG_M * tx + s] : 0.0f;
        }
    }
    for (int x = 0; x < WG_M; x++) a4(t[x * WG_A], WG_CHUNK, y[x * WG_M], WG_CHUNK, n); /* t[x][b] = (dY A^T)[x][b] */
    for (int b = 0; b < WG_A; b++) a4(dM + b * xs, WG_A * xs, t[b], WG_A * WG_CHUNK, n); /* dM[a][b] = (A t)[a][b] */
}
ISA_VARIANTS(output_grad_tiles, (float *dM, size_t xs, const float *plane, int H, int W, int t0, int n, int tw), (dM, xs, plane, H, W, t0, n, tw))

/* plane += B dV B^T for the tiles t0.., patch by patch in tile order */
ISA_INLINE void input_grad_tiles_body(float *plane, const float *dV, size_t xs, int H, int W, int t0, int n, int tw) {
    float t[WG_XI][WG_CHUNK], p[WG_XI][WG_CHUNK];
    for (int b = 0; b < WG_A; b++) b6(t[b], WG_A * WG_CHUNK, dV + b * xs, WG_A * xs, n);              /* t[r][b] = (B dV)[r][b] */
    for (int r = 0; r < WG_A; r++) b6(p[r * WG_A], WG_CHUNK, t[r * WG_A], WG_CHUNK, n); /* p[r][s] = (t B^T)[r][s] */
    for (int l = 0; l < n; l++) {
        int ty = (t0 + l) / tw, tx = (t0 + l) % tw, y0 = WG_M * ty - 1, x0 = WG_M * tx - 1;
        for (int r = 0; r < WG_A; r++) {
            int iy = y0 + r;
            if (iy < 0 || iy >= H) continue;
            float *row = plane + (size_t)iy * W + x0;
            for (int s = 0; s < WG_A; s++)
                if (x0 + s >= 0 && x0 + s < W) row[s] += p[r * WG_A + s][l];
        }
    }
}
ISA_VARIANTS(input_grad_tiles, (float *plane, const float *dV, size_t xs, int H, int W, int t0, int n, int tw), (plane, dV, xs, H, W, t0, n, tw))

/* ---- the passes over a group of images: one plane (image, channel) per
 * thread at a time, its tiles in order */

/* Planes into tiles, tiles[xi][ch][j*T + t] for the planes[j][channels][H][W]
 * of the group: V = B^T d B of the input (grad 0) or dM = A dY A^T of the
 * output gradient (grad 1) */
static void planes_to_tiles(int grad, float *tiles, const float *planes, int channels, const conv_dims *d, const wg_geo *g) {
    size_t xs = (size_t)channels * g->ldn, plane = (size_t)d->H * d->W;
#pragma omp parallel for collapse(2) schedule(static) if ((size_t)g->nb * channels * plane > 2 * NN_GRAIN)
    for (int j = 0; j < g->nb; j++)
        for (int ch = 0; ch < channels; ch++)
            for (int t0 = 0; t0 < g->T; t0 += WG_CHUNK) {
                float *at = tiles + (size_t)ch * g->ldn + (size_t)j * g->T + t0;
                const float *pl = planes + ((size_t)j * channels + ch) * plane;
                int n = NN_MIN(WG_CHUNK, g->T - t0);
                if (grad) output_grad_tiles_isa(at, xs, pl, d->H, d->W, t0, n, g->tw);
                else input_tiles_isa(at, xs, pl, d->H, d->W, t0, n, g->tw);
            }
}

/* Tiles into planes: the output A^T M A + bias (grad 0, bias may be NULL)
 * or the input gradient, planes += B dV B^T (grad 1) */
static void tiles_to_planes(int grad, float *planes, const float *tiles, const float *bias, int channels, const conv_dims *d, const wg_geo *g) {
    size_t xs = (size_t)channels * g->ldn, plane = (size_t)d->H * d->W;
#pragma omp parallel for collapse(2) schedule(static) if ((size_t)g->nb * channels * plane > 2 * NN_GRAIN)
    for (int j = 0; j < g->nb; j++)
        for (int ch = 0; ch < channels; ch++)
            for (int t0 = 0; t0 < g->T; t0 += WG_CHUNK) {
                const float *at = tiles + (size_t)ch * g->ldn + (size_t)j * g->T + t0;
                float *pl = planes + ((size_t)j * channels + ch) * plane;
                int n = NN_MIN(WG_CHUNK, g->T - t0);
                if (grad) input_grad_tiles_isa(pl, at, xs, d->H, d->W, t0, n, g->tw);
                else output_tiles_isa(pl, at, xs, bias ? bias[ch] : 0.0f, d->H, d->W, t0, n, g->tw);
            }
}

/* G's fractions, rounded once */
#define SIXTH (1.0f / 6.0f)
#define TWELFTH (1.0f / 12.0f)
#define TWENTYFOURTH (1.0f / 24.0f)

/* U[xi][o][c0 + l] = (G g G^T)[xi] for the kernels g = w[o][c0 + l] of one
 * output channel (lanes over input channels; xs = O*C, the kernels 9 floats apart) */
ISA_INLINE void kernel_tiles_body(float *U, size_t xs, const float *w, int n) {
    float g[9][WG_CHUNK], t[WG_A * 3][WG_CHUNK];
    for (int l = 0; l < n; l++)
        for (int k = 0; k < 9; k++) g[k][l] = w[(size_t)l * 9 + k];
    for (int s = 0; s < 3; s++) { /* t[a][s] = (G g)[a][s]: down each of the kernel's columns */
        LANES
        for (int l = 0; l < n; l++) {
            float g0 = g[s][l], g1 = g[3 + s][l], g2 = g[6 + s][l];
            t[s][l] = 0.25f * g0, t[3 + s][l] = -SIXTH * (g0 + g1 + g2), t[6 + s][l] = -SIXTH * (g0 - g1 + g2);
            t[9 + s][l] = TWENTYFOURTH * g0 + TWELFTH * g1 + SIXTH * g2, t[12 + s][l] = TWENTYFOURTH * g0 - TWELFTH * g1 + SIXTH * g2, t[15 + s][l] = g2;
        }
    }
    for (int a = 0; a < WG_A; a++) { /* U[a][b] = (t G^T)[a][b]: along each row */
        float *u = U + (size_t)a * WG_A * xs;
        LANES
        for (int l = 0; l < n; l++) {
            float g0 = t[3 * a][l], g1 = t[3 * a + 1][l], g2 = t[3 * a + 2][l];
            u[l] = 0.25f * g0, u[xs + l] = -SIXTH * (g0 + g1 + g2), u[2 * xs + l] = -SIXTH * (g0 - g1 + g2);
            u[3 * xs + l] = TWENTYFOURTH * g0 + TWELFTH * g1 + SIXTH * g2, u[4 * xs + l] = TWENTYFOURTH * g0 - TWELFTH * g1 + SIXTH * g2, u[5 * xs + l] = g2;
        }
    }
}
ISA_VARIANTS(kernel_tiles, (float *U, size_t xs, const float *w, int n), (U, xs, w, n))

/* dw[o][c0 + l] += G^T dU[.][o][c0 + l] G, the adjoint of kernel_tiles */
ISA_INLINE void kernel_grad_tiles_body(float *dw, const float *dU, size_t xs, int n) {
    float t[WG_A * 3][WG_CHUNK], g[9][WG_CHUNK];
    for (int a = 0; a < WG_A; a++) { /* t[a][s] = (dU G)[a][s]: along each row, six -> three */
        const float *u = dU + (size_t)a * WG_A * xs;
        LANES
        for (int l = 0; l < n; l++) {
            float u0 = u[l], u1 = u[xs + l], u2 = u[2 * xs + l], u3 = u[3 * xs + l], u4 = u[4 * xs + l], u5 = u[5 * xs + l];
            t[3 * a][l] = 0.25f * u0 - SIXTH * (u1 + u2) + TWENTYFOURTH * (u3 + u4);
            t[3 * a + 1][l] = SIXTH * (u2 - u1) + TWELFTH * (u3 - u4);
            t[3 * a + 2][l] = SIXTH * (u3 + u4 - u1 - u2) + u5;
        }
    }
    for (int s = 0; s < 3; s++) { /* g = G^T t: down each column */
        LANES
        for (int l = 0; l < n; l++) {
            float u0 = t[s][l], u1 = t[3 + s][l], u2 = t[6 + s][l], u3 = t[9 + s][l], u4 = t[12 + s][l], u5 = t[15 + s][l];
            g[s][l] = 0.25f * u0 - SIXTH * (u1 + u2) + TWENTYFOURTH * (u3 + u4);
            g[3 + s][l] = SIXTH * (u2 - u1) + TWELFTH * (u3 - u4);
            g[6 + s][l] = SIXTH * (u3 + u4 - u1 - u2) + u5;
        }
    }
    for (int l = 0; l < n; l++)
        for (int k = 0; k < 9; k++) dw[(size_t)l * 9 + k] += g[k][l];
}
ISA_VARIANTS(kernel_grad_tiles, (float *dw, const float *dU, size_t xs, int n), (dw, dU, xs, n))

/* U[xi][o][c] = (G g G^T)[xi] for every kernel g = w[o][c] (rows ldw apart) */
static void kernel_transform(float *U, const float *w, int ldw, const conv_dims *d) {
    size_t oc = (size_t)d->O * d->C;
#pragma omp parallel for schedule(static) if (oc * WG_XI > NN_GRAIN)
    for (int o = 0; o < d->O; o++)
        for (int c0 = 0; c0 < d->C; c0 += WG_CHUNK)
            kernel_tiles_isa(U + (size_t)o * d->C + c0, oc, w + (size_t)o * ldw + (size_t)c0 * 9, NN_MIN(WG_CHUNK, d->C - c0));
}

/* dw[o][c] += G^T dU[.][o][c] G */
static void kernel_grad_transform(float *dw, int ldw, const float *dU, const conv_dims *d) {
    size_t oc = (size_t)d->O * d->C;
#pragma omp parallel for schedule(static) if (oc * WG_XI > NN_GRAIN)
    for (int o = 0; o < d->O; o++)
        for (int c0 = 0; c0 < d->C; c0 += WG_CHUNK)
            kernel_grad_tiles_isa(dw + (size_t)o * ldw + (size_t)c0 * 9, dU + (size_t)o * d->C + c0, oc, NN_MIN(WG_CHUNK, d->C - c0));
}

/* the 36 GEMMs, over the threads; each is single-threaded inside the
 * parallel region, so its bits do not depend on the thread count */
typedef enum { WG_FORWARD, WG_WEIGHT_GRAD, WG_INPUT_GRAD } wg_product;

static void products(wg_product what, float *U, float *dU, float *V, float *M, int first, const conv_dims *d, const wg_geo *g) {
    size_t oc = (size_t)d->O * d->C, vs = (size_t)d->C * g->ldn, ms = (size_t)d->O * g->ldn;
    int NT = g->nb * g->T, ld = (int)g->ldn;
#pragma omp parallel for schedule(static) if (omp_get_max_threads() > 1)
    for (int xi = 0; xi < WG_XI; xi++) {
        float *u = U + xi * oc, *du = dU + xi * oc, *v = V + xi * vs, *m = M + xi * ms;
        if (what == WG_FORWARD) /* M = U . V: [O][C] . [C][NT] */
            gemm(0, 0, d->O, NT, d->C, 1.0f, u, d->C, v, ld, 0.0f, m, ld);
        else if (what == WG_WEIGHT_GRAD) /* dU (+)= dM . V^T: [O][NT] . [NT][C] */
            gemm(0, 1, d->O, d->C, NT, 1.0f, m, ld, v, ld, first ? 0.0f : 1.0f, du, d->C);
        else /* dV = U^T . dM: [C][O] . [O][NT], into V */
            gemm(1, 0, d->C, NT, d->O, 1.0f, u, d->C, m, ld, 0.0f, v, ld);
    }
}

void winograd3_forward(float *out, const float *in, const float *w, int ldw, const float *b, const conv_dims *d, float *scratch, float *keep) {
    int group = wg_group(d);
    wg_geo g0 = wg_geometry(d, group);
    wg_ws ws = wg_layout(d, &g0);
    float *U = keep ? keep : scratch + ws.U, *M = scratch + ws.M;
    size_t plane = (size_t)d->H * d->W, vstride = wg_v_stride(d, &g0);
    kernel_transform(U, w, ldw, d);
    for (int n0 = 0; n0 < d->B; n0 += group) {
        wg_geo g = wg_geometry(d, NN_MIN(group, d->B - n0));
        float *V = keep ? keep + (size_t)WG_XI * d->O * d->C + (size_t)(n0 / group) * vstride : scratch + ws.V;
        planes_to_tiles(0, V, in + (size_t)n0 * d->C * plane, d->C, d, &g);
        products(WG_FORWARD, U, NULL, V, M, 0, d, &g);
        tiles_to_planes(0, out + (size_t)n0 * d->O * plane, M, b, d->O, d, &g);
    }
}

void winograd3_backward(float *din, float *dw, const float *dout, const float *in, const float *w, int ldw, const conv_dims *d, float *scratch,
                        const float *kept) {
    int group = wg_group(d);
    wg_geo g0 = wg_geometry(d, group);
    wg_ws ws = wg_layout(d, &g0);
    float *U = scratch + ws.U, *dU = scratch + ws.dU, *V = scratch + ws.V, *M = scratch + ws.M;
    size_t plane = (size_t)d->H * d->W, vstride = wg_v_stride(d, &g0);
    /* the forward's transforms where it kept them, the same bits as computing them again */
    if (kept) U = (float *)kept;
    else if (din) kernel_transform(U, w, ldw, d);
    for (int n0 = 0; n0 < d->B; n0 += group) {
        wg_geo g = wg_geometry(d, NN_MIN(group, d->B - n0));
        planes_to_tiles(1, M, dout + (size_t)n0 * d->O * plane, d->O, d, &g);
        if (dw) {
            float *Vk = V;
            if (kept) Vk = (float *)kept + (size_t)WG_XI * d->O * d->C + (size_t)(n0 / group) * vstride;
            else planes_to_tiles(0, V, in + (size_t)n0 * d->C * plane, d->C, d, &g);
            products(WG_WEIGHT_GRAD, U, dU, Vk, M, n0 == 0, d, &g);
        }
        if (din) {
            products(WG_INPUT_GRAD, U, dU, V, M, 0, d, &g);
            tiles_to_planes(1, din + (size_t)n0 * d->C * plane, V, NULL, d->C, d, &g);
        }
    }
    if (dw) kernel_grad_transform(dw, ldw, dU, d);
}
