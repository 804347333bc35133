/* ops.h — the neural-network kernels, llm.c style: plain functions over
 * float32 arrays, NCHW, with the shapes in the comments.
 *
 * Every *_backward ACCUMULATES into its gradient outputs (din, dw, db), so
 * a tensor used twice gets the sum of both gradients; any gradient pointer
 * may be NULL when it is not wanted. Weights use PyTorch's layouts, so a
 * state_dict loads without transposes: Linear w[out][in], Conv2d
 * w[out][in][k][k]. Implemented in ops.c (linear, activations, resampling,
 * timestep embedding), conv.c, winograd.c, norm.c, attention.c and losses.c. */
#ifndef TS_NN_OPS_H
#define TS_NN_OPS_H

#include <stddef.h>

/* Multiply-add FLOPs (x2) of the forward kernels since start, for
 * benchmarks; atomic, since fit stage B and the threaded convs add to it
 * from several threads at once. */
extern _Atomic double nn_forward_flops;

/* ---- linear: out[N][O] = in[N][In] . w[O][In]^T + b[O] ------------------- */
void linear_forward(float *out, const float *in, const float *w, const float *b, int N, int In, int O);
void linear_backward(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, int N, int In, int O);

/* ---- conv2d: in[B][C][H][W] * w[O][C][k][k] + b[O] -> out[B][O][Ho][Wo] -- */
typedef struct {
    int B, C, H, W, O, k, stride, pad;
    int Ho, Wo;
} conv_dims;
conv_dims conv_dims_make(int B, int C, int H, int W, int O, int k, int stride, int pad);
/* the outputs [*lo, *hi) of n_out along one axis whose tap reads inside the
 * input's n_in: 0 <= o*stride - pad + tap < n_in */
void conv_tap_range(int tap, int stride, int pad, int n_in, int n_out, int *lo, int *hi);
/* Test hook: when > 0, a conv batches at most this many images into one GEMM
 * group, so a small test reaches the accumulation across groups. */
extern int nn_conv_group_cap;
/* The most output positions in a column block of a "same" conv's shifted
 * GEMMs (conv.c; 0: one block). Exposed so a test can compare against one block. */
extern int nn_same_block_cols;
/* the block width it takes for nq positions over that many threads: the
 * blocks a multiple of the threads, as wide as each other to 16 columns */
size_t nn_same_block_width(size_t nq, int threads);
/* floats of scratch the conv needs (one image's im2col matrix; 0 for 1x1 stride 1) */
size_t conv2d_scratch_size(const conv_dims *d);
void conv2d_forward(float *out, const float *in, const float *w, const float *b, const conv_dims *d, float *scratch);
void conv2d_backward(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, const conv_dims *d, float *scratch);
/* The same with the weight rows ldw floats apart (a block of input channels of a wider weight). */
void conv2d_forward_ld(float *out, const float *in, const float *w, int ldw, const float *b, const conv_dims *d, float *scratch);
void conv2d_backward_ld(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, int ldw, const conv_dims *d,
                        float *scratch);
/* The same, where the forward may keep what its backward would compute
 * again (Winograd's transforms): conv2d_keep_size floats, 0 where nothing
 * is kept; keep and kept may be NULL. The bits do not depend on it. */
size_t conv2d_keep_size(const conv_dims *d);
void conv2d_forward_keep(float *out, const float *in, const float *w, int ldw, const float *b, const conv_dims *d, float *scratch, float *keep);
void conv2d_backward_keep(float *din, float *dw, float *db, const float *dout, const float *in, const float *w, int ldw, const conv_dims *d,
                          float *scratch, const float *kept);
/* 3x3 "same" convs (stride 1, padding 1, 48 channels or more in and out)
 * run by Winograd's F(4x4, 3x3) (winograd.c): a quarter of the GEMM work.
 * Test and benchmark hook: 0 sends them down the direct path. */
extern int nn_conv_winograd;
int winograd3_applies(const conv_dims *d);
size_t winograd3_scratch_size(const conv_dims *d);
/* keep (winograd3_keep_size floats, or NULL) receives the kernel's and the
 * input's transforms, which the backward then reads (kept) instead of
 * computing them again: the same bits, one pass over the input fewer */
size_t winograd3_keep_size(const conv_dims *d);
void winograd3_forward(float *out, const float *in, const float *w, int ldw, const float *b, const conv_dims *d, float *scratch, float *keep);
void winograd3_backward(float *din, float *dw, const float *dout, const float *in, const float *w, int ldw, const conv_dims *d, float *scratch,
                        const float *kept);

/* ---- 3x3 conv (padding pad, stride) of channels constant along one axis
 * (broadcast_conv.c). Each of n images of R x R has S slots of C such
 * channels, slot s of image k given by its vectors v[k][s][C][R]: channel c
 * is v[c][i] at (i, j) when along[(k % period)*S + s] (it runs along the
 * rows) and v[c][j] otherwise. w points at slot 0's block of a weight [O][..][3][3] with row
 * stride ldw, slot s's block C*9 floats further on. The forward adds the
 * slots' share to y[n][O][Ho][Wo]; the backward adds to dv and dw. Cost
 * O C 9 R per slot and image instead of O C 9 R^2 (the cross-plane conv's
 * aggregated channels). */
typedef struct {
    int n, S, C, R;               /* images, slots per image, channels per slot, image side */
    int O, stride, pad, Ho, Wo;   /* the conv's outputs */
    const unsigned char *along;   /* [period][S]: 1 where a slot's vectors run along the rows */
    int period;
    int ldw;                      /* weight row stride */
} bconv_dims;
size_t conv3_broadcast_scratch(int n, int C, int R, int O);
void conv3_broadcast_forward(float *y, const float *v, const float *w, const bconv_dims *d, float *scratch);
void conv3_broadcast_backward(float *dv, float *dw, const float *dy, const float *v, const float *w, const bconv_dims *d, float *scratch);

/* ---- group norm over in[B][C][S] (S = H*W), G groups, affine gamma/beta[C] */
/* mean/rstd[B][G] are saved for the backward pass. */
void groupnorm_forward(float *out, float *mean, float *rstd, const float *in, const float *gamma, const float *beta, int B, int C, int S, int G,
                       float eps);
void groupnorm_backward(float *din, float *dgamma, float *dbeta, const float *dout, const float *in, const float *mean, const float *rstd,
                        const float *gamma, int B, int C, int S, int G);
/* GroupNorm, guided-diffusion's scale-shift and SiLU in one pass over memory:
 * y = groupnorm(in), act = silu(y (1 + mod[c]) + mod[C + c]), or silu(y)
 * where mod is NULL; mod[B / planes][mod_ld] (planes images share a row).
 * y is kept for the backward pass. The same bits as the three in turn. */
void groupnorm_silu_forward(float *act, float *y, float *mean, float *rstd, const float *in, const float *gamma, const float *beta,
                            const float *mod, int mod_ld, int planes, int B, int C, int S, int G, float eps);
/* d holds act's gradient and is overwritten (with y's); din, dgamma, dbeta
 * and dmod (the scale's and shift's gradients, laid out as mod) accumulate */
void groupnorm_silu_backward(float *din, float *dgamma, float *dbeta, float *dmod, float *d, const float *in, const float *y, const float *mean,
                             const float *rstd, const float *gamma, const float *mod, int mod_ld, int planes, int B, int C, int S, int G);

/* ---- elementwise activations over n values ---------------------------- */
void silu_forward(float *out, const float *in, size_t n);
void silu_backward(float *din, const float *dout, const float *in, size_t n);
/* d = d * silu'(in), for a gradient buffer nobody else reads (no accumulation);
 * the models now take it fused (groupnorm_silu_backward), which test_nn checks against it */
void silu_backward_inplace(float *d, const float *in, size_t n);
void relu_forward(float *out, const float *in, size_t n);
void relu_backward(float *din, const float *dout, const float *in, size_t n);

/* ---- resampling over in[BC][H][W] (BC = B*C) ---------------------------- */
void upsample2x_forward(float *out, const float *in, int BC, int H, int W);           /* out[BC][2H][2W], nearest */
void upsample2x_backward(float *din, const float *dout, int BC, int H, int W);
void avgpool2x_forward(float *out, const float *in, int BC, int H, int W);            /* out[BC][H/2][W/2], H, W even */
void avgpool2x_backward(float *din, const float *dout, int BC, int H, int W);

/* ---- sinusoidal timestep embedding (guided-diffusion's) ----------------
 * out[N][dim] = [cos(t f_0..f_{h-1}), sin(t f_0..f_{h-1})], f_i = P^(-i/h),
 * h = dim/2, P = max_period; a trailing zero when dim is odd. */
void timestep_embedding(float *out, const float *t, int N, int dim, float max_period);

/* ---- multi-head self-attention (guided-diffusion's QKVAttentionLegacy) --
 * qkv[B][heads*3*ch][T]: per head, channels q, k, v of ch each;
 * out[B][heads*ch][T] = v . softmax_s(q_t . k_s / sqrt(ch))^T;
 * wsave[B*heads][T][T] keeps the softmax for the backward pass. */
void attention_forward(float *out, float *wsave, const float *qkv, int B, int heads, int ch, int T);
void attention_backward(float *dqkv, const float *dout, const float *qkv, const float *wsave, int B, int heads, int ch, int T, float *scratch);
/* floats of scratch attention_backward needs */
size_t attention_scratch_size(int T);

/* ---- losses: return the mean loss; backward adds scale * dloss/dx ------- */
double mse_forward(const float *pred, const float *target, size_t n);
void mse_backward(float *dpred, const float *pred, const float *target, size_t n, float scale);
double bce_logits_forward(const float *logit, const float *target, size_t n);
void bce_logits_backward(float *dlogit, const float *logit, const float *target, size_t n, float scale);
/* logits[N][K], labels[N] in [0, K) */
double cross_entropy_forward(const float *logits, const int *labels, int N, int K);
void cross_entropy_backward(float *dlogits, const float *logits, const int *labels, int N, int K, float scale);

#endif
