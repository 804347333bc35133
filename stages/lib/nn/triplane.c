#include "nn/triplane.h"

#include <math.h>
#include <string.h>

#include "nn/vmath.h"

/* plane k's two coordinates of p: xy -> (x, y), xz -> (x, z), yz -> (y, z) */
static const int PLANE_AXES[3][2] = {{0, 1}, {0, 2}, {1, 2}};

typedef struct {
    int r0, c0;          /* top-left tap */
    float wr, wc;        /* weights of the second row and column */
} tap;

static tap tap_of(float u, float v, int R) {
    float s = (float)(R - 1) / (2 * TRIPLANE_HALF);
    float fr = (u + TRIPLANE_HALF) * s, fc = (v + TRIPLANE_HALF) * s;
    tap t;
    t.r0 = (int)floorf(fr);
    t.c0 = (int)floorf(fc);
    t.wr = fr - (float)t.r0;
    t.wc = fc - (float)t.c0;
    return t;
}

static int inside(int r, int c, int R) { return r >= 0 && r < R && c >= 0 && c < R; }

/* Points over the threads from this many: a point's feature is one
 * thread's, so the bits do not depend on the split. Serial, this was a
 * twentieth of a fitting step at two threads, the second thread waiting. */
#define SAMPLE_PAR_POINTS 1024

void triplane_sample_forward(float *feat, const float *planes, int C, int R, const float *p, size_t N) {
    size_t RR = (size_t)R * R;
    memset(feat, 0, N * (size_t)C * sizeof *feat);
#pragma omp parallel for schedule(static) if (N >= SAMPLE_PAR_POINTS)
    for (size_t n = 0; n < N; n++) {
        float *f = feat + n * C;
        for (int k = 0; k < 3; k++) {
            tap t = tap_of(p[3 * n + PLANE_AXES[k][0]], p[3 * n + PLANE_AXES[k][1]], R);
            const float *pl = planes + (size_t)k * C * RR;
            float w[4] = {(1 - t.wr) * (1 - t.wc), (1 - t.wr) * t.wc, t.wr * (1 - t.wc), t.wr * t.wc};
            for (int q = 0; q < 4; q++) {
                int r = t.r0 + q / 2, c = t.c0 + q % 2;
                if (!inside(r, c, R)) continue;
                const float *src = pl + (size_t)r * R + c;
                for (int ch = 0; ch < C; ch++) f[ch] += w[q] * src[ch * RR];
            }
        }
    }
}

void triplane_sample_backward(float *dplanes, const float *dfeat, int C, int R, const float *p, size_t N) {
    size_t RR = (size_t)R * R;
    for (size_t n = 0; n < N; n++) {
        const float *g = dfeat + n * C;
        for (int k = 0; k < 3; k++) {
            tap t = tap_of(p[3 * n + PLANE_AXES[k][0]], p[3 * n + PLANE_AXES[k][1]], R);
            float *pl = dplanes + (size_t)k * C * RR;
            float w[4] = {(1 - t.wr) * (1 - t.wc), (1 - t.wr) * t.wc, t.wr * (1 - t.wc), t.wr * t.wc};
            for (int q = 0; q < 4; q++) {
                int r = t.r0 + q / 2, c = t.c0 + q % 2;
                if (!inside(r, c, R)) continue;
                float *dst = pl + (size_t)r * R + c;
                for (int ch = 0; ch < C; ch++) dst[ch * RR] += w[q] * g[ch];
            }
        }
    }
}

/* ------------------------------------------------------------ cross-plane */

/* For plane P and another plane Q (both in {xy, xz, yz}): which axis of Q
 * (0 rows, 1 columns) is averaged away, and whether the resulting vector
 * runs along P's rows (1) or columns (0). */
static void cross_axes(int P, int Q, int *q_reduce, int *along_rows) {
    for (int a = 0; a < 2; a++)
        for (int b = 0; b < 2; b++)
            if (PLANE_AXES[P][a] == PLANE_AXES[Q][b]) *along_rows = a == 0, *q_reduce = b == 0;
}

/* the plane in slot 0 or 1 of plane P: the other two, in plane order */
static int other_plane(int P, int slot) { return slot == 0 ? (P == 0 ? 1 : 0) : (P == 2 ? 1 : 2); }

/* m[i] = mean over j of a[i][j] (by_row) or of a[j][i], for an R x R plane;
 * each sum in double over j in order, the column sums a row at a time (the
 * same additions in the same order as one column at a time, read contiguously) */
static void axis_mean(float *m, const float *a, int R, int by_row) {
    if (by_row) {
        /* eight rows at once: eight independent chains of additions instead of one */
        int i = 0;
        for (; i + 8 <= R; i += 8) {
            double s[8] = {0};
            for (int j = 0; j < R; j++)
                for (int u = 0; u < 8; u++) s[u] += a[(size_t)(i + u) * R + j];
            for (int u = 0; u < 8; u++) m[i + u] = (float)(s[u] / R);
        }
        for (; i < R; i++) {
            double s = 0;
            for (int j = 0; j < R; j++) s += a[(size_t)i * R + j];
            m[i] = (float)(s / R);
        }
        return;
    }
    double s[R];
    for (int i = 0; i < R; i++) s[i] = 0;
    for (int j = 0; j < R; j++) {
        const float *row = a + (size_t)j * R;
        for (int i = 0; i < R; i++) s[i] += row[i];
    }
    for (int i = 0; i < R; i++) m[i] = (float)(s[i] / R);
}

/* a[i][j] = v[i] (by_row) or v[j]; with add, += instead */
static void axis_spread(float *a, const float *v, int R, int by_row, int add) {
    for (int i = 0; i < R; i++)
        for (int j = 0; j < R; j++) {
            float x = by_row ? v[i] : v[j];
            a[(size_t)i * R + j] = add ? a[(size_t)i * R + j] + x : x;
        }
}

void crossplane_forward(float *out, const float *in, int B, int C, int R) {
    size_t RR = (size_t)R * R, plane = (size_t)C * RR;
    float m[R];
    for (int b = 0; b < B; b++)
        for (int P = 0; P < 3; P++) {
            float *o = out + ((size_t)b * 3 + P) * 3 * plane;
            memcpy(o, in + ((size_t)b * 3 + P) * plane, plane * sizeof *o);
            for (int slot = 0; slot < 2; slot++) {
                int Q = other_plane(P, slot), red, rows;
                cross_axes(P, Q, &red, &rows);
                const float *q = in + ((size_t)b * 3 + Q) * plane;
                float *dst = o + (size_t)(slot + 1) * plane;
                for (int c = 0; c < C; c++) {
                    axis_mean(m, q + (size_t)c * RR, R, red);
                    axis_spread(dst + (size_t)c * RR, m, R, rows, 0);
                }
            }
        }
}

void crossplane_backward(float *din, const float *dout, int B, int C, int R) {
    size_t RR = (size_t)R * R, plane = (size_t)C * RR;
    float m[R];
    for (int b = 0; b < B; b++)
        for (int P = 0; P < 3; P++) {
            const float *g = dout + ((size_t)b * 3 + P) * 3 * plane;
            float *dp = din + ((size_t)b * 3 + P) * plane;
            for (size_t i = 0; i < plane; i++) dp[i] += g[i];
            for (int slot = 0; slot < 2; slot++) {
                int Q = other_plane(P, slot), red, rows;
                cross_axes(P, Q, &red, &rows);
                float *dq = din + ((size_t)b * 3 + Q) * plane;
                const float *gs = g + (size_t)(slot + 1) * plane;
                for (int c = 0; c < C; c++) {
                    axis_mean(m, gs + (size_t)c * RR, R, rows);
                    axis_spread(dq + (size_t)c * RR, m, R, red, 1);
                }
            }
        }
}

int crossplane_along_rows(int P, int slot) {
    int red, rows;
    cross_axes(P, other_plane(P, slot), &red, &rows);
    return rows;
}

/* Threaded over (shape, plane, channel): each mean vector is one thread's */
void crossplane_means(float *m, const float *in, int B, int C, int R) {
    size_t RR = (size_t)R * R, plane = (size_t)C * RR;
#pragma omp parallel for collapse(3) schedule(static) if ((size_t)B * 3 * plane > 2 * NN_GRAIN)
    for (int b = 0; b < B; b++)
        for (int P = 0; P < 3; P++)
            for (int c = 0; c < C; c++)
                for (int slot = 0; slot < 2; slot++) {
                    int Q = other_plane(P, slot), red, rows;
                    cross_axes(P, Q, &red, &rows);
                    const float *q = in + ((size_t)b * 3 + Q) * plane;
                    float *dst = m + (((size_t)b * 3 + P) * 2 + slot) * C * R;
                    axis_mean(dst + (size_t)c * R, q + (size_t)c * RR, R, red);
                }
}

/* Threaded over the planes that receive (shape, Q, channel); each takes its two
 * contributions in the order of the planes P that read it, so the sums are
 * the same at every thread count */
void crossplane_means_backward(float *din, const float *dm, int B, int C, int R) {
    size_t RR = (size_t)R * R, plane = (size_t)C * RR;
#pragma omp parallel for collapse(3) schedule(static) if ((size_t)B * 3 * plane > 2 * NN_GRAIN)
    for (int b = 0; b < B; b++)
        for (int Q = 0; Q < 3; Q++)
            for (int c = 0; c < C; c++) {
                float v[R];
                for (int P = 0; P < 3; P++)
                    for (int slot = 0; slot < 2; slot++) {
                        if (other_plane(P, slot) != Q) continue;
                        int red, rows;
                        cross_axes(P, Q, &red, &rows);
                        float *q = din + ((size_t)b * 3 + Q) * plane;
                        const float *g = dm + (((size_t)b * 3 + P) * 2 + slot) * C * R;
                        for (int i = 0; i < R; i++) v[i] = g[(size_t)c * R + i] / (float)R;
                        axis_spread(q + (size_t)c * RR, v, R, red, 1);
                    }
            }
}

/* ---------------------------------------------------------------- Fourier */

/* The features of rows [0, N): a[j] = sum_c x[c] basis[c][j] over c in order,
 * then sin and cos of 2 pi a; M at most FOURIER_MAX_M per pass. */
#define FOURIER_MAX_M 256
ISA_INLINE void fourier_fwd_body(float *out, const float *x, const float *basis, size_t N, int C, int M) {
    const float tau = (float)(2 * M_PI);
    for (size_t n = 0; n < N; n++)
        for (int j0 = 0; j0 < M; j0 += FOURIER_MAX_M) {
            int m = NN_MIN(FOURIER_MAX_M, M - j0);
            float a[FOURIER_MAX_M];
            for (int j = 0; j < m; j++) a[j] = 0.0f;
            for (int c = 0; c < C; c++) {
                float xc = x[n * C + c];
                const float *b = basis + (size_t)c * M + j0;
                for (int j = 0; j < m; j++) a[j] += xc * b[j];
            }
            float *os = out + n * 2 * M + j0, *oc = os + M;
            for (int j = 0; j < m; j++) vsincosf(tau * a[j], &os[j], &oc[j]);
        }
}
ISA_VARIANTS(fourier_fwd, (float *out, const float *x, const float *basis, size_t N, int C, int M), (out, x, basis, N, C, M))

void fourier_forward(float *out, const float *x, const float *basis, size_t N, int C, int M) {
    const size_t rows = 256;
#pragma omp parallel for schedule(static) if (N * M > 2 * NN_GRAIN)
    for (size_t lo = 0; lo < N; lo += rows) fourier_fwd_isa(out + lo * 2 * M, x + lo * C, basis, NN_MIN(rows, N - lo), C, M);
}

/* d sin = cos, d cos = -sin: both are the forward's output; the sum over j
 * in VLANES fixed lanes */
ISA_INLINE void fourier_bwd_body(float *dx, const float *dout, const float *out, const float *basis, size_t N, int C, int M) {
    const float tau = (float)(2 * M_PI);
    for (size_t n = 0; n < N; n++) {
        const float *s = out + n * 2 * M, *co = s + M, *ds = dout + n * 2 * M, *dc = ds + M;
        for (int c = 0; c < C; c++) {
            const float *b = basis + (size_t)c * M;
            vlanes acc = {0}, cv, dsv, sv, dcv, bv;
            int j = 0;
            for (; j + VLANES <= M; j += VLANES) {
                VL_LOAD(cv, co + j), VL_LOAD(dsv, ds + j), VL_LOAD(sv, s + j), VL_LOAD(dcv, dc + j), VL_LOAD(bv, b + j);
                acc += tau * (cv * dsv - sv * dcv) * bv;
            }
            float t = 0;
            for (; j < M; j++) t += tau * (co[j] * ds[j] - s[j] * dc[j]) * b[j];
            for (int l = 0; l < VLANES; l++) t += acc[l];
            dx[n * C + c] += t;
        }
    }
}
ISA_VARIANTS(fourier_bwd, (float *dx, const float *dout, const float *out, const float *basis, size_t N, int C, int M),
             (dx, dout, out, basis, N, C, M))

void fourier_backward(float *dx, const float *dout, const float *out, const float *basis, size_t N, int C, int M) {
    const size_t rows = 256;
#pragma omp parallel for schedule(static) if (N * M > 2 * NN_GRAIN)
    for (size_t lo = 0; lo < N; lo += rows) fourier_bwd_isa(dx + lo * C, dout + lo * 2 * M, out + lo * 2 * M, basis, NN_MIN(rows, N - lo), C, M);
}

/* ---------------------------------------------------------- point max pool */

void maxpool_points_forward(float *out, int *argmax, const float *in, int B, int C, int N) {
    for (size_t bc = 0; bc < (size_t)B * C; bc++) {
        const float *r = in + bc * N;
        int best = 0;
        for (int i = 1; i < N; i++)
            if (r[i] > r[best]) best = i; /* first maximum, as PyTorch's max */
        out[bc] = r[best];
        argmax[bc] = best;
    }
}

void maxpool_points_backward(float *din, const float *dout, const int *argmax, int B, int C, int N) {
    for (size_t bc = 0; bc < (size_t)B * C; bc++) din[bc * N + argmax[bc]] += dout[bc];
}

double triplane_regs(const float *p, float *g, int C, int R, double tv, double l2, float scale) {
    double loss = 0;
    size_t planes = 3 * (size_t)C, len = planes * (size_t)R * R, edges = planes * 2 * (size_t)R * (R - 1);
    if (tv > 0 && R > 1) {
        double s = 0, k = tv / (double)edges;
        for (size_t q = 0; q < planes; q++) {
            const float *a = p + q * R * R;
            float *ga = g + q * R * R;
            for (int i = 0; i < R; i++)
                for (int j = 0; j < R; j++) {
                    if (i + 1 < R) {
                        float dv = a[(i + 1) * R + j] - a[i * R + j];
                        s += (double)dv * dv;
                        float gg = (float)(2 * k * dv * scale);
                        ga[(i + 1) * R + j] += gg, ga[i * R + j] -= gg;
                    }
                    if (j + 1 < R) {
                        float dv = a[i * R + j + 1] - a[i * R + j];
                        s += (double)dv * dv;
                        float gg = (float)(2 * k * dv * scale);
                        ga[i * R + j + 1] += gg, ga[i * R + j] -= gg;
                    }
                }
        }
        loss += k * s;
    }
    if (l2 > 0) {
        double s = 0, k = l2 / (double)len;
        for (size_t i = 0; i < len; i++) {
            s += (double)p[i] * p[i];
            g[i] += (float)(2 * k * p[i] * scale);
        }
        loss += k * s;
    }
    return loss;
}

void triplane_mirror_x(float *out, const float *in, int C, int R) {
    size_t plane = (size_t)R * R, row = (size_t)R;
    for (int p = 0; p < 3; p++)
        for (int c = 0; c < C; c++) {
            const float *a = in + ((size_t)p * C + c) * plane;
            float *o = out + ((size_t)p * C + c) * plane;
            if (p == 2) { memcpy(o, a, plane * sizeof *o); continue; } /* yz holds no x */
            for (int i = 0; i < R; i++) memcpy(o + (size_t)(R - 1 - i) * row, a + (size_t)i * row, row * sizeof *o);
        }
}
