#include "nn/layers.h"

#include "nn/vmath.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nn/ops.h"
#include "nn/triplane.h"

#define GN_GROUPS 32
#define GN_EPS 1e-5f

static _Thread_local nn_guard *innermost_guard;
static _Thread_local size_t failed_floats;

void nn_guard_push(nn_guard *g) {
    g->outer = innermost_guard;
    innermost_guard = g;
}

void nn_guard_pop(nn_guard *g) { innermost_guard = g->outer; }

int nn_out_of_memory(ts_err *err, const char *what) {
    return ts_fail(err, TS_EINTERNAL, "out of memory in %s: %.1f MiB more for a layer buffer", what, failed_floats * 4.0 / (1 << 20));
}

_Thread_local size_t nn_buf_growths;

float *buf_get(nn_buf *b, size_t n) {
    if (n > b->cap) {
        float *grown = ts_aligned_alloc(64, n * sizeof(float), NULL);
        if (!grown) {
            failed_floats = n;
            nn_guard *g = innermost_guard;
            if (g) { /* the model call that guards this one returns the failure */
                innermost_guard = g->outer;
                longjmp(g->jump, 1);
            }
            fprintf(stderr, "out of memory: %zu floats for a layer buffer outside any model call\n", n);
            abort();
        }
        free(b->d);
        b->d = grown, b->cap = n;
        nn_buf_growths++;
    }
    return b->d;
}

float *buf_zero(nn_buf *b, size_t n) {
    float *d = buf_get(b, n);
    NN_CHUNKS(n, memset(d + lo, 0, len * sizeof *d));
    return d;
}

void buf_free(nn_buf *b) {
    free(b->d);
    b->d = NULL;
    b->cap = 0;
}

/* Layers run one at a time, so one workspace per thread serves them all. */
static _Thread_local nn_buf workspace;

float *nn_workspace(size_t n) { return buf_get(&workspace, n + 1); }

void nn_workspace_free(void) { buf_free(&workspace); }

static void name2(char *out, size_t cap, const char *a, const char *b) { snprintf(out, cap, "%s.%s", a, b); }

/* ------------------------------------------------------------------ conv */

void conv_init(nn_conv *c, nn_arena *a, const char *name, int cin, int cout, int k, int stride, int cross, int rank3) {
    memset(c, 0, sizeof *c);
    c->cin = cin, c->cout = cout, c->k = k, c->stride = stride, c->pad = k / 2, c->cross = cross && k == 3, c->has_bias = 1;
    int cin_eff = c->cross ? 3 * cin : cin;
    char n[128];
    name2(n, sizeof n, name, "weight");
    size_t d4[4] = {(size_t)cout, (size_t)cin_eff, (size_t)k, (size_t)k};
    c->w = arena_add(a, n, rank3 ? 3 : 4, d4);
    name2(n, sizeof n, name, "bias");
    size_t d1[1] = {(size_t)cout};
    c->b = arena_add(a, n, 1, d1);
}

void conv_reset(nn_conv *c, nn_arena *a, ts_rng *r, int zero) {
    size_t fan_in = (size_t)(c->cross ? 3 * c->cin : c->cin) * c->k * c->k, nw = fan_in * c->cout;
    double bound = zero ? 0 : 1.0 / sqrt((double)fan_in);
    arena_init_uniform(a, c->w, nw, bound, r);
    arena_init_uniform(a, c->b, (size_t)c->cout, bound, r);
}

/* The cross-plane conv runs the plane's own C channels through the GEMM
 * conv (the first C channels of its 3C-channel weight) and adds the share
 * of the two aggregated blocks as 1-D convolutions of their mean vectors:
 * a third of the work and none of the memory of building the aggregate. */
static const unsigned char *cross_along(unsigned char along[3 * 2]) {
    for (int P = 0; P < 3; P++)
        for (int s = 0; s < 2; s++) along[2 * P + s] = (unsigned char)crossplane_along_rows(P, s);
    return along;
}

/* Measured 2026-12-25: the demo's cross-plane model keeps 31 MB at its batch
 * of 4 triplanes (109 MB at the benchmark's 16); config B would keep 500 MB,
 * and its peak is within 40-70 MB of PyTorch's. */
size_t nn_conv_keep_budget = (size_t)32 << 20;
static _Atomic size_t keep_total; /* bytes of every conv's keep buffer */
size_t nn_conv_kept_bytes(void) { return keep_total; }

/* the keep buffer for this forward, or NULL: none applies, the model is
 * not trained (no weight gradients), or growing it would pass the budget */
static float *conv_keep(nn_conv *c, const nn_arena *a, const conv_dims *d) {
    size_t n = conv2d_keep_size(d);
    c->kept = 0;
    if (!n || a->input_grads_only || !a->grads) return NULL;
    if (n > c->keep.cap) {
        size_t have = c->keep.cap * sizeof(float), want = n * sizeof(float);
        if (keep_total - have + want > nn_conv_keep_budget) return NULL;
        buf_get(&c->keep, n); /* first: it does not return when memory runs out */
        keep_total += want - have;
    }
    c->kept = 1;
    return c->keep.d;
}

t4 conv_fwd(nn_conv *c, const nn_arena *a, t4 x) {
    c->x = x;
    conv_dims d = conv_dims_make(x.n, x.c, x.h, x.w, c->cout, c->k, c->stride, c->pad);
    t4 y = {NULL, x.n, c->cout, d.Ho, d.Wo};
    y.d = buf_get(&c->out, t4_len(y));
    float *keep = conv_keep(c, a, &d);
    if (!c->cross) {
        conv2d_forward_keep(y.d, x.d, arena_p(a, c->w), x.c * c->k * c->k, arena_p(a, c->b), &d, nn_workspace(conv2d_scratch_size(&d)), keep);
        return y;
    }
    int ldw = 3 * x.c * 9;
    const float *w = arena_p(a, c->w);
    size_t ns = conv2d_scratch_size(&d), nb = conv3_broadcast_scratch(x.n, x.c, x.h, c->cout);
    float *scratch = nn_workspace(ns > nb ? ns : nb), *m = buf_get(&c->means, (size_t)x.n * 2 * x.c * x.h);
    conv2d_forward_keep(y.d, x.d, w, ldw, arena_p(a, c->b), &d, scratch, keep);
    crossplane_means(m, x.d, x.n / 3, x.c, x.h);
    bconv_dims bd = {x.n, 2, x.c, x.h, c->cout, c->stride, c->pad, d.Ho, d.Wo, cross_along((unsigned char[6]){0}), 3, ldw};
    conv3_broadcast_forward(y.d, m, w + x.c * 9, &bd, scratch);
    return y;
}

t4 conv_bwd(nn_conv *c, nn_arena *a, t4 dy) { return conv_bwd_into(c, a, dy, &c->dx); }

t4 conv_bwd_into(nn_conv *c, nn_arena *a, t4 dy, nn_buf *into) {
    t4 x = c->x, dx = x;
    conv_dims d = conv_dims_make(x.n, x.c, x.h, x.w, c->cout, c->k, c->stride, c->pad);
    dx.d = buf_zero(into, t4_len(x));
    const float *w = arena_p(a, c->w);
    float *dw = arena_g(a, c->w);
    const float *kept = c->kept ? c->keep.d : NULL; /* d is the forward's: c->x */
    if (!c->cross) {
        conv2d_backward_keep(dx.d, dw, arena_g(a, c->b), dy.d, x.d, w, x.c * c->k * c->k, &d, nn_workspace(conv2d_scratch_size(&d)), kept);
        return dx;
    }
    int ldw = 3 * x.c * 9;
    size_t ns = conv2d_scratch_size(&d), nb = conv3_broadcast_scratch(x.n, x.c, x.h, c->cout);
    float *scratch = nn_workspace(ns > nb ? ns : nb), *dm = buf_zero(&c->dmeans, (size_t)x.n * 2 * x.c * x.h);
    conv2d_backward_keep(dx.d, dw, arena_g(a, c->b), dy.d, x.d, w, ldw, &d, scratch, kept);
    bconv_dims bd = {x.n, 2, x.c, x.h, c->cout, c->stride, c->pad, d.Ho, d.Wo, cross_along((unsigned char[6]){0}), 3, ldw};
    conv3_broadcast_backward(dm, dw ? dw + x.c * 9 : NULL, dy.d, c->means.d, w + x.c * 9, &bd, scratch);
    crossplane_means_backward(dx.d, dm, x.n / 3, x.c, x.h);
    return dx;
}

void conv_free(nn_conv *c) {
    keep_total -= c->keep.cap * sizeof(float);
    buf_free(&c->means), buf_free(&c->dmeans), buf_free(&c->out), buf_free(&c->dx), buf_free(&c->keep);
    c->kept = 0;
}

/* ------------------------------------------------------------ group norm */

void gn_init(nn_gn *g, nn_arena *a, const char *name, int c) {
    memset(g, 0, sizeof *g);
    g->c = c, g->groups = GN_GROUPS;
    char n[128];
    size_t d1[1] = {(size_t)c};
    name2(n, sizeof n, name, "weight");
    g->g = arena_add(a, n, 1, d1);
    name2(n, sizeof n, name, "bias");
    g->b = arena_add(a, n, 1, d1);
}

void gn_reset(nn_gn *g, nn_arena *a) {
    for (int i = 0; i < g->c; i++) arena_p(a, g->g)[i] = 1.0f, arena_p(a, g->b)[i] = 0.0f;
}

t4 gn_fwd(nn_gn *g, const nn_arena *a, t4 x) {
    g->x = x;
    t4 y = x;
    y.d = buf_get(&g->out, t4_len(x));
    float *mean = buf_get(&g->mean, (size_t)x.n * g->groups), *rstd = buf_get(&g->rstd, (size_t)x.n * g->groups);
    groupnorm_forward(y.d, mean, rstd, x.d, arena_p(a, g->g), arena_p(a, g->b), x.n, x.c, x.h * x.w, g->groups, GN_EPS);
    return y;
}

t4 gn_bwd_into(nn_gn *g, nn_arena *a, t4 dy, nn_buf *into) {
    t4 dx = g->x;
    dx.d = buf_zero(into, t4_len(dx));
    groupnorm_backward(dx.d, arena_g(a, g->g), arena_g(a, g->b), dy.d, g->x.d, g->mean.d, g->rstd.d, arena_p(a, g->g), g->x.n, g->x.c,
                       g->x.h * g->x.w, g->groups);
    return dx;
}

void gn_free(nn_gn *g) { buf_free(&g->out), buf_free(&g->mean), buf_free(&g->rstd); }

t4 gn_silu_fwd(nn_gn *g, nn_silu *s, const nn_arena *a, t4 x, const float *mod, int mod_ld, int planes) {
    g->x = x;
    size_t n = t4_len(x);
    float *y = buf_get(&g->out, n), *mean = buf_get(&g->mean, (size_t)x.n * g->groups), *rstd = buf_get(&g->rstd, (size_t)x.n * g->groups);
    t4 act = x;
    act.d = buf_get(&s->out, n);
    groupnorm_silu_forward(act.d, y, mean, rstd, x.d, arena_p(a, g->g), arena_p(a, g->b), mod, mod_ld, planes, x.n, x.c, x.h * x.w, g->groups,
                           GN_EPS);
    return act;
}

t4 gn_silu_bwd_into(nn_gn *g, nn_arena *a, t4 d, const float *mod, int mod_ld, int planes, float *dmod, nn_buf *into) {
    t4 dx = g->x;
    dx.d = buf_zero(into, t4_len(dx));
    groupnorm_silu_backward(dx.d, arena_g(a, g->g), arena_g(a, g->b), dmod, d.d, g->x.d, g->out.d, g->mean.d, g->rstd.d, arena_p(a, g->g), mod,
                            mod_ld, planes, g->x.n, g->x.c, g->x.h * g->x.w, g->groups);
    return dx;
}

/* ---------------------------------------------------------------- linear */

void linear_init(nn_linear *l, nn_arena *a, const char *name, int in, int out) {
    memset(l, 0, sizeof *l);
    l->in = in, l->out_f = out;
    char n[128];
    size_t d2[2] = {(size_t)out, (size_t)in}, d1[1] = {(size_t)out};
    name2(n, sizeof n, name, "weight");
    l->w = arena_add(a, n, 2, d2);
    name2(n, sizeof n, name, "bias");
    l->b = arena_add(a, n, 1, d1);
}

void linear_reset(nn_linear *l, nn_arena *a, ts_rng *r) {
    double bound = 1.0 / sqrt((double)l->in);
    arena_init_uniform(a, l->w, (size_t)l->in * l->out_f, bound, r);
    arena_init_uniform(a, l->b, (size_t)l->out_f, bound, r);
}

float *linear_fwd(nn_linear *l, const nn_arena *a, const float *x, int n) {
    l->x = x, l->n = n;
    float *y = buf_get(&l->out, (size_t)n * l->out_f);
    linear_forward(y, x, arena_p(a, l->w), arena_p(a, l->b), n, l->in, l->out_f);
    return y;
}

float *linear_bwd(nn_linear *l, nn_arena *a, const float *dy) {
    float *dx = buf_zero(&l->dx, (size_t)l->n * l->in);
    linear_backward(dx, arena_g(a, l->w), arena_g(a, l->b), dy, l->x, arena_p(a, l->w), l->n, l->in, l->out_f);
    return dx;
}

void linear_free(nn_linear *l) { buf_free(&l->out), buf_free(&l->dx); }

/* ------------------------------------------------------------------ SiLU */

float *silu_fwd(nn_silu *s, const float *x, size_t n) {
    s->x = x, s->n = n;
    float *y = buf_get(&s->out, n);
    silu_forward(y, x, n);
    return y;
}

float *silu_bwd(nn_silu *s, const float *dy) {
    float *dx = buf_zero(&s->dx, s->n);
    silu_backward(dx, dy, s->x, s->n);
    return dx;
}

void silu_free(nn_silu *s) { buf_free(&s->out), buf_free(&s->dx); }

/* The gradients inside a block's backward pass are dead when it returns:
 * one set per thread serves every block, as PyTorch frees them after use,
 * instead of one set per block. */
static _Thread_local nn_buf inner_grad[3];

void layer_grads_free(void) { buf_free(&inner_grad[0]), buf_free(&inner_grad[1]), buf_free(&inner_grad[2]); }

/* -------------------------------------------------------------- resample */

void resample_init(nn_resample *s, nn_arena *a, const char *name, int c, int up, int use_conv, int cross) {
    memset(s, 0, sizeof *s);
    s->up = up, s->use_conv = use_conv, s->c = c;
    char n[128];
    name2(n, sizeof n, name, up ? "conv" : "op");
    if (use_conv) conv_init(&s->conv, a, n, c, c, 3, up ? 1 : 2, cross, 0);
}

void resample_reset(nn_resample *s, nn_arena *a, ts_rng *r) {
    if (s->use_conv) conv_reset(&s->conv, a, r, 0);
}

/* the parameter-free part: nearest 2x up or 2x average down */
static t4 updown_fwd(nn_buf *out, t4 x, int up) {
    t4 y = {NULL, x.n, x.c, up ? 2 * x.h : x.h / 2, up ? 2 * x.w : x.w / 2};
    y.d = buf_get(out, t4_len(y));
    if (up) upsample2x_forward(y.d, x.d, x.n * x.c, x.h, x.w);
    else avgpool2x_forward(y.d, x.d, x.n * x.c, x.h, x.w);
    return y;
}

static t4 updown_bwd(nn_buf *dxb, t4 x, t4 dy, int up) {
    t4 dx = x;
    dx.d = buf_zero(dxb, t4_len(x));
    if (up) upsample2x_backward(dx.d, dy.d, x.n * x.c, x.h, x.w);
    else avgpool2x_backward(dx.d, dy.d, x.n * x.c, x.h, x.w);
    return dx;
}

t4 resample_fwd(nn_resample *s, const nn_arena *a, t4 x) {
    s->x = x;
    if (s->up) {
        t4 m = updown_fwd(&s->mid, x, 1);
        return s->use_conv ? conv_fwd(&s->conv, a, m) : m;
    }
    return s->use_conv ? conv_fwd(&s->conv, a, x) : updown_fwd(&s->out, x, 0);
}

t4 resample_bwd(nn_resample *s, nn_arena *a, t4 dy, nn_buf *into) {
    if (s->up) {
        t4 dm = s->use_conv ? conv_bwd_into(&s->conv, a, dy, &inner_grad[0]) : dy;
        return updown_bwd(into, s->x, dm, 1);
    }
    return s->use_conv ? conv_bwd_into(&s->conv, a, dy, into) : updown_bwd(into, s->x, dy, 0);
}

void resample_free(nn_resample *s) {
    conv_free(&s->conv);
    buf_free(&s->out), buf_free(&s->mid);
}

/* -------------------------------------------------------------- ResBlock */

void resblock_init(nn_resblock *r, nn_arena *a, const char *name, int cin, int cout, int emb_dim, int updown, int scale_shift,
                   float dropout, int cross) {
    memset(r, 0, sizeof *r);
    r->cin = cin, r->cout = cout, r->updown = updown, r->scale_shift = scale_shift, r->dropout = dropout, r->planes = cross ? 3 : 1;
    char n[160];
    snprintf(n, sizeof n, "%s.in_layers.0", name);
    gn_init(&r->in_norm, a, n, cin);
    snprintf(n, sizeof n, "%s.in_layers.2", name);
    conv_init(&r->in_conv, a, n, cin, cout, 3, 1, cross, 0);
    snprintf(n, sizeof n, "%s.emb_layers.1", name);
    linear_init(&r->emb_lin, a, n, emb_dim, scale_shift ? 2 * cout : cout);
    snprintf(n, sizeof n, "%s.out_layers.0", name);
    gn_init(&r->out_norm, a, n, cout);
    snprintf(n, sizeof n, "%s.out_layers.3", name);
    conv_init(&r->out_conv, a, n, cout, cout, 3, 1, cross, 0);
    r->has_skip = cin != cout;
    snprintf(n, sizeof n, "%s.skip_connection", name);
    if (r->has_skip) conv_init(&r->skip, a, n, cin, cout, 1, 1, 0, 0);
}

void resblock_reset(nn_resblock *r, nn_arena *a, ts_rng *rng) {
    gn_reset(&r->in_norm, a);
    conv_reset(&r->in_conv, a, rng, 0);
    linear_reset(&r->emb_lin, a, rng);
    gn_reset(&r->out_norm, a);
    conv_reset(&r->out_conv, a, rng, 1); /* zero_module */
    if (r->has_skip) conv_reset(&r->skip, a, rng, 0);
}

t4 resblock_fwd(nn_resblock *r, const nn_arena *a, t4 x, const float *emb, ts_rng *rng) {
    r->x = x;
    int B = x.n / r->planes;
    t4 h = gn_silu_fwd(&r->in_norm, &r->in_act, a, x, NULL, 0, 1);
    t4 xs = x;
    if (r->updown) {
        h = updown_fwd(&r->h_upd, h, r->updown > 0);
        xs = updown_fwd(&r->x_upd, x, r->updown > 0);
    }
    h = conv_fwd(&r->in_conv, a, h);
    const float *ea = silu_fwd(&r->emb_act, emb, (size_t)B * r->emb_lin.in);
    r->emb_out = linear_fwd(&r->emb_lin, a, ea, B);
    size_t S = (size_t)h.h * h.w;
    int E = r->emb_lin.out_f;
    t4 act;
    if (r->scale_shift) {
        act = gn_silu_fwd(&r->out_norm, &r->out_act, a, h, r->emb_out, E, r->planes);
    } else {
        t4 hp = h;
        hp.d = buf_get(&r->h_mod, t4_len(h));
#pragma omp parallel for collapse(2) schedule(static) if (t4_len(h) > 4 * NN_GRAIN)
        for (int i = 0; i < h.n; i++)
            for (int c = 0; c < h.c; c++) {
                float e = r->emb_out[(size_t)(i / r->planes) * E + c];
                const float *src = h.d + ((size_t)i * h.c + c) * S;
                float *dst = hp.d + ((size_t)i * h.c + c) * S;
                for (size_t k = 0; k < S; k++) dst[k] = src[k] + e;
            }
        act = gn_silu_fwd(&r->out_norm, &r->out_act, a, hp, NULL, 0, 1);
    }
    if (rng && r->dropout > 0) {
        size_t n = t4_len(act);
        float *m = buf_get(&r->mask, n), *o = buf_get(&r->h_drop, n), keep = 1.0f / (1.0f - r->dropout);
        for (size_t k = 0; k < n; k++) {
            m[k] = rng_uniform(rng) < r->dropout ? 0.0f : keep;
            o[k] = act.d[k] * m[k];
        }
        act.d = o;
    } else {
        buf_free(&r->mask);
    }
    t4 h3 = conv_fwd(&r->out_conv, a, act);
    t4 sk = r->has_skip ? conv_fwd(&r->skip, a, xs) : xs;
    /* into out_conv's output, which its backward pass does not read */
    size_t n3 = t4_len(h3);
#pragma omp parallel for schedule(static) if (n3 > 2 * NN_GRAIN)
    for (size_t k = 0; k < n3; k++) h3.d[k] += sk.d[k];
    return h3;
}

t4 resblock_bwd(nn_resblock *r, nn_arena *a, t4 dy, float *demb_acc, nn_buf *into) {
    int B = r->x.n / r->planes, E = r->emb_lin.out_f;
    t4 d = conv_bwd_into(&r->out_conv, a, dy, &inner_grad[0]);
    if (r->mask.d)
        for (size_t k = 0; k < t4_len(d); k++) d.d[k] *= r->mask.d[k];
    float *de = buf_zero(&r->demb, (size_t)B * E);
    t4 dh2;
    /* d is out_conv's or the mask's gradient buffer, read only here */
    if (r->scale_shift) {
        dh2 = gn_silu_bwd_into(&r->out_norm, a, d, r->emb_out, E, r->planes, de, &inner_grad[2]);
    } else {
        dh2 = gn_silu_bwd_into(&r->out_norm, a, d, NULL, 0, 1, NULL, &inner_grad[2]);
        size_t S = (size_t)dh2.h * dh2.w;
        for (int i = 0; i < dh2.n; i++)
            for (int c = 0; c < dh2.c; c++) {
                const float *g = dh2.d + ((size_t)i * dh2.c + c) * S;
                double s = 0;
                for (size_t k = 0; k < S; k++) s += g[k];
                de[(size_t)(i / r->planes) * E + c] += (float)s;
            }
    }
    float *dea = linear_bwd(&r->emb_lin, a, de);
    float *demb = silu_bwd(&r->emb_act, dea);
    for (size_t k = 0; k < (size_t)B * r->emb_lin.in; k++) demb_acc[k] += demb[k];
    t4 dh = conv_bwd_into(&r->in_conv, a, dh2, &inner_grad[0]); /* d is consumed by now */
    t4 xin = r->x;
    if (r->updown) {
        t4 hin = {r->in_act.out.d, xin.n, xin.c, xin.h, xin.w};
        dh = updown_bwd(&inner_grad[1], hin, dh, r->updown > 0);
    }
    t4 dx = gn_silu_bwd_into(&r->in_norm, a, dh, NULL, 0, 1, NULL, into); /* dh: in_conv's or the resampling's gradient buffer */
    /* the skip path, dy read again: dh2's buffer is free, then the first one */
    t4 dx_skip = r->has_skip ? conv_bwd_into(&r->skip, a, dy, &inner_grad[2]) : dy;
    if (r->updown) dx_skip = updown_bwd(&inner_grad[0], xin, dx_skip, r->updown > 0);
    size_t nx = t4_len(dx);
#pragma omp parallel for schedule(static) if (nx > 2 * NN_GRAIN)
    for (size_t k = 0; k < nx; k++) dx.d[k] += dx_skip.d[k];
    return dx;
}

void resblock_free(nn_resblock *r) {
    gn_free(&r->in_norm), silu_free(&r->in_act), conv_free(&r->in_conv), silu_free(&r->emb_act), linear_free(&r->emb_lin);
    gn_free(&r->out_norm), silu_free(&r->out_act), conv_free(&r->out_conv), conv_free(&r->skip);
    buf_free(&r->h_upd), buf_free(&r->x_upd), buf_free(&r->h_mod), buf_free(&r->h_drop), buf_free(&r->mask);
    buf_free(&r->demb);
}

/* ------------------------------------------------------------- attention */

void attn_init(nn_attn *t, nn_arena *a, const char *name, int c, int heads) {
    memset(t, 0, sizeof *t);
    t->c = c, t->heads = heads;
    char n[160];
    snprintf(n, sizeof n, "%s.norm", name);
    gn_init(&t->norm, a, n, c);
    snprintf(n, sizeof n, "%s.qkv", name);
    conv_init(&t->qkv, a, n, c, 3 * c, 1, 1, 0, 1);
    snprintf(n, sizeof n, "%s.proj_out", name);
    conv_init(&t->proj, a, n, c, c, 1, 1, 0, 1);
}

void attn_reset(nn_attn *t, nn_arena *a, ts_rng *r) {
    gn_reset(&t->norm, a);
    conv_reset(&t->qkv, a, r, 0);
    conv_reset(&t->proj, a, r, 1); /* zero_module */
}

t4 attn_fwd(nn_attn *t, const nn_arena *a, t4 x) {
    t->x = x;
    int T = x.h * x.w, ch = t->c / t->heads;
    t4 h = gn_fwd(&t->norm, a, x);
    t4 q = conv_fwd(&t->qkv, a, h);
    t4 at = {NULL, x.n, t->c, x.h, x.w};
    at.d = buf_get(&t->att, t4_len(at));
    float *ws = buf_get(&t->wsave, (size_t)x.n * t->heads * T * T);
    attention_forward(at.d, ws, q.d, x.n, t->heads, ch, T);
    t4 p = conv_fwd(&t->proj, a, at);
    t4 y = x;
    y.d = buf_get(&t->out, t4_len(x));
    for (size_t k = 0; k < t4_len(x); k++) y.d[k] = x.d[k] + p.d[k];
    return y;
}

t4 attn_bwd(nn_attn *t, nn_arena *a, t4 dy, nn_buf *into) {
    t4 x = t->x;
    int T = x.h * x.w, ch = t->c / t->heads;
    t4 dat = conv_bwd_into(&t->proj, a, dy, &inner_grad[0]);
    t4 dq = {NULL, x.n, 3 * t->c, x.h, x.w};
    dq.d = buf_zero(&inner_grad[1], t4_len(dq));
    attention_backward(dq.d, dat.d, t->qkv.out.d, t->wsave.d, x.n, t->heads, ch, T, nn_workspace(attention_scratch_size(T)));
    t4 dh = conv_bwd_into(&t->qkv, a, dq, &inner_grad[0]);
    t4 dx = gn_bwd_into(&t->norm, a, dh, into);
    size_t nx = t4_len(x);
#pragma omp parallel for schedule(static) if (nx > 2 * NN_GRAIN)
    for (size_t k = 0; k < nx; k++) dx.d[k] += dy.d[k];
    return dx;
}

void attn_free(nn_attn *t) {
    gn_free(&t->norm), conv_free(&t->qkv), conv_free(&t->proj);
    buf_free(&t->att), buf_free(&t->wsave), buf_free(&t->out);
}

/* ------------------------------------------------------- attention pool */

void attnpool_init(nn_attnpool *p, nn_arena *a, const char *name, int c, int spatial, int head_channels, int out, int planes) {
    memset(p, 0, sizeof *p);
    p->c = c, p->out_c = out, p->heads = c / head_channels, p->planes = planes, p->tokens = planes * spatial * spatial + 1;
    char n[160];
    snprintf(n, sizeof n, "%s.positional_embedding", name);
    size_t d2[2] = {(size_t)c, (size_t)p->tokens};
    p->pos = arena_add(a, n, 2, d2);
    snprintf(n, sizeof n, "%s.qkv_proj", name);
    conv_init(&p->qkv, a, n, c, 3 * c, 1, 1, 0, 1);
    snprintf(n, sizeof n, "%s.c_proj", name);
    conv_init(&p->proj, a, n, c, out, 1, 1, 0, 1);
}

void attnpool_reset(nn_attnpool *p, nn_arena *a, ts_rng *r) {
    float *pos = arena_p(a, p->pos), s = 1.0f / sqrtf((float)p->c);
    for (size_t i = 0; i < (size_t)p->c * p->tokens; i++) pos[i] = (float)rng_normal(r) * s;
    conv_reset(&p->qkv, a, r, 0);
    conv_reset(&p->proj, a, r, 0);
}

/* new order [q heads | k heads | v heads] <-> legacy [head: q k v], per sample */
static void qkv_to_legacy(float *dst, const float *src, int B, int heads, int ch, int T, int back) {
    size_t blk = (size_t)ch * T;
    for (int b = 0; b < B; b++)
        for (int h = 0; h < heads; h++)
            for (int j = 0; j < 3; j++) {
                const size_t leg = ((size_t)b * 3 * heads + (size_t)h * 3 + j) * blk, neu = ((size_t)b * 3 * heads + (size_t)j * heads + h) * blk;
                if (back) memcpy(dst + neu, src + leg, blk * sizeof(float));
                else memcpy(dst + leg, src + neu, blk * sizeof(float));
            }
}

float *attnpool_fwd(nn_attnpool *p, const nn_arena *a, t4 x) {
    p->x = x;
    int B = x.n / p->planes, C = p->c, T = p->tokens, HW = x.h * x.w, ch = C / p->heads;
    t4 z = {NULL, B, C, T, 1};
    z.d = buf_get(&p->z, t4_len(z));
    const float *pos = arena_p(a, p->pos);
    for (int b = 0; b < B; b++)
        for (int c = 0; c < C; c++) {
            float *zr = z.d + ((size_t)b * C + c) * T;
            double mean = 0;
            for (int pl = 0; pl < p->planes; pl++) {
                const float *src = x.d + (((size_t)b * p->planes + pl) * C + c) * HW;
                for (int s = 0; s < HW; s++) { zr[1 + pl * HW + s] = src[s]; mean += src[s]; }
            }
            zr[0] = (float)(mean / (T - 1));
            for (int t = 0; t < T; t++) zr[t] += pos[(size_t)c * T + t];
        }
    t4 q = conv_fwd(&p->qkv, a, z);
    float *leg = buf_get(&p->legacy, t4_len(q));
    qkv_to_legacy(leg, q.d, B, p->heads, ch, T, 0);
    t4 at = {NULL, B, C, T, 1};
    at.d = buf_get(&p->att, t4_len(at));
    attention_forward(at.d, buf_get(&p->wsave, (size_t)B * p->heads * T * T), leg, B, p->heads, ch, T);
    t4 o = conv_fwd(&p->proj, a, at);
    float *logits = buf_get(&p->logits, (size_t)B * p->out_c);
    for (int b = 0; b < B; b++)
        for (int k = 0; k < p->out_c; k++) logits[(size_t)b * p->out_c + k] = o.d[((size_t)b * p->out_c + k) * T];
    return logits;
}

t4 attnpool_bwd(nn_attnpool *p, nn_arena *a, const float *dlogits) {
    t4 x = p->x;
    int B = x.n / p->planes, C = p->c, T = p->tokens, HW = x.h * x.w, ch = C / p->heads;
    t4 dpo = {NULL, B, p->out_c, T, 1};
    dpo.d = buf_zero(&p->dproj, t4_len(dpo));
    for (int b = 0; b < B; b++)
        for (int k = 0; k < p->out_c; k++) dpo.d[((size_t)b * p->out_c + k) * T] = dlogits[(size_t)b * p->out_c + k];
    t4 dat = conv_bwd(&p->proj, a, dpo);
    size_t nq = (size_t)B * 3 * C * T;
    float *dleg = buf_zero(&p->dleg, nq);
    attention_backward(dleg, dat.d, p->legacy.d, p->wsave.d, B, p->heads, ch, T, nn_workspace(attention_scratch_size(T)));
    t4 dq = {NULL, B, 3 * C, T, 1};
    dq.d = buf_get(&p->dqkv, nq);
    qkv_to_legacy(dq.d, dleg, B, p->heads, ch, T, 1);
    t4 dz = conv_bwd(&p->qkv, a, dq);
    float *dpos = arena_g(a, p->pos);
    t4 dx = x;
    dx.d = buf_get(&p->dx, t4_len(x));
    for (int b = 0; b < B; b++)
        for (int c = 0; c < C; c++) {
            const float *g = dz.d + ((size_t)b * C + c) * T;
            if (dpos)
                for (int t = 0; t < T; t++) dpos[(size_t)c * T + t] += g[t];
            float gm = g[0] / (float)(T - 1);
            for (int pl = 0; pl < p->planes; pl++) {
                float *dst = dx.d + (((size_t)b * p->planes + pl) * C + c) * HW;
                for (int s = 0; s < HW; s++) dst[s] = g[1 + pl * HW + s] + gm;
            }
        }
    return dx;
}

void attnpool_free(nn_attnpool *p) {
    conv_free(&p->qkv), conv_free(&p->proj);
    buf_free(&p->z), buf_free(&p->legacy), buf_free(&p->att), buf_free(&p->wsave), buf_free(&p->dproj);
    buf_free(&p->dleg), buf_free(&p->dqkv), buf_free(&p->dz), buf_free(&p->dx), buf_free(&p->logits);
}
