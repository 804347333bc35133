#include "nn/mlp.h"

#include <float.h>
#include <string.h>

#include "nn/ops.h"
#include "nn/triplane.h"

static void relu_inplace_copy(float *dst, const float *src, size_t n) { relu_forward(dst, src, n); }

int pointnet_build(pointnet *p, const int mlp[3], const int fc[2], int classes, uint64_t seed, ts_err *err) {
    memset(p, 0, sizeof *p);
    memcpy(p->mlp, mlp, sizeof p->mlp);
    memcpy(p->fc, fc, sizeof p->fc);
    p->classes = classes;
    arena_init(&p->arena);
    const char *mn[3] = {"mlp1", "mlp2", "mlp3"}, *fn[3] = {"fc1", "fc2", "fc3"};
    int in = 3;
    for (int i = 0; i < 3; i++) linear_init(&p->l[i], &p->arena, mn[i], in, mlp[i]), in = mlp[i];
    for (int i = 0; i < 3; i++) {
        int out = i < 2 ? fc[i] : classes;
        linear_init(&p->f[i], &p->arena, fn[i], in, out);
        in = out;
    }
    int rc = arena_alloc(&p->arena, err);
    if (rc) return rc;
    ts_rng r;
    rng_seed(&r, seed);
    for (int i = 0; i < 3; i++) linear_reset(&p->l[i], &p->arena, &r), linear_reset(&p->f[i], &p->arena, &r);
    return TS_OK;
}

void pointnet_free(pointnet *p) {
    for (int i = 0; i < 3; i++) linear_free(&p->l[i]), linear_free(&p->f[i]);
    for (int i = 0; i < 5; i++) buf_free(&p->h[i]), buf_free(&p->dh[i]);
    buf_free(&p->pooled), buf_free(&p->dpooled), buf_free(&p->argmax);
    arena_free(&p->arena);
}

static float *pointnet_forward_pass(pointnet *p, const float *pts, int B, int N) {
    p->B = B, p->N = N;
    const nn_arena *a = &p->arena;
    int rows = B * N;
    float *x = linear_fwd(&p->l[0], a, pts, rows);
    float *r0 = buf_get(&p->h[0], (size_t)rows * p->mlp[0]);
    relu_inplace_copy(r0, x, (size_t)rows * p->mlp[0]);
    x = linear_fwd(&p->l[1], a, r0, rows);
    float *r1 = buf_get(&p->h[1], (size_t)rows * p->mlp[1]);
    relu_inplace_copy(r1, x, (size_t)rows * p->mlp[1]);
    x = linear_fwd(&p->l[2], a, r1, rows); /* [B*N][mlp2], no ReLU before the pool */
    int C = p->mlp[2];
    float *g = buf_get(&p->pooled, (size_t)B * C), *am = buf_get(&p->argmax, (size_t)B * C);
    for (int b = 0; b < B; b++)
        for (int c = 0; c < C; c++) {
            int best = 0;
            float v = x[((size_t)b * N) * C + c];
            for (int n = 1; n < N; n++) {
                float w = x[((size_t)b * N + n) * C + c];
                if (w > v) v = w, best = n; /* the first maximum, as PyTorch */
            }
            g[(size_t)b * C + c] = v;
            am[(size_t)b * C + c] = (float)best;
        }
    x = linear_fwd(&p->f[0], a, g, B);
    float *r2 = buf_get(&p->h[2], (size_t)B * p->fc[0]);
    relu_inplace_copy(r2, x, (size_t)B * p->fc[0]);
    x = linear_fwd(&p->f[1], a, r2, B);
    float *r3 = buf_get(&p->h[3], (size_t)B * p->fc[1]);
    relu_inplace_copy(r3, x, (size_t)B * p->fc[1]);
    p->hidden = r3;
    return linear_fwd(&p->f[2], a, r3, B);
}

static void pointnet_backward_pass(pointnet *p, const float *dlogits) {
    nn_arena *a = &p->arena;
    int B = p->B, N = p->N, rows = B * N, C = p->mlp[2];
    float *d = linear_bwd(&p->f[2], a, dlogits);
    float *t = buf_zero(&p->dh[3], (size_t)B * p->fc[1]);
    relu_backward(t, d, p->f[1].out.d, (size_t)B * p->fc[1]);
    d = linear_bwd(&p->f[1], a, t);
    t = buf_zero(&p->dh[2], (size_t)B * p->fc[0]);
    relu_backward(t, d, p->f[0].out.d, (size_t)B * p->fc[0]);
    float *dg = linear_bwd(&p->f[0], a, t);
    float *dx = buf_zero(&p->dh[4], (size_t)rows * C);
    for (int b = 0; b < B; b++)
        for (int c = 0; c < C; c++) dx[((size_t)b * N + (int)p->argmax.d[(size_t)b * C + c]) * C + c] += dg[(size_t)b * C + c];
    d = linear_bwd(&p->l[2], a, dx);
    t = buf_zero(&p->dh[1], (size_t)rows * p->mlp[1]);
    relu_backward(t, d, p->l[1].out.d, (size_t)rows * p->mlp[1]);
    d = linear_bwd(&p->l[1], a, t);
    t = buf_zero(&p->dh[0], (size_t)rows * p->mlp[0]);
    relu_backward(t, d, p->l[0].out.d, (size_t)rows * p->mlp[0]);
    linear_bwd(&p->l[0], a, t);
}

float *pointnet_forward(pointnet *p, const float *pts, int B, int N) {
    NN_GUARD(NULL);
    float *logits = pointnet_forward_pass(p, pts, B, N);
    NN_UNGUARD();
    return logits;
}

int pointnet_backward(pointnet *p, const float *dlogits) {
    NN_GUARD(-1);
    pointnet_backward_pass(p, dlogits);
    NN_UNGUARD();
    return 0;
}

/* ---------------------------------------------------------------- decoder */

void decoder_register(decoder *d, nn_arena *a, int C, int R, int M, int hidden) {
    memset(d, 0, sizeof *d);
    d->C = C, d->R = R, d->M = M, d->hidden = hidden, d->a = a;
    size_t bd[2] = {(size_t)C, (size_t)M};
    d->basis = arena_add(a, "fourier.basis", 2, bd);
    const char *names[4] = {"fc1", "fc2", "fc3", "out"};
    int in = 2 * M;
    for (int i = 0; i < 4; i++) {
        int out = i < 3 ? hidden : 1;
        linear_init(&d->l[i], a, names[i], in, out);
        in = out;
    }
}

void decoder_reset(decoder *d, uint64_t seed) {
    ts_rng r;
    rng_seed(&r, seed);
    float *B = arena_p(d->a, d->basis);
    for (size_t i = 0; i < (size_t)d->C * d->M; i++) B[i] = (float)rng_normal(&r); /* scale 1 */
    for (int i = 0; i < 4; i++) linear_reset(&d->l[i], d->a, &r);
}

int decoder_build(decoder *d, int C, int R, int M, int hidden, uint64_t seed, ts_err *err) {
    nn_arena tmp;
    arena_init(&tmp);
    decoder_register(d, &tmp, C, R, M, hidden);
    d->own = tmp;
    d->a = &d->own;
    int rc = arena_alloc(d->a, err);
    if (!rc) decoder_reset(d, seed);
    return rc;
}

void decoder_view(decoder *dst, const decoder *src) {
    memset(dst, 0, sizeof *dst);
    dst->C = src->C, dst->R = src->R, dst->M = src->M, dst->hidden = src->hidden, dst->a = src->a, dst->basis = src->basis;
    dst->frozen = src->frozen;
    for (int i = 0; i < 4; i++) {
        dst->l[i].w = src->l[i].w, dst->l[i].b = src->l[i].b, dst->l[i].in = src->l[i].in, dst->l[i].out_f = src->l[i].out_f;
    }
}

void decoder_free(decoder *d) {
    for (int i = 0; i < 4; i++) linear_free(&d->l[i]);
    buf_free(&d->feat), buf_free(&d->four), buf_free(&d->dfeat), buf_free(&d->dh);
    for (int i = 0; i < 3; i++) buf_free(&d->a1[i]);
    if (d->a == &d->own) arena_free(&d->own);
}

static float *decoder_forward_pass(decoder *d, const float *planes, const float *pts, size_t N) {
    const nn_arena *a = d->a;
    d->planes = planes, d->pts = pts, d->N = N;
    float *f = buf_get(&d->feat, N * d->C);
    triplane_sample_forward(f, planes, d->C, d->R, pts, N);
    float *ff = buf_get(&d->four, N * 2 * d->M);
    fourier_forward(ff, f, arena_p(a, d->basis), N, d->C, d->M);
    const float *x = ff;
    for (int i = 0; i < 3; i++) {
        float *h = linear_fwd(&d->l[i], a, x, (int)N);
        float *r = buf_get(&d->a1[i], N * d->hidden);
        relu_forward(r, h, N * d->hidden);
        x = r;
    }
    return linear_fwd(&d->l[3], a, x, (int)N);
}

/* a linear layer's backward, with or without its weight gradients */
static float *lin_back(decoder *d, nn_linear *l, const float *dy) {
    if (!d->frozen) return linear_bwd(l, d->a, dy);
    float *dx = buf_zero(&l->dx, (size_t)l->n * l->in);
    linear_backward(dx, NULL, NULL, dy, l->x, arena_p(d->a, l->w), l->n, l->in, l->out_f);
    return dx;
}

static void decoder_backward_pass(decoder *d, const float *dout, float *dplanes) {
    size_t N = d->N;
    float *g = lin_back(d, &d->l[3], dout);
    for (int i = 2; i >= 0; i--) {
        float *t = buf_zero(&d->dh, N * d->hidden);
        relu_backward(t, g, d->l[i].out.d, N * d->hidden);
        g = lin_back(d, &d->l[i], t);
    }
    if (!dplanes) return;
    float *df = buf_zero(&d->dfeat, N * d->C);
    fourier_backward(df, g, d->four.d, arena_p(d->a, d->basis), N, d->C, d->M);
    triplane_sample_backward(dplanes, df, d->C, d->R, d->pts, N);
}

float *decoder_forward(decoder *d, const float *planes, const float *pts, size_t N) {
    NN_GUARD(NULL);
    float *out = decoder_forward_pass(d, planes, pts, N);
    NN_UNGUARD();
    return out;
}

int decoder_backward(decoder *d, const float *dout, float *dplanes) {
    NN_GUARD(-1);
    decoder_backward_pass(d, dout, dplanes);
    NN_UNGUARD();
    return 0;
}
