#include "nn/unet.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nn/ops.h"
#include "nn/vmath.h"

static int has_attention(const unet_config *c, int ds) {
    for (int i = 0; i < c->n_attention; i++)
        if (c->attention_ds[i] == ds) return 1;
    return 0;
}

static int heads_for(const unet_config *c, int ch) { return c->num_head_channels > 0 ? ch / c->num_head_channels : c->num_heads; }

/* Layer structs are allocated one by one while the model is built. On an
 * allocation failure the layer is initialised into a sink that no block
 * keeps (so the builder's calls need no checks of their own) and
 * unet_build reports it once the structure is complete. */
static int g_build_oom;
static _Alignas(64) unsigned char g_oom_sink[sizeof(nn_resblock) + sizeof(nn_attn) + sizeof(nn_conv) + sizeof(nn_resample)];

static void *add_layer(unet_block *b, int kind, size_t size) {
    void *l = ts_calloc(1, size, NULL);
    if (!l) {
        g_build_oom = 1;
        memset(g_oom_sink, 0, sizeof g_oom_sink);
        return g_oom_sink;
    }
    b->l[b->n].kind = kind;
    b->l[b->n++].l = l;
    return l;
}

static int check_config(const unet_config *c, ts_err *err) {
    if (c->levels < 1 || c->levels > UNET_MAX_LEVELS) return ts_fail(err, TS_EINPUT, "channel_mult: needs 1 to %d levels", UNET_MAX_LEVELS);
    if (c->model_channels < 32 || c->model_channels % 32)
        return ts_fail(err, TS_EINPUT, "model_channels: %d is not a multiple of 32 (GroupNorm uses 32 groups)", c->model_channels);
    if (c->num_res_blocks < 1) return ts_fail(err, TS_EINPUT, "num_res_blocks: must be at least 1");
    for (int i = 0; i < c->levels; i++) {
        int ch = c->channel_mult[i] * c->model_channels;
        if (c->channel_mult[i] < 1) return ts_fail(err, TS_EINPUT, "channel_mult: level %d is %d", i, c->channel_mult[i]);
        if (c->num_head_channels > 0 && ch % c->num_head_channels)
            return ts_fail(err, TS_EINPUT, "num_head_channels: %d does not divide %d channels", c->num_head_channels, ch);
        if (c->num_head_channels <= 0 && (c->num_heads < 1 || ch % c->num_heads))
            return ts_fail(err, TS_EINPUT, "num_heads: %d does not divide %d channels", c->num_heads, ch);
    }
    if (c->dropout < 0 || c->dropout >= 1) return ts_fail(err, TS_EINPUT, "dropout: %g is outside [0, 1)", c->dropout);
    if (c->num_classes < 0 || (c->num_classes > 0 && c->encoder))
        return ts_fail(err, TS_EINPUT, "num_classes: %d (0 or more, and only for a diffusion model, not a classifier)", c->num_classes);
    return TS_OK;
}

int unet_build(unet *u, const unet_config *c, ts_err *err) {
    memset(u, 0, sizeof *u);
    int rc = check_config(c, err);
    if (rc) return rc;
    g_build_oom = 0;
    u->cfg = *c;
    nn_arena *a = &u->arena;
    arena_init(a);
    int mc = c->model_channels, E = 4 * mc, cross = c->cross;
    u->emb_dim = E;
    linear_init(&u->te0, a, "time_embed.0", mc, E);
    linear_init(&u->te2, a, "time_embed.2", E, E);
    if (c->num_classes > 0) {
        size_t d2[2] = {(size_t)c->num_classes, (size_t)E};
        u->label_emb = arena_add(a, "label_emb.weight", 2, d2);
    }
    int max_blocks = 1 + c->levels * (c->num_res_blocks + 1);
    u->in = calloc((size_t)max_blocks, sizeof *u->in);
    u->outb = calloc((size_t)max_blocks, sizeof *u->outb);
    int *chans = calloc((size_t)max_blocks, sizeof *chans), nch = 0;
    if (!u->in || !u->outb || !chans) { free(chans); return ts_fail(err, TS_EINTERNAL, "out of memory building the model"); }
    char name[128];
    int ch = c->channel_mult[0] * mc, ds = 1, input_ch = ch;
    nn_conv *cv = add_layer(&u->in[u->nin], UL_CONV, sizeof(nn_conv));
    conv_init(cv, a, "input_blocks.0.0", c->in_channels, ch, 3, 1, cross, 0);
    u->nin++;
    chans[nch++] = ch;
    for (int level = 0; level < c->levels; level++) {
        for (int i = 0; i < c->num_res_blocks; i++) {
            unet_block *b = &u->in[u->nin];
            int oc = c->channel_mult[level] * mc;
            snprintf(name, sizeof name, "input_blocks.%d.0", u->nin);
            resblock_init(add_layer(b, UL_RES, sizeof(nn_resblock)), a, name, ch, oc, E, 0, c->use_scale_shift_norm, c->dropout, cross);
            ch = oc;
            if (has_attention(c, ds)) {
                snprintf(name, sizeof name, "input_blocks.%d.1", u->nin);
                attn_init(add_layer(b, UL_ATTN, sizeof(nn_attn)), a, name, ch, heads_for(c, ch));
            }
            u->nin++;
            chans[nch++] = ch;
        }
        if (level != c->levels - 1) {
            unet_block *b = &u->in[u->nin];
            snprintf(name, sizeof name, "input_blocks.%d.0", u->nin);
            if (c->resblock_updown)
                resblock_init(add_layer(b, UL_RES, sizeof(nn_resblock)), a, name, ch, ch, E, -1, c->use_scale_shift_norm, c->dropout, cross);
            else resample_init(add_layer(b, UL_RESAMPLE, sizeof(nn_resample)), a, name, ch, 0, 1, cross);
            u->nin++;
            chans[nch++] = ch;
            ds *= 2;
        }
    }
    resblock_init(add_layer(&u->mid, UL_RES, sizeof(nn_resblock)), a, "middle_block.0", ch, ch, E, 0, c->use_scale_shift_norm, c->dropout, cross);
    attn_init(add_layer(&u->mid, UL_ATTN, sizeof(nn_attn)), a, "middle_block.1", ch, heads_for(c, ch));
    resblock_init(add_layer(&u->mid, UL_RES, sizeof(nn_resblock)), a, "middle_block.2", ch, ch, E, 0, c->use_scale_shift_norm, c->dropout, cross);
    if (c->encoder) {
        free(chans);
        if (c->image_size % ds || c->num_head_channels <= 0) return ts_fail(err, TS_EINPUT, "encoder: image_size %d must be a multiple of %d and num_head_channels set", c->image_size, ds);
        gn_init(&u->out_norm, a, "out.0", ch);
        attnpool_init(&u->pool, a, "out.2", ch, c->image_size / ds, c->num_head_channels, c->out_channels, cross ? 3 : 1);
        u->dskip = calloc((size_t)u->nin, sizeof(nn_buf));
        if (!u->dskip || g_build_oom) return ts_fail(err, TS_EINTERNAL, "out of memory building the model");
        rc = arena_alloc(a, err);
        if (!rc) unet_reset(u, 0);
        return rc;
    }
    for (int level = c->levels - 1; level >= 0; level--) {
        for (int i = 0; i <= c->num_res_blocks; i++) {
            unet_block *b = &u->outb[u->nout];
            int ich = chans[--nch], oc = c->channel_mult[level] * mc, k = 0;
            snprintf(name, sizeof name, "output_blocks.%d.%d", u->nout, k++);
            resblock_init(add_layer(b, UL_RES, sizeof(nn_resblock)), a, name, ch + ich, oc, E, 0, c->use_scale_shift_norm, c->dropout, cross);
            ch = oc;
            if (has_attention(c, ds)) {
                snprintf(name, sizeof name, "output_blocks.%d.%d", u->nout, k++);
                attn_init(add_layer(b, UL_ATTN, sizeof(nn_attn)), a, name, ch, heads_for(c, ch));
            }
            if (level && i == c->num_res_blocks) {
                snprintf(name, sizeof name, "output_blocks.%d.%d", u->nout, k++);
                if (c->resblock_updown)
                    resblock_init(add_layer(b, UL_RES, sizeof(nn_resblock)), a, name, ch, ch, E, 1, c->use_scale_shift_norm, c->dropout, cross);
                else resample_init(add_layer(b, UL_RESAMPLE, sizeof(nn_resample)), a, name, ch, 1, 1, cross);
                ds /= 2;
            }
            u->nout++;
        }
    }
    free(chans);
    gn_init(&u->out_norm, a, "out.0", ch);
    conv_init(&u->out_conv, a, "out.2", input_ch, c->out_channels, 3, 1, cross, 0);
    u->cat = calloc((size_t)u->nout, sizeof(nn_buf));
    u->dskip = calloc((size_t)u->nin, sizeof(nn_buf));
    if (!u->cat || !u->dskip || g_build_oom) return ts_fail(err, TS_EINTERNAL, "out of memory building the model");
    rc = arena_alloc(a, err);
    if (!rc) unet_reset(u, 0);
    return rc;
}

static void reset_block(unet_block *b, nn_arena *a, ts_rng *r) {
    for (int i = 0; i < b->n; i++) switch (b->l[i].kind) {
        case UL_CONV: conv_reset(b->l[i].l, a, r, 0); break;
        case UL_RES: resblock_reset(b->l[i].l, a, r); break;
        case UL_ATTN: attn_reset(b->l[i].l, a, r); break;
        case UL_RESAMPLE: resample_reset(b->l[i].l, a, r); break;
        }
}

void unet_reset(unet *u, uint64_t seed) {
    ts_rng r;
    rng_seed(&r, seed);
    nn_arena *a = &u->arena;
    linear_reset(&u->te0, a, &r);
    linear_reset(&u->te2, a, &r);
    if (u->cfg.num_classes > 0) /* nn.Embedding's default: N(0, 1) */
        for (size_t i = 0; i < (size_t)u->cfg.num_classes * u->emb_dim; i++) arena_p(a, u->label_emb)[i] = (float)rng_normal(&r);
    for (int i = 0; i < u->nin; i++) reset_block(&u->in[i], a, &r);
    reset_block(&u->mid, a, &r);
    for (int i = 0; i < u->nout; i++) reset_block(&u->outb[i], a, &r);
    gn_reset(&u->out_norm, a);
    if (u->cfg.encoder) attnpool_reset(&u->pool, a, &r);
    else conv_reset(&u->out_conv, a, &r, 1);
    memcpy(a->ema, a->params, a->total * sizeof(float));
}

static void free_block(unet_block *b) {
    for (int i = 0; i < b->n; i++) {
        switch (b->l[i].kind) {
        case UL_CONV: conv_free(b->l[i].l); break;
        case UL_RES: resblock_free(b->l[i].l); break;
        case UL_ATTN: attn_free(b->l[i].l); break;
        case UL_RESAMPLE: resample_free(b->l[i].l); break;
        }
        free(b->l[i].l);
    }
}

void unet_free(unet *u) {
    nn_workspace_free(); /* both grown again by the next model that runs */
    layer_grads_free();
    for (int i = 0; i < u->nin; i++) free_block(&u->in[i]);
    free_block(&u->mid);
    for (int i = 0; i < u->nout; i++) {
        free_block(&u->outb[i]);
        if (u->cat) buf_free(&u->cat[i]);
    }
    for (int i = 0; u->dskip && i < u->nin; i++) buf_free(&u->dskip[i]);
    free(u->in), free(u->outb), free(u->cat), free(u->dskip);
    linear_free(&u->te0), linear_free(&u->te2), silu_free(&u->te_act), gn_free(&u->out_norm), silu_free(&u->out_act), conv_free(&u->out_conv);
    attnpool_free(&u->pool);
    buf_free(&u->tsin), buf_free(&u->demb), buf_free(&u->used_labels), buf_free(&u->flow[0]), buf_free(&u->flow[1]);
    arena_free(&u->arena);
}

static t4 block_fwd(unet *u, unet_block *b, t4 h, ts_rng *rng) {
    for (int i = 0; i < b->n; i++) switch (b->l[i].kind) {
        case UL_CONV: h = conv_fwd(b->l[i].l, &u->arena, h); break;
        case UL_RES: h = resblock_fwd(b->l[i].l, &u->arena, h, u->emb, rng); break;
        case UL_ATTN: h = attn_fwd(b->l[i].l, &u->arena, h); break;
        case UL_RESAMPLE: h = resample_fwd(b->l[i].l, &u->arena, h); break;
        }
    b->out = h;
    return h;
}

/* the flow buffer that does not hold d */
static nn_buf *flow_other(unet *u, const float *d) { return d == u->flow[0].d ? &u->flow[1] : &u->flow[0]; }

static t4 block_bwd(unet *u, unet_block *b, t4 d, float *demb) {
    for (int i = b->n - 1; i >= 0; i--) {
        nn_buf *into = flow_other(u, d.d);
        switch (b->l[i].kind) {
        case UL_CONV: d = conv_bwd_into(b->l[i].l, &u->arena, d, into); break;
        case UL_RES: d = resblock_bwd(b->l[i].l, &u->arena, d, demb, into); break;
        case UL_ATTN: d = attn_bwd(b->l[i].l, &u->arena, d, into); break;
        case UL_RESAMPLE: d = resample_bwd(b->l[i].l, &u->arena, d, into); break;
        }
    }
    return d;
}

/* emb[b] += label_emb[label of b] (guided-diffusion: emb = emb + self.label_emb(y)) */
static void add_labels(unet *u, int B) {
    float *used = buf_get(&u->used_labels, (size_t)B);
    const float *w = arena_p(&u->arena, u->label_emb);
    for (int b = 0; b < B; b++) {
        int k = u->labels ? u->labels[b] : u->cfg.num_classes - 1;
        used[b] = (float)k;
        float *e = u->emb + (size_t)b * u->emb_dim;
        for (int j = 0; j < u->emb_dim; j++) e[j] += w[(size_t)k * u->emb_dim + j];
    }
}

static t4 forward_pass(unet *u, t4 x, const float *t, ts_rng *rng) {
    nn_arena *a = &u->arena;
    int planes = u->cfg.cross ? 3 : 1, B = x.n / planes;
    u->B = B, u->x = x;
    float *ts = buf_get(&u->tsin, (size_t)B * u->cfg.model_channels);
    timestep_embedding(ts, t, B, u->cfg.model_channels, 10000.0f);
    float *e = linear_fwd(&u->te0, a, ts, B);
    e = silu_fwd(&u->te_act, e, (size_t)B * u->emb_dim);
    u->emb = linear_fwd(&u->te2, a, e, B);
    if (u->cfg.num_classes > 0) add_labels(u, B);
    t4 h = x;
    for (int i = 0; i < u->nin; i++) h = block_fwd(u, &u->in[i], h, rng);
    h = block_fwd(u, &u->mid, h, rng);
    if (u->cfg.encoder) {
        h = gn_silu_fwd(&u->out_norm, &u->out_act, a, h, NULL, 0, 1);
        t4 lg = {attnpool_fwd(&u->pool, a, h), B, u->cfg.out_channels, 1, 1};
        return lg;
    }
    for (int i = 0; i < u->nout; i++) {
        t4 s = u->in[u->nin - 1 - i].out;
        t4 c = {NULL, h.n, h.c + s.c, h.h, h.w};
        c.d = buf_get(&u->cat[i], t4_len(c));
        size_t hs = (size_t)h.c * h.h * h.w, ss = (size_t)s.c * s.h * s.w;
#pragma omp parallel for schedule(static) if ((size_t)h.n * (hs + ss) > 2 * NN_GRAIN)
        for (int n = 0; n < h.n; n++) {
            memcpy(c.d + n * (hs + ss), h.d + n * hs, hs * sizeof(float));
            memcpy(c.d + n * (hs + ss) + hs, s.d + n * ss, ss * sizeof(float));
        }
        h = block_fwd(u, &u->outb[i], c, rng);
    }
    h = gn_silu_fwd(&u->out_norm, &u->out_act, a, h, NULL, 0, 1);
    return conv_fwd(&u->out_conv, a, h);
}

static t4 backward_pass(unet *u, t4 dy) {
    nn_arena *a = &u->arena;
    float *demb = buf_zero(&u->demb, (size_t)u->B * u->emb_dim);
    for (int i = 0; i < u->nin; i++) {
        t4 o = u->in[i].out;
        buf_zero(&u->dskip[i], t4_len(o)); /* the encoder uses them as plain gradient buffers */
    }
    t4 d = u->cfg.encoder ? attnpool_bwd(&u->pool, a, dy.d) : conv_bwd_into(&u->out_conv, a, dy, &u->flow[0]);
    d = gn_silu_bwd_into(&u->out_norm, a, d, NULL, 0, 1, NULL, flow_other(u, d.d)); /* d: out_conv's or the pool's input gradient, read only here */
    for (int i = u->nout - 1; i >= 0; i--) {
        t4 dc = block_bwd(u, &u->outb[i], d, demb);
        int k = u->nin - 1 - i;
        t4 s = u->in[k].out;
        int hc = dc.c - s.c;
        size_t hs = (size_t)hc * dc.h * dc.w, ss = (size_t)s.c * s.h * s.w;
        t4 dh = {NULL, dc.n, hc, dc.h, dc.w};
        dh.d = buf_get(flow_other(u, dc.d), t4_len(dh));
        float *dsk = u->dskip[k].d;
#pragma omp parallel for schedule(static) if ((size_t)dc.n * (hs + ss) > 2 * NN_GRAIN)
        for (int n = 0; n < dc.n; n++) {
            memcpy(dh.d + n * hs, dc.d + n * (hs + ss), hs * sizeof(float));
            const float *src = dc.d + n * (hs + ss) + hs;
            for (size_t j = 0; j < ss; j++) dsk[n * ss + j] += src[j];
        }
        d = dh;
    }
    d = block_bwd(u, &u->mid, d, demb);
    for (int i = u->nin - 1; i >= 0; i--) {
        /* the block's output fed the next block (d) and a skip (dskip) */
        float *g = u->dskip[i].d;
        for (size_t j = 0; j < t4_len(d); j++) g[j] += d.d[j];
        t4 gi = u->in[i].out;
        gi.d = g;
        d = block_bwd(u, &u->in[i], gi, demb);
    }
    float *gl = u->cfg.num_classes > 0 ? arena_g(a, u->label_emb) : NULL;
    for (int b = 0; gl && b < u->B; b++)
        for (int j = 0; j < u->emb_dim; j++) gl[(size_t)u->used_labels.d[b] * u->emb_dim + j] += demb[(size_t)b * u->emb_dim + j];
    float *de = linear_bwd(&u->te2, a, demb);
    de = silu_bwd(&u->te_act, de);
    linear_bwd(&u->te0, a, de);
    return d;
}

t4 unet_forward(unet *u, t4 x, const float *t, ts_rng *rng) {
    t4 failed = {0};
    NN_GUARD(failed);
    t4 y = forward_pass(u, x, t, rng);
    NN_UNGUARD();
    return y;
}

t4 unet_backward(unet *u, t4 dy) {
    t4 failed = {0};
    NN_GUARD(failed);
    t4 dx = backward_pass(u, dy);
    NN_UNGUARD();
    return dx;
}

int unet_reserve(unet *u, int B, int R, int backward, ts_err *err) {
    int planes = u->cfg.cross ? 3 : 1, cin = u->cfg.in_channels;
    size_t nx = (size_t)B * planes * cin * R * R;
    float *zeros = ts_calloc(nx + 1, sizeof *zeros, err), *tt = ts_calloc((size_t)B + 1, sizeof *tt, err);
    if (!zeros || !tt) {
        free(zeros), free(tt);
        return ts_wrap(err, "reserving the model's buffers for %d triplanes", B);
    }
    ts_rng scratch; /* dropout draws from it, so the caller's generator does not move */
    rng_seed(&scratch, 0);
    t4 x = {zeros, B * planes, cin, R, R};
    t4 y = unet_forward(u, x, tt, u->cfg.dropout > 0 ? &scratch : NULL);
    int ok = y.d != NULL;
    if (ok && backward) {
        float *dy = ts_calloc(t4_len(y) + 1, sizeof *dy, err);
        ok = dy && unet_backward(u, (t4){dy, y.n, y.c, y.h, y.w}).d;
        free(dy);
        arena_zero_grad(&u->arena);
    }
    free(zeros), free(tt);
    if (!ok) return err->code ? ts_wrap(err, "reserving the model's buffers for %d triplanes", B)
                              : nn_out_of_memory(err, "the model's reserve pass");
    return TS_OK;
}
