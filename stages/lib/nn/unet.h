/* unet.h — guided-diffusion's UNetModel (and, with `encoder`, the
 * EncoderUNetModel classifier with attention pooling) over triplanes.
 *
 * plane_mode crossplane: a batch of B triplanes [B][3][C][R][R] runs as 3B
 * images of C channels, every 3x3 conv a cross-plane conv, the timestep
 * embedding of triplane b shared by its three planes. concat: the same
 * memory read as B images of 3C channels (the NFD layout). Parameter names
 * are guided-diffusion's state_dict names. */
#ifndef TS_NN_UNET_H
#define TS_NN_UNET_H

#include "core/err.h"
#include "nn/layers.h"

#define UNET_MAX_LEVELS 8

typedef struct {
    int in_channels, out_channels, model_channels, num_res_blocks;
    int channel_mult[UNET_MAX_LEVELS], levels;
    int attention_ds[UNET_MAX_LEVELS], n_attention; /* downsampling factors with attention (image_size / resolution) */
    int num_heads, num_head_channels;                /* num_head_channels > 0 overrides num_heads */
    float dropout;
    int use_scale_shift_norm, resblock_updown, cross;
    /* EncoderUNetModel with pool "attention": no output blocks; out_channels
     * logits per triplane from an attention pool over image_size/ds^2 positions */
    int encoder, image_size;
    /* guided-diffusion's class-conditional UNet: label_emb.weight [num_classes][4 model_channels] added
     * to the timestep embedding (0: unconditional) */
    int num_classes;
} unet_config;

enum { UL_CONV, UL_RES, UL_ATTN, UL_RESAMPLE };
typedef struct {
    int kind;
    void *l;
} unet_layer;
typedef struct {
    unet_layer l[3];
    int n;
    t4 out;
} unet_block;

typedef struct {
    unet_config cfg;
    nn_arena arena;
    int emb_dim;
    nn_linear te0, te2;
    size_t label_emb;   /* the offset of label_emb.weight (num_classes > 0) */
    const int *labels;  /* the next forward's class per triplane (num_classes > 0); NULL: the last class for every one */
    nn_buf used_labels; /* the classes the last forward added (as floats), for its backward */
    nn_silu te_act;
    unet_block *in, *outb, mid;
    int nin, nout;
    nn_gn out_norm;
    nn_silu out_act;
    nn_conv out_conv;
    nn_attnpool pool;
    /* per forward */
    int B;
    float *emb;
    nn_buf tsin, demb, *cat, *dskip;
    nn_buf flow[2]; /* the gradient between layers: each layer reads one and writes the other */
    t4 x;
} unet;

/* Builds the model and its arena; checks the config (messages name the flag). */
int unet_build(unet *u, const unet_config *c, ts_err *err);
/* guided-diffusion's initialisation: PyTorch defaults, zero_module where it uses it. */
void unet_reset(unet *u, uint64_t seed);
void unet_free(unet *u);
/* x: n images (3B in cross-plane mode) of in_channels x R x R; t[B] timesteps.
 * A class-conditional model reads u->labels[b] in [0, num_classes) for triplane b
 * (NULL: num_classes - 1 for every one: classifier-free guidance keeps its null label last). 
 * rng for dropout, NULL for none. Returns the output (owned by the model):
 * like x for the UNet, logits {B, out_channels, 1, 1} for the encoder. */
t4 unet_forward(unet *u, t4 x, const float *t, ts_rng *rng);
/* Accumulates parameter gradients into the arena; returns dL/dx. Both
 * return .d NULL when a buffer cannot grow (nn_out_of_memory says so). */
t4 unet_backward(unet *u, t4 dy);
/* Sizes every buffer for batches of up to B triplanes of R x R (with the
 * backward's when `backward`) by one pass over zeros, so the calls after it
 * allocate nothing and running out of memory shows at build. Leaves the
 * gradients zero and draws nothing from any generator of the caller's. */
int unet_reserve(unet *u, int B, int R, int backward, ts_err *err);

#endif
