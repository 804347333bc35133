/* triplane.h — the operations that know a triplane's layout (docs/conventions.md §1):
 * planes [3][C][R][R] in the order xy, xz, yz, plane uv stored row = u,
 * column = v, covering [-TRIPLANE_HALF, TRIPLANE_HALF]^2 with grid corners
 * on the border (align-corners), zero outside. */
#ifndef TS_NN_TRIPLANE_H
#define TS_NN_TRIPLANE_H

#include <stddef.h>

#define TRIPLANE_HALF 0.55f

/* The plane regularisers of fitting, on one triplane p[3][C][R][R]: tv times
 * the mean squared difference of neighbours along both axes of every plane
 * (over its 3·C·2·R·(R-1) pairs) plus l2 times the mean squared value. Adds
 * scale times their gradient to g; returns the unscaled value. */
double triplane_regs(const float *p, float *g, int C, int R, double tv, double l2, float scale);

/* feat[N][C] = sum over the three planes of the bilinear sample at the
 * point's projection; p[N][3]. Matches grid_sample(align_corners=True,
 * padding_mode="zeros"): each of the four taps outside the grid is zero. */
/* The triplane of the shape mirrored x -> -x (the chairs' left-right
 * symmetry plane): rows of xy and xz reversed, yz kept. Exact: decoding the
 * mirrored planes at p gives the original's value at the mirrored p. out
 * must not overlap in. */
void triplane_mirror_x(float *out, const float *in, int C, int R);
void triplane_sample_forward(float *feat, const float *planes, int C, int R, const float *p, size_t N);
/* dplanes[3][C][R][R] += the transpose of the sampling applied to dfeat */
void triplane_sample_backward(float *dplanes, const float *dfeat, int C, int R, const float *p, size_t N);

/* Cross-plane aggregation: in[B][3][C][R][R] -> out[B][3][3C][R][R]. For
 * plane P the other two planes are averaged along their axis that P lacks,
 * broadcast along P's other axis, and stacked after P's own C channels in
 * plane order. A 2-D conv on the result with weights shared by the three
 * planes is the cross-plane conv. The models compute it from the mean
 * vectors below instead (broadcast_conv.c); this explicit form is the
 * definition they are tested against. */
void crossplane_forward(float *out, const float *in, int B, int C, int R);
void crossplane_backward(float *din, const float *dout, int B, int C, int R);

/* The same aggregation kept as its vectors: m[B][3][2][C][R], for plane P
 * and slot s (the other two planes in plane order) the mean along the
 * averaged axis; crossplane_along_rows(P, s) says whether the vector runs
 * along P's rows (value at (i, j) is m[i]) or its columns (m[j]). */
void crossplane_means(float *m, const float *in, int B, int C, int R);
void crossplane_means_backward(float *din, const float *dm, int B, int C, int R);
int crossplane_along_rows(int P, int slot);

/* Fourier features: x[N][C], basis[C][M] -> out[N][2M] = [sin 2pi xB, cos 2pi xB];
 * the backward takes the forward's output (sin and cos are each other's derivative). */
void fourier_forward(float *out, const float *x, const float *basis, size_t N, int C, int M);
void fourier_backward(float *dx, const float *dout, const float *out, const float *basis, size_t N, int C, int M);

/* Max over points: in[B][C][N] -> out[B][C]; argmax[B][C] for the backward pass. */
void maxpool_points_forward(float *out, int *argmax, const float *in, int B, int C, int N);
void maxpool_points_backward(float *din, const float *dout, const int *argmax, int B, int C, int N);

#endif
