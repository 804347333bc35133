/* layers.h — the building blocks of the models as small structs with a
 * forward and a backward: each owns its output and input-gradient buffers
 * and remembers (a pointer to) its input, so a block's backward can run
 * right after the forward of the whole model. Parameters live in the
 * model's arena under guided-diffusion's names.
 *
 * Tensors are t4: n images of [c][h][w]. In cross-plane mode the n images
 * are B triplanes of three planes each (n = 3B, plane-major within a
 * triplane), and every 3x3 convolution is a cross-plane convolution. */
#ifndef TS_NN_LAYERS_H
#define TS_NN_LAYERS_H

#include <setjmp.h>
#include <stddef.h>

#include "core/err.h"
#include "core/rng.h"
#include "nn/arena.h"

typedef struct {
    float *d;
    int n, c, h, w;
} t4;
static inline size_t t4_len(t4 t) { return (size_t)t.n * t.c * t.h * t.w; }

/* A buffer that grows to the largest size asked of it. A model sizes all
 * of its buffers in one reserve pass at build (unet_reserve), so the calls
 * after it allocate nothing. */
typedef struct {
    float *d;
    size_t cap;
} nn_buf;
/* Running out of memory inside a model call: buf_get jumps back to the
 * calling thread's innermost guard, whose model call then returns its
 * failure value (a NULL output). Every public model entry point guards
 * itself; the layers below it never see the failure. A buffer whose growth
 * failed keeps what it had, so the model can be freed or run again. */
typedef struct nn_guard {
    jmp_buf jump;
    struct nn_guard *outer;
} nn_guard;
void nn_guard_push(nn_guard *g);
void nn_guard_pop(nn_guard *g);
/* The first statement of a guarded entry point: returns `failed` from it
 * when a buffer cannot grow (the guard is already popped then); every
 * other return goes through NN_UNGUARD(). */
#define NN_GUARD(failed)                                                                                                                       \
    nn_guard guard_;                                                                                                                           \
    if (setjmp(guard_.jump)) return failed;                                                                                                    \
    nn_guard_push(&guard_)
#define NN_UNGUARD() nn_guard_pop(&guard_)
/* the message for the failure a guard caught, naming the call */
int nn_out_of_memory(ts_err *err, const char *what);
/* how many times a buffer of the calling thread grew: a test's proof that a reserve sized them all */
extern _Thread_local size_t nn_buf_growths;
float *buf_get(nn_buf *b, size_t n);
float *buf_zero(nn_buf *b, size_t n);
void buf_free(nn_buf *b);
/* The calling thread's scratch for one kernel call (a conv's columns, an
 * attention gradient): grown as needed, valid until the next call; no layer
 * keeps it across calls. */
float *nn_workspace(size_t n);
void nn_workspace_free(void);

typedef struct {
    size_t w, b;
    int cin, cout, k, stride, pad, cross, has_bias;
    t4 x;
    nn_buf means, dmeans, out, dx; /* cross-plane: the mean vectors of the aggregate, their gradient */
    nn_buf keep;                   /* what the forward keeps for the backward (conv2d_keep_size) */
    int kept;                      /* keep holds the last forward's transforms */
} nn_conv;
/* Bytes of Winograd transforms the convs of trained models may keep from
 * forward to backward, over all the process's convs, first come: each kept
 * conv skips one pass over its input in its backward, with the same bits.
 * The memory is the cost; 0 keeps none. */
extern size_t nn_conv_keep_budget;
size_t nn_conv_kept_bytes(void); /* what the live convs hold now */
/* rank3: stored as conv1d weights [out][in][1] (attention's qkv, proj_out) */
void conv_init(nn_conv *c, nn_arena *a, const char *name, int cin, int cout, int k, int stride, int cross, int rank3);
void conv_reset(nn_conv *c, nn_arena *a, ts_rng *r, int zero); /* PyTorch's default init, or zeros */
t4 conv_fwd(nn_conv *c, const nn_arena *a, t4 x);
t4 conv_bwd(nn_conv *c, nn_arena *a, t4 dy);
/* the same with the input gradient in a buffer of the caller's */
t4 conv_bwd_into(nn_conv *c, nn_arena *a, t4 dy, nn_buf *into);
void conv_free(nn_conv *c);

typedef struct {
    size_t g, b;
    int c, groups;
    t4 x;
    nn_buf out, mean, rstd;
} nn_gn;
void gn_init(nn_gn *g, nn_arena *a, const char *name, int c);
void gn_reset(nn_gn *g, nn_arena *a);
t4 gn_fwd(nn_gn *g, const nn_arena *a, t4 x);
t4 gn_bwd_into(nn_gn *g, nn_arena *a, t4 dy, nn_buf *into); /* dx in `into` */
void gn_free(nn_gn *g);

typedef struct nn_silu nn_silu;
/* GroupNorm, x (1 + scale) + shift where mod is given (mod[n / planes][mod_ld]:
 * scale at c, shift at C + c), SiLU: one pass (groupnorm_silu_forward). g->out
 * keeps the normalised values, s->out the activation. */
t4 gn_silu_fwd(nn_gn *g, nn_silu *s, const nn_arena *a, t4 x, const float *mod, int mod_ld, int planes);
/* d: the activation's gradient, a buffer only this call reads (overwritten);
 * dx in `into`; dmod (laid out as mod) accumulates */
t4 gn_silu_bwd_into(nn_gn *g, nn_arena *a, t4 d, const float *mod, int mod_ld, int planes, float *dmod, nn_buf *into);

typedef struct {
    size_t w, b;
    int in, out_f;
    const float *x;
    int n;
    nn_buf out, dx;
} nn_linear;
void linear_init(nn_linear *l, nn_arena *a, const char *name, int in, int out);
void linear_reset(nn_linear *l, nn_arena *a, ts_rng *r);
float *linear_fwd(nn_linear *l, const nn_arena *a, const float *x, int n);
float *linear_bwd(nn_linear *l, nn_arena *a, const float *dy);
void linear_free(nn_linear *l);

/* SiLU over a tensor, keeping its input */
struct nn_silu {
    const float *x;
    size_t n;
    nn_buf out, dx;
};
float *silu_fwd(nn_silu *s, const float *x, size_t n);
float *silu_bwd(nn_silu *s, const float *dy);
void silu_free(nn_silu *s);

/* guided-diffusion's ResBlock (up/down: -1 down, 0 none, 1 up) */
typedef struct {
    int cin, cout, updown, scale_shift, planes;
    float dropout;
    nn_gn in_norm;
    nn_silu in_act;
    nn_conv in_conv;
    nn_silu emb_act;
    nn_linear emb_lin;
    nn_gn out_norm;
    nn_silu out_act;
    nn_conv out_conv;
    nn_conv skip;
    int has_skip;
    t4 x; /* saved */
    nn_buf h_upd, x_upd, h_mod, h_drop, mask, demb;
    float *emb_out;
} nn_resblock;
void resblock_init(nn_resblock *r, nn_arena *a, const char *name, int cin, int cout, int emb_dim, int updown, int scale_shift,
                   float dropout, int cross);
void resblock_reset(nn_resblock *r, nn_arena *a, ts_rng *rng);
/* emb[B][emb_dim], B = x.n / planes; rng for dropout (NULL: no dropout, as in eval) */
t4 resblock_fwd(nn_resblock *r, const nn_arena *a, t4 x, const float *emb, ts_rng *rng);
/* returns dx, in `into`; adds demb into demb_acc[B][emb_dim] */
t4 resblock_bwd(nn_resblock *r, nn_arena *a, t4 dy, float *demb_acc, nn_buf *into);
void resblock_free(nn_resblock *r);
/* the calling thread's buffers for the gradients inside a ResBlock's,
 * attention's or resampling's backward pass (grown again when needed) */
void layer_grads_free(void);

/* guided-diffusion's AttentionBlock (legacy qkv order) */
typedef struct {
    int c, heads;
    nn_gn norm;
    nn_conv qkv, proj;
    t4 x;
    nn_buf att, wsave, out;
} nn_attn;
void attn_init(nn_attn *t, nn_arena *a, const char *name, int c, int heads);
void attn_reset(nn_attn *t, nn_arena *a, ts_rng *r);
t4 attn_fwd(nn_attn *t, const nn_arena *a, t4 x);
t4 attn_bwd(nn_attn *t, nn_arena *a, t4 dy, nn_buf *into); /* dx in `into` */
void attn_free(nn_attn *t);

/* guided-diffusion's AttentionPool2d: tokens are the mean and every position
 * (of all `planes` planes of a triplane together), plus a learned
 * positional embedding, through one attention layer (QKVAttention, the new
 * head order); the output is token 0 projected to `out` channels. */
typedef struct {
    int c, out_c, heads, planes, tokens; /* tokens = planes * H * W + 1 */
    size_t pos;
    nn_conv qkv, proj;
    t4 x;
    nn_buf z, legacy, att, wsave, dproj, dleg, dqkv, dz, dx, logits;
} nn_attnpool;
void attnpool_init(nn_attnpool *p, nn_arena *a, const char *name, int c, int spatial, int head_channels, int out, int planes);
void attnpool_reset(nn_attnpool *p, nn_arena *a, ts_rng *r);
/* x: n = B * planes images [c][h][w] -> logits [B][out] */
float *attnpool_fwd(nn_attnpool *p, const nn_arena *a, t4 x);
t4 attnpool_bwd(nn_attnpool *p, nn_arena *a, const float *dlogits);
void attnpool_free(nn_attnpool *p);

/* Downsample (conv 3x3 stride 2, or 2x average pool) / Upsample (nearest 2x, then conv 3x3) */
typedef struct {
    int up, use_conv, c;
    nn_conv conv;
    t4 x;
    nn_buf out, mid;
} nn_resample;
void resample_init(nn_resample *s, nn_arena *a, const char *name, int c, int up, int use_conv, int cross);
void resample_reset(nn_resample *s, nn_arena *a, ts_rng *r);
t4 resample_fwd(nn_resample *s, const nn_arena *a, t4 x);
t4 resample_bwd(nn_resample *s, nn_arena *a, t4 dy, nn_buf *into); /* dx in `into` */
void resample_free(nn_resample *s);

#endif
