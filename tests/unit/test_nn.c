/* The NN kernels against PyTorch (fixtures from tests/reference/
 * make_fixtures.py in tests/data/nn/ops.h5) and against central finite
 * differences of L = sum(out * dout), for every input and parameter. Each
 * comparison prints its normalized error: max |ours - ref| / max |ref|.
 * Gradients are checked on buffers that already hold a value, so a
 * backward that overwrites instead of accumulating fails. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/isa.h"
#include "core/rng.h"
#include "diffusion/schedule.h"
#include "nn/gemm.h"
#include "nn/h5.h"
#include "nn/mlp.h"
#include "nn/arena.h"
#include "nn/ops.h"
#include "nn/optim.h"
#include "nn/triplane.h"
#include "nn/vmath.h"
#include "testhelp.h"

#define FIX "tests/data/nn/ops.h5"
#define OP_TOL 1e-5
#define PREFILL 0.5f

static h5file F;

static float *get(const char *grp, const char *name, size_t *n) {
    char path[256];
    snprintf(path, sizeof path, "%s/%s", grp, name);
    float *d = NULL;
    ts_err e = {0};
    if (h5_read_f32(&F, path, &d, n, NULL, NULL, &e)) {
        printf("  fixture: %s\n", e.msg);
        exit(1);
    }
    return d;
}

static int *get_i(const char *grp, const char *name) {
    char path[256];
    snprintf(path, sizeof path, "%s/%s", grp, name);
    int *d = NULL;
    ts_err e = {0};
    if (h5_read_i32(&F, path, &d, NULL, &e)) { printf("  fixture: %s\n", e.msg); exit(1); }
    return d;
}

#define nerr th_normalized_error

static void compare(const char *what, const float *got, const float *ref, size_t n, double tol) {
    char name[200];
    double e = nerr(got, ref, n);
    snprintf(name, sizeof name, "%s matches PyTorch (maxdiff %.2e)", what, e);
    CHECK(name, e <= tol, "normalized error %.3g > %.1g", e, tol);
}

/* ---- one kernel as a case: named tensors with gradients, forward, backward */
#define MAXT 4
typedef struct opcase opcase;
struct opcase {
    const char *name;
    int nt;
    const char *tname[MAXT];
    float *t[MAXT], *g[MAXT];
    size_t tn[MAXT];
    float *out, *dout;
    size_t nout;
    int dims[8];
    float *save_a, *save_b, *scratch;
    void (*fwd)(opcase *);
    void (*bwd)(opcase *);
};

static double loss_of(opcase *c) {
    c->fwd(c);
    double s = 0;
    for (size_t i = 0; i < c->nout; i++) s += (double)c->out[i] * c->dout[i];
    return s;
}

/* central finite differences of L on up to 24 coordinates of tensor i
 * against its gradient g[i] (n values): max |fd - g| / max |g| */
static double fd_error(opcase *c, int i, size_t n) {
    double worst = 0, gmax = 0;
    for (size_t k = 0; k < n; k++) gmax = th_fmax(gmax, fabs(c->g[i][k]));
    ts_rng r;
    rng_seed(&r, 99);
    size_t probes = n < 24 ? n : 24;
    for (size_t p = 0; p < probes; p++) {
        size_t k = n <= 24 ? p : (size_t)rng_int(&r, 0, (int)n - 1);
        float keep = c->t[i][k];
        double h = 1e-2 * fmax(1.0, fabs(keep));
        c->t[i][k] = (float)(keep + h);
        double lp = loss_of(c);
        c->t[i][k] = (float)(keep - h);
        double lm = loss_of(c);
        c->t[i][k] = keep;
        double fd = (lp - lm) / (2 * h);
        worst = th_fmax(worst, fabs(fd - c->g[i][k]));
    }
    return worst / (gmax > 0 ? gmax : 1);
}

/* loads the case's tensors from its fixture group, runs forward and backward,
 * compares with PyTorch, then checks the gradients by finite differences */
static void run_case(opcase *c, const char *grp, double fd_tol) {
    size_t n;
    for (int i = 0; i < c->nt; i++) {
        c->t[i] = get(grp, c->tname[i], &c->tn[i]);
        c->g[i] = malloc(c->tn[i] * sizeof(float));
        for (size_t k = 0; k < c->tn[i]; k++) c->g[i][k] = PREFILL;
    }
    float *ref_out = get(grp, "out", &c->nout);
    c->dout = get(grp, "dout", &n);
    c->out = calloc(c->nout, sizeof(float));
    c->fwd(c);
    char what[200];
    snprintf(what, sizeof what, "%s forward", c->name);
    compare(what, c->out, ref_out, c->nout, OP_TOL);
    c->bwd(c);
    for (int i = 0; i < c->nt; i++) {
        char dn[32];
        snprintf(dn, sizeof dn, "d%s", c->tname[i]);
        float *ref = get(grp, dn, &n);
        for (size_t k = 0; k < n; k++) c->g[i][k] -= PREFILL;
        snprintf(what, sizeof what, "%s backward d%s", c->name, c->tname[i]);
        compare(what, c->g[i], ref, n, OP_TOL);
        double rel = fd_error(c, i, n);
        snprintf(what, sizeof what, "%s d%s by finite differences (maxdiff %.2e)", c->name, c->tname[i], rel);
        CHECK(what, rel <= fd_tol, "normalized error %.3g > %.1g", rel, fd_tol);
        free(ref);
    }
    c->fwd(c); /* leave out consistent for callers */
    for (int i = 0; i < c->nt; i++) { free(c->t[i]); free(c->g[i]); }
    free(ref_out);
    free(c->dout);
    free(c->out);
}

/* ---- the kernels as cases */

static void lin_f(opcase *c) { linear_forward(c->out, c->t[0], c->t[1], c->t[2], c->dims[0], c->dims[1], c->dims[2]); }
static void lin_b(opcase *c) { linear_backward(c->g[0], c->g[1], c->g[2], c->dout, c->t[0], c->t[1], c->dims[0], c->dims[1], c->dims[2]); }

static conv_dims cd_of(opcase *c) { int *d = c->dims; return conv_dims_make(d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]); }
static void conv_f(opcase *c) { conv_dims d = cd_of(c); conv2d_forward(c->out, c->t[0], c->t[1], c->t[2], &d, c->scratch); }
static void conv_b(opcase *c) { conv_dims d = cd_of(c); conv2d_backward(c->g[0], c->g[1], c->g[2], c->dout, c->t[0], c->t[1], &d, c->scratch); }

static void gn_f(opcase *c) {
    int *d = c->dims;
    groupnorm_forward(c->out, c->save_a, c->save_b, c->t[0], c->t[1], c->t[2], d[0], d[1], d[2], d[3], 1e-5f);
}
static void gn_b(opcase *c) {
    int *d = c->dims;
    groupnorm_backward(c->g[0], c->g[1], c->g[2], c->dout, c->t[0], c->save_a, c->save_b, c->t[1], d[0], d[1], d[2], d[3]);
}

/* GroupNorm, scale-shift and SiLU fused: dims B, C, S, G, planes; t[3] the
 * scale-shift rows [B / planes][2C + 3] when nt is 4; scratch holds y, then
 * the copy of dout the backward overwrites */
#define GS_LD(C) (2 * (C) + 3)
static void gs_f(opcase *c) {
    int *d = c->dims;
    groupnorm_silu_forward(c->out, c->scratch, c->save_a, c->save_b, c->t[0], c->t[1], c->t[2], c->nt > 3 ? c->t[3] : NULL, GS_LD(d[1]), d[4],
                           d[0], d[1], d[2], d[3], 1e-5f);
}
static void gs_b(opcase *c) {
    int *d = c->dims;
    float *dact = c->scratch + c->nout;
    memcpy(dact, c->dout, c->nout * sizeof(float));
    groupnorm_silu_backward(c->g[0], c->g[1], c->g[2], c->nt > 3 ? c->g[3] : NULL, dact, c->t[0], c->scratch, c->save_a, c->save_b, c->t[1],
                            c->nt > 3 ? c->t[3] : NULL, GS_LD(d[1]), d[4], d[0], d[1], d[2], d[3]);
}

static void silu_f(opcase *c) { silu_forward(c->out, c->t[0], c->nout); }
static void silu_b(opcase *c) { silu_backward(c->g[0], c->dout, c->t[0], c->nout); }
static void relu_f(opcase *c) { relu_forward(c->out, c->t[0], c->nout); }
static void relu_b(opcase *c) { relu_backward(c->g[0], c->dout, c->t[0], c->nout); }
static void up_f(opcase *c) { upsample2x_forward(c->out, c->t[0], c->dims[0], c->dims[1], c->dims[2]); }
static void up_b(opcase *c) { upsample2x_backward(c->g[0], c->dout, c->dims[0], c->dims[1], c->dims[2]); }
static void pool_f(opcase *c) { avgpool2x_forward(c->out, c->t[0], c->dims[0], c->dims[1], c->dims[2]); }
static void pool_b(opcase *c) { avgpool2x_backward(c->g[0], c->dout, c->dims[0], c->dims[1], c->dims[2]); }

static void att_f(opcase *c) { int *d = c->dims; attention_forward(c->out, c->save_a, c->t[0], d[0], d[1], d[2], d[3]); }
static void att_b(opcase *c) { int *d = c->dims; attention_backward(c->g[0], c->dout, c->t[0], c->save_a, d[0], d[1], d[2], d[3], c->scratch); }

static void tri_f(opcase *c) { triplane_sample_forward(c->out, c->t[0], c->dims[0], c->dims[1], c->save_a, (size_t)c->dims[2]); }
static void tri_b(opcase *c) { triplane_sample_backward(c->g[0], c->dout, c->dims[0], c->dims[1], c->save_a, (size_t)c->dims[2]); }
static void cross_f(opcase *c) { crossplane_forward(c->out, c->t[0], c->dims[0], c->dims[1], c->dims[2]); }
static void cross_b(opcase *c) { crossplane_backward(c->g[0], c->dout, c->dims[0], c->dims[1], c->dims[2]); }
static void four_f(opcase *c) { fourier_forward(c->out, c->t[0], c->save_a, (size_t)c->dims[0], c->dims[1], c->dims[2]); }
static void four_b(opcase *c) {
    float *o = malloc(c->nout * sizeof *o);
    fourier_forward(o, c->t[0], c->save_a, (size_t)c->dims[0], c->dims[1], c->dims[2]);
    fourier_backward(c->g[0], c->dout, o, c->save_a, (size_t)c->dims[0], c->dims[1], c->dims[2]);
    free(o);
}
static void mp_f(opcase *c) { maxpool_points_forward(c->out, (int *)c->save_b, c->t[0], c->dims[0], c->dims[1], c->dims[2]); }
static void mp_b(opcase *c) { maxpool_points_backward(c->g[0], c->dout, (int *)c->save_b, c->dims[0], c->dims[1], c->dims[2]); }

/* a case whose dims (and constants, as save_a) come from its fixture group */
static void fixture_case(opcase c, const char *grp, const char *constant, double fd_tol) {
    int *dims = get_i(grp, "dims");
    memcpy(c.dims, dims, 3 * sizeof(int));
    size_t n;
    if (constant) c.save_a = get(grp, constant, &n);
    c.save_b = malloc(4096);
    run_case(&c, grp, fd_tol);
    free(c.save_a), free(c.save_b), free(dims);
}

static void conv_case(const char *grp) {
    int *dims = get_i(grp, "dims");
    opcase c = {.name = grp, .nt = 3, .tname = {"x", "w", "b"}, .fwd = conv_f, .bwd = conv_b};
    memcpy(c.dims, dims, 8 * sizeof(int));
    conv_dims d = cd_of(&c);
    c.scratch = malloc((conv2d_scratch_size(&d) + 1) * sizeof(float));
    run_case(&c, grp, 2e-2);
    free(c.scratch);
    free(dims);
}

static void loss_cases(void) {
    size_t n;
    const char *names[] = {"mse", "bce"};
    for (int k = 0; k < 2; k++) {
        float *p = get(names[k], "pred", &n), *y = get(names[k], "target", &n), *l = get(names[k], "loss", &(size_t){0}),
              *dp = get(names[k], "dpred", &n);
        double ours = k == 0 ? mse_forward(p, y, n) : bce_logits_forward(p, y, n);
        float *g = malloc(n * sizeof *g);
        for (size_t i = 0; i < n; i++) g[i] = PREFILL;
        if (k == 0) mse_backward(g, p, y, n, 1.0f);
        else bce_logits_backward(g, p, y, n, 1.0f);
        for (size_t i = 0; i < n; i++) g[i] -= PREFILL;
        char what[100];
        snprintf(what, sizeof what, "%s loss", names[k]);
        float of = (float)ours;
        compare(what, &of, l, 1, OP_TOL);
        snprintf(what, sizeof what, "%s gradient", names[k]);
        compare(what, g, dp, n, OP_TOL);
        free(p), free(y), free(l), free(dp), free(g);
    }
    float *p = get("cross_entropy", "pred", &n), *l = get("cross_entropy", "loss", &(size_t){0}), *dp = get("cross_entropy", "dpred", &n);
    int *lab = get_i("cross_entropy", "labels");
    int N = (int)n / 3;
    float of = (float)cross_entropy_forward(p, lab, N, 3), *g = calloc(n, sizeof *g);
    cross_entropy_backward(g, p, lab, N, 3, 1.0f);
    compare("cross-entropy loss", &of, l, 1, OP_TOL);
    compare("cross-entropy gradient", g, dp, n, OP_TOL);
    free(p), free(l), free(dp), free(lab), free(g);
}

/* The cross-plane conv computed without the 3C-channel aggregate (the
 * plane's channels through the GEMM conv, the aggregated ones as 1-D
 * convolutions of their vectors) against aggregate + conv, at stride 1
 * and 2 and an odd size: forward and every gradient. */
static void crossconv_case(int stride, int R, int B, int C, int O) {
    int n = 3 * B, ldw = 3 * C * 9;
    ts_rng r;
    rng_seed(&r, 77 + stride);
    size_t nx = (size_t)n * C * R * R, nw = (size_t)O * ldw;
    float *x = malloc(nx * sizeof *x), *w = malloc(nw * sizeof *w), *b = malloc((size_t)O * sizeof *b);
    for (size_t i = 0; i < nx; i++) x[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < nw; i++) w[i] = (float)rng_normal(&r) * 0.3f;
    for (int i = 0; i < O; i++) b[i] = (float)rng_normal(&r);
    /* reference */
    float *agg = malloc(nx * 3 * sizeof *agg);
    crossplane_forward(agg, x, B, C, R);
    conv_dims d3 = conv_dims_make(n, 3 * C, R, R, O, 3, stride, 1), d1 = conv_dims_make(n, C, R, R, O, 3, stride, 1);
    size_t ny = (size_t)n * O * d3.Ho * d3.Wo;
    float *sc = malloc((conv2d_scratch_size(&d3) + 1) * sizeof *sc), *yr = malloc(ny * sizeof *yr), *y = malloc(ny * sizeof *y);
    conv2d_forward(yr, agg, w, b, &d3, sc);
    /* without the aggregate */
    unsigned char along[3 * 2];
    for (int P = 0; P < 3; P++)
        for (int slot = 0; slot < 2; slot++) along[P * 2 + slot] = (unsigned char)crossplane_along_rows(P, slot);
    float *m = malloc((size_t)n * 2 * C * R * sizeof *m), *bs = malloc(conv3_broadcast_scratch(n, C, R, O) * sizeof *bs);
    conv2d_forward_ld(y, x, w, ldw, b, &d1, sc);
    crossplane_means(m, x, B, C, R);
    bconv_dims bd = {n, 2, C, R, O, stride, 1, d3.Ho, d3.Wo, along, 3, ldw};
    conv3_broadcast_forward(y, m, w + C * 9, &bd, bs);
    char what[160];
    snprintf(what, sizeof what, "cross-plane conv by 1-D convolutions, stride %d, R %d: forward equals aggregate + conv (maxdiff %.2e)", stride, R,
             nerr(y, yr, ny));
    CHECK(what, nerr(y, yr, ny) < 1e-5, "see maxdiff");
    float *dy = malloc(ny * sizeof *dy);
    for (size_t i = 0; i < ny; i++) dy[i] = (float)rng_normal(&r);
    float *dagg = calloc(nx * 3, sizeof *dagg), *dxr = calloc(nx, sizeof *dxr), *dwr = calloc(nw, sizeof *dwr), *dbr = calloc((size_t)O, sizeof *dbr);
    conv2d_backward(dagg, dwr, dbr, dy, agg, w, &d3, sc);
    crossplane_backward(dxr, dagg, B, C, R);
    float *dx = calloc(nx, sizeof *dx), *dw = calloc(nw, sizeof *dw), *db = calloc((size_t)O, sizeof *db),
          *dm = calloc((size_t)n * 2 * C * R, sizeof *dm);
    conv2d_backward_ld(dx, dw, db, dy, x, w, ldw, &d1, sc);
    conv3_broadcast_backward(dm, dw + C * 9, dy, m, w + C * 9, &bd, bs);
    crossplane_means_backward(dx, dm, B, C, R);
    double ex = nerr(dx, dxr, nx), ew = nerr(dw, dwr, nw), eb = nerr(db, dbr, (size_t)O);
    snprintf(what, sizeof what, "cross-plane conv by 1-D convolutions, stride %d, R %d: dx, dw, db equal the reference (maxdiff %.2e %.2e %.2e)",
             stride, R, ex, ew, eb);
    CHECK(what, ex < 1e-5 && ew < 1e-5 && eb < 1e-5, "see maxdiff");
    free(x), free(w), free(b), free(agg), free(sc), free(yr), free(y), free(m), free(bs), free(dy), free(dagg), free(dxr), free(dwr), free(dbr);
    free(dx), free(dw), free(db), free(dm);
}

/* The EMA with warm-up against its closed form: with rate r_s = (1 + s) / (10 + s) (below ema_rate),
 * e_s = r_s e_{s-1} + (1 - r_s) p_s, so for a parameter that is p_s = s at step s and 0 at the start,
 * e_S = sum_s p_s (1 - r_s) prod_{u > s} r_u, and prod_{u=s+1}^{S} (1+u)/(10+u) telescopes to
 * prod_{k=0}^{8} (s + 2 + k) / (S + 2 + k). */
static void ema_warmup_cases(void) {
    const int S = 40;
    float e = 0.0f;
    for (int s = 1; s <= S; s++) {
        float p = (float)s;
        ema_update(&e, &p, 1, ema_rate_at(0.999f, s, 1));
    }
    double want = 0;
    for (int s = 1; s <= S; s++) {
        double keep = 1;
        for (int k = 0; k < 9; k++) keep *= (double)(s + 2 + k) / (double)(S + 2 + k);
        want += s * (1 - (1.0 + s) / (10.0 + s)) * keep;
    }
    CHECK("EMA warm-up: 40 steps of p_s = s against the telescoped closed form (relative error < 1e-5)", fabs(e - want) < 1e-5 * want, "%.7g vs %.7g",
          (double)e, want);
    CHECK("EMA warm-up: the rate is (1+s)/(10+s) early, ema_rate later, ema_rate itself without warm-up",
          fabsf(ema_rate_at(0.99f, 1, 1) - 2.0f / 11.0f) < 1e-7f && ema_rate_at(0.99f, 100000, 1) == 0.99f && ema_rate_at(0.99f, 1, 0) == 0.99f,
          "%g %g", (double)ema_rate_at(0.99f, 1, 1), (double)ema_rate_at(0.99f, 100000, 1));
}

/* The left-right mirror of a triplane against the decoder itself: the mirrored planes decoded at p
 * give the original's occupancy at (-x, y, z), at random points (bilinear sampling off the grid). */
static void mirror_cases(void) {
    const int C = 3, R = 9, M = 4, H = 16;
    const size_t N = 257, len = 3 * (size_t)C * R * R;
    nn_arena a;
    arena_init(&a);
    decoder d;
    memset(&d, 0, sizeof d);
    decoder_register(&d, &a, C, R, M, H);
    ts_err e = {0};
    if (arena_alloc(&a, &e)) { CHECK("decoder arena", 0, "%s", e.msg); return; }
    decoder_reset(&d, 3);
    float *pl = malloc(len * sizeof *pl), *mir = malloc(len * sizeof *mir), *back = malloc(len * sizeof *back);
    float *pts = malloc(3 * N * sizeof *pts), *mpts = malloc(3 * N * sizeof *mpts), *y0 = malloc(N * sizeof *y0);
    ts_rng r;
    rng_seed(&r, 17);
    for (size_t i = 0; i < len; i++) pl[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < 3 * N; i++) pts[i] = (float)(1.1 * rng_uniform(&r) - 0.55);
    for (size_t i = 0; i < N; i++) mpts[3 * i] = -pts[3 * i], mpts[3 * i + 1] = pts[3 * i + 1], mpts[3 * i + 2] = pts[3 * i + 2];
    triplane_mirror_x(mir, pl, C, R);
    triplane_mirror_x(back, mir, C, R);
    float *y = decoder_forward(&d, pl, mpts, N);
    memcpy(y0, y, N * sizeof *y0);
    y = decoder_forward(&d, mir, pts, N);
    double worst = 0, scale = 0;
    for (size_t i = 0; i < N; i++) worst = th_fmax(worst, fabs((double)y[i] - y0[i])), scale = th_fmax(scale, fabs(y0[i]));
    CHECK("mirror x -> -x: the decoder on the mirrored planes at p equals it on the planes at the mirrored p (< 1e-5 of the largest value)",
          scale > 0 && worst < 1e-5 * scale, "error %.3g of %.3g", worst, scale);
    CHECK("mirror twice is the identity, bit for bit; once changes the planes", !memcmp(back, pl, len * sizeof *pl) && memcmp(mir, pl, len * sizeof *pl),
          "differs");
    free(pl), free(mir), free(back), free(pts), free(mpts), free(y0);
    arena_free(&a);
}

static void optim_cases(void) {
    const char *names[] = {"adam", "adamw"};
    for (int k = 0; k < 2; k++) {
        size_t n, ng;
        float *p = get(names[k], "p0", &n), *grads = get(names[k], "grads", &ng), *ref = get(names[k], "p5", &n);
        float *m = calloc(n, sizeof *m), *v = calloc(n, sizeof *v);
        adam_config c = adam_defaults(1e-2f);
        c.weight_decay = 0.1f;
        c.decoupled = k == 1;
        for (long s = 1; s <= 5; s++) adam_step(p, grads + (s - 1) * n, m, v, n, &c, s);
        char what[64];
        snprintf(what, sizeof what, "%s, 5 steps with weight decay", names[k]);
        compare(what, p, ref, n, OP_TOL);
        free(p), free(grads), free(ref), free(m), free(v);
    }
    size_t n;
    float *g = get("clip", "g", &n), *ref = get("clip", "clipped", &n), *norm = get("clip", "norm", &(size_t){0});
    float got = (float)clip_grad_norm(g, n, 1.5);
    compare("gradient clipping", g, ref, n, OP_TOL);
    compare("gradient norm", &got, norm, 1, OP_TOL);
    free(g), free(ref), free(norm);
    CHECK("lr warm-up then linear anneal",
          lr_at(1.0f, 0, 10, 100) == 0.1f && lr_at(1.0f, 9, 10, 100) == 1.0f && fabsf(lr_at(1.0f, 50, 10, 100) - 0.5f) < 1e-6f &&
              lr_at(1.0f, 100, 10, 100) == 0.0f && lr_at(2.0f, 500, 0, 0) == 2.0f,
          "%g %g %g %g", lr_at(1.0f, 0, 10, 100), lr_at(1.0f, 9, 10, 100), lr_at(1.0f, 50, 10, 100), lr_at(1.0f, 100, 10, 100));
    float e[2] = {1.0f, 0.0f}, q[2] = {0.0f, 1.0f};
    ema_update(e, q, 2, 0.9f);
    CHECK("EMA moves by 1 - rate", fabsf(e[0] - 0.9f) < 1e-7f && fabsf(e[1] - 0.1f) < 1e-7f, "%g %g", e[0], e[1]);
    ema_warmup_cases();
    double c50 = lr_cosine_at(1.0f, 55, 10, 100), c_end = lr_cosine_at(1.0f, 99, 10, 100);
    CHECK("lr warm-up then half cosine: 0.1 at 0, 1 after the warm-up, 0.5 halfway, cos(pi 89/90) at the end, 0 at total",
          lr_cosine_at(1.0f, 0, 10, 100) == 0.1f && lr_cosine_at(1.0f, 10, 10, 100) == 1.0f && fabs(c50 - 0.5) < 1e-6 &&
              fabs(c_end - 0.5 * (1 + cos(M_PI * 89.0 / 90.0))) < 1e-7 && lr_cosine_at(1.0f, 100, 10, 100) == 0.0f,
          "%g %g %g", lr_cosine_at(1.0f, 0, 10, 100), c50, c_end);
}

static void timestep_cases(void) {
    size_t n;
    float *t = get("timestep", "t", &n);
    int dims[] = {8, 7, 128};
    for (int k = 0; k < 3; k++) {
        char name[16], what[64];
        snprintf(name, sizeof name, "out%d", dims[k]);
        size_t m;
        float *ref = get("timestep", name, &m), *o = malloc(m * sizeof *o);
        timestep_embedding(o, t, (int)n, dims[k], 10000.0f);
        snprintf(what, sizeof what, "timestep embedding dim %d", dims[k]);
        compare(what, o, ref, m, OP_TOL);
        free(ref), free(o);
    }
    free(t);
}

/* the vectorisable exp and sincos against libm in double */
static void vmath_cases(void) {
    double ex = 0, sc = 0;
    for (int i = -400000; i <= 400000; i++) {
        float x = (float)i * 2e-4f, y = (float)i * 1e-2f, s, c;
        double r = fabs(vexpf(x) - exp((double)x)) / exp((double)x);
        ex = r > ex ? r : ex;
        vsincosf(y, &s, &c);
        double d = fmax(fabs(s - sin((double)y)), fabs(c - cos((double)y)));
        sc = d > sc ? d : sc;
    }
    CHECK("vexpf within 2e-7 of exp on [-80, 80] (relative)", ex < 2e-7, "%.3g", ex);
    CHECK("vsincosf within 2e-7 of sin, cos on [-4000, 4000]", sc < 2e-7, "%.3g", sc);
    CHECK("vexpf clamps: e^-1000 is tiny and positive, e^1000 finite", vexpf(-1000.0f) > 0 && vexpf(-1000.0f) < 1e-37f && isfinite(vexpf(1000.0f)),
          "%g %g", vexpf(-1000.0f), vexpf(1000.0f));
}

/* The DDPM schedule against guided-diffusion's numbers, and the sampler:
 * given the exact noise (an oracle model), ancestral sampling from pure
 * noise ends at the data, whatever the posterior noise drawn on the way.
 * (The posterior itself is checked against numpy in test_diffusion.) */
static void diffusion_cases(void) {
    dd_schedule d;
    ts_err e = {0};
    dd_schedule_init(&d, 1000, &e);
    /* guided-diffusion, linear schedule, T = 1000: alphas_cumprod[0], [499], [-1] */
    CHECK("DDPM schedule: abar[0], abar[499], abar[999] as numpy.cumprod of guided-diffusion's betas",
          fabs(d.abar[0] - 0.9999) < 1e-12 && fabs(d.abar[999] - 4.0358e-5) < 1e-8 && fabs(d.abar[499] - 0.0785872) < 1e-6, "%.10g %.6g %.6g",
          d.abar[0], d.abar[999], d.abar[499]);
    dd_schedule_free(&d);
    dd_schedule_init(&d, 50, &e);
    enum { N = 500 };
    float x0[N], x[N], eps[N], nx[N];
    ts_rng r;
    rng_seed(&r, 4);
    for (int i = 0; i < N; i++) x0[i] = (float)rng_range(&r, -0.9, 0.9), x[i] = (float)rng_normal(&r);
    for (int t = d.T - 1; t >= 0; t--) {
        double a = sqrt(d.abar[t]), b = sqrt(1 - d.abar[t]);
        for (int i = 0; i < N; i++) eps[i] = (float)((x[i] - a * x0[i]) / b);
        dd_ddpm_step(&d, t, x, eps, NULL, nx, N, DD_VAR_SMALL, &r);
        memcpy(x, nx, sizeof x);
    }
    double worst = 0;
    for (int i = 0; i < N; i++) worst = th_fmax(worst, fabs(x[i] - x0[i]));
    CHECK("DDPM sampling with the exact noise ends at the data (T 50)", worst < 1e-4, "max error %.3g", worst);
    dd_schedule_free(&d);
}

/* every kernel against its fixture and finite differences */
static void kernel_cases(void) {
    opcase lin = {.name = "linear", .nt = 3, .tname = {"x", "w", "b"}, .dims = {5, 7, 3}, .fwd = lin_f, .bwd = lin_b};
    run_case(&lin, "linear", 2e-2);

    conv_case("conv3_s1_p1");
    conv_case("conv3_s2_p1");
    conv_case("conv3_s1_p0");
    conv_case("conv1_s1_p0");

    opcase gn = {.name = "groupnorm", .nt = 3, .tname = {"x", "gamma", "beta"}, .dims = {2, 8, 12, 4}, .fwd = gn_f, .bwd = gn_b};
    gn.save_a = malloc(8 * sizeof(float));
    gn.save_b = malloc(8 * sizeof(float));
    run_case(&gn, "groupnorm", 3e-2);
    free(gn.save_a), free(gn.save_b);

    opcase si = {.name = "silu", .nt = 1, .tname = {"x"}, .fwd = silu_f, .bwd = silu_b};
    run_case(&si, "silu", 2e-2);
    opcase re = {.name = "relu", .nt = 1, .tname = {"x"}, .fwd = relu_f, .bwd = relu_b};
    run_case(&re, "relu", 2e-2);
    opcase up = {.name = "upsample2x", .nt = 1, .tname = {"x"}, .dims = {6, 3, 4}, .fwd = up_f, .bwd = up_b};
    run_case(&up, "upsample2x", 1e-3);
    opcase po = {.name = "avgpool2x", .nt = 1, .tname = {"x"}, .dims = {6, 4, 6}, .fwd = pool_f, .bwd = pool_b};
    run_case(&po, "avgpool2x", 1e-3);

    opcase at = {.name = "attention", .nt = 1, .tname = {"qkv"}, .dims = {2, 2, 4, 6}, .fwd = att_f, .bwd = att_b};
    at.save_a = malloc(2 * 2 * 6 * 6 * sizeof(float));
    at.scratch = malloc(attention_scratch_size(6) * sizeof(float));
    run_case(&at, "attention", 2e-2);
    free(at.save_a), free(at.scratch);

    fixture_case((opcase){.name = "triplane sampling", .nt = 1, .tname = {"planes"}, .fwd = tri_f, .bwd = tri_b}, "triplane_sample", "points",
                 2e-2);
    fixture_case((opcase){.name = "cross-plane aggregation", .nt = 1, .tname = {"x"}, .fwd = cross_f, .bwd = cross_b}, "crossplane", NULL, 1e-3);
    fixture_case((opcase){.name = "Fourier features", .nt = 1, .tname = {"x"}, .fwd = four_f, .bwd = four_b}, "fourier", "basis", 2e-2);
    fixture_case((opcase){.name = "max pool over points", .nt = 1, .tname = {"x"}, .fwd = mp_f, .bwd = mp_b}, "maxpool_points", NULL, 2e-2);

    timestep_cases();
    loss_cases();
    optim_cases();
    crossconv_case(1, 6, 2, 3, 5);
    crossconv_case(2, 8, 2, 3, 5);
    crossconv_case(2, 7, 2, 3, 5);
    crossconv_case(1, 2, 1, 2, 3);
    crossconv_case(1, 32, 4, 16, 24); /* large enough for the threaded loops */
}

/* fit's plane regularisers: the hand-written gradient against central finite
 * differences in double, over a grid of shapes, and the value against a
 * closed form (a plane that is a ramp along one axis) */
static void triplane_regs_cases(void) {
    const int shapes[][2] = {{1, 2}, {3, 5}, {4, 7}};
    for (size_t sc = 0; sc < sizeof shapes / sizeof *shapes; sc++) {
        int C = shapes[sc][0], R = shapes[sc][1];
        size_t n = 3 * (size_t)C * R * R;
        float *p = malloc(n * sizeof *p), *g = calloc(n, sizeof *g), *dummy = calloc(n, sizeof *dummy);
        ts_rng r;
        rng_seed(&r, 7 + sc);
        for (size_t i = 0; i < n; i++) p[i] = (float)rng_normal(&r);
        const double tv = 1.3, l2 = 0.7;
        triplane_regs(p, g, C, R, tv, l2, 2.0f); /* scale 2: the gradient is twice the loss's */
        double worst = 0, gmax = 0;
        for (size_t i = 0; i < n; i++) {
            float keep = p[i];
            double h = 1e-2;
            p[i] = (float)(keep + h);
            double lp = triplane_regs(p, dummy, C, R, tv, l2, 0.0f);
            p[i] = (float)(keep - h);
            double lm = triplane_regs(p, dummy, C, R, tv, l2, 0.0f);
            p[i] = keep;
            double fd = 2.0 * (lp - lm) / ((double)(float)(keep + h) - (double)(float)(keep - h));
            worst = th_fmax(worst, fabs(fd - g[i]));
            gmax = th_fmax(gmax, fabs(g[i]));
        }
        char what[160];
        snprintf(what, sizeof what, "triplane_regs C=%d R=%d: TV + L2 gradient by finite differences (maxdiff %.2e)", C, R, worst / gmax);
        CHECK(what, worst / gmax < 1e-4, "normalized error %.3g", worst / gmax);
        free(p), free(g), free(dummy);
    }
    /* closed form: every plane a ramp p[i][j] = i, C=2, R=4: TV = 1 on the R(R-1) row pairs, 0 on the column pairs */
    int C = 2, R = 4;
    size_t n = 3 * (size_t)C * R * R;
    float *p = malloc(n * sizeof *p), *g = calloc(n, sizeof *g);
    for (size_t q = 0; q < 3 * (size_t)C; q++)
        for (int i = 0; i < R; i++)
            for (int j = 0; j < R; j++) p[q * R * R + i * R + j] = (float)i;
    double got = triplane_regs(p, g, C, R, 1.0, 1.0, 1.0f);
    /* mean over 2R(R-1) pairs of which R(R-1) differ by 1: 0.5; mean of i^2 over i = 0..3: 3.5 */
    CHECK("triplane_regs of a ramp: TV 0.5 plus L2 3.5", fabs(got - 4.0) < 1e-12, "%.17g", got);
    free(p), free(g);
}

/* conv2d over a grid of shapes (channels 3, 16, 48: the copy and the
 * tap-GEMM paths; odd sizes; strides; paddings), with and without a cap of
 * two images per GEMM group, against a direct-loop reference */
static void conv_ref_forward(double *out, const float *in, const float *w, const float *b, const conv_dims *d) {
    for (int n = 0; n < d->B; n++)
        for (int o = 0; o < d->O; o++)
            for (int y = 0; y < d->Ho; y++)
                for (int x = 0; x < d->Wo; x++) {
                    double acc = b ? b[o] : 0;
                    for (int c = 0; c < d->C; c++)
                        for (int ky = 0; ky < d->k; ky++)
                            for (int kx = 0; kx < d->k; kx++) {
                                int iy = y * d->stride - d->pad + ky, ix = x * d->stride - d->pad + kx;
                                if (iy < 0 || iy >= d->H || ix < 0 || ix >= d->W) continue;
                                acc += (double)in[((size_t)(n * d->C + c) * d->H + iy) * d->W + ix] * w[((size_t)(o * d->C + c) * d->k + ky) * d->k + kx];
                            }
                    out[((size_t)(n * d->O + o) * d->Ho + y) * d->Wo + x] = acc;
                }
}

static void conv_ref_backward(double *din, double *dw, double *db, const float *dout, const float *in, const float *w, const conv_dims *d) {
    for (int n = 0; n < d->B; n++)
        for (int o = 0; o < d->O; o++)
            for (int y = 0; y < d->Ho; y++)
                for (int x = 0; x < d->Wo; x++) {
                    double g = dout[((size_t)(n * d->O + o) * d->Ho + y) * d->Wo + x];
                    db[o] += g;
                    for (int c = 0; c < d->C; c++)
                        for (int ky = 0; ky < d->k; ky++)
                            for (int kx = 0; kx < d->k; kx++) {
                                int iy = y * d->stride - d->pad + ky, ix = x * d->stride - d->pad + kx;
                                if (iy < 0 || iy >= d->H || ix < 0 || ix >= d->W) continue;
                                size_t ii = ((size_t)(n * d->C + c) * d->H + iy) * d->W + ix, wi = ((size_t)(o * d->C + c) * d->k + ky) * d->k + kx;
                                din[ii] += g * w[wi];
                                dw[wi] += g * in[ii];
                            }
                }
}

static double nerr_d(const float *got, const double *ref, size_t n) {
    float *r = malloc(n * sizeof *r);
    for (size_t i = 0; i < n; i++) r[i] = (float)ref[i];
    double e = th_normalized_error(got, r, n);
    free(r);
    return e;
}

static void conv_grid_cases(void) {
    const int Cs[] = {3, 16, 48}, Os[] = {5, 16}, sizes[][2] = {{7, 7}, {9, 5}}, kinds[][3] = {{1, 1, 0}, {3, 1, 1}, {3, 2, 1}, {3, 1, 0}};
    int cases = 0, worst_case = -1;
    double worst = 0;
    char worst_what[160] = "";
    for (int cap = 0; cap <= 2; cap += 2)
        for (size_t ci = 0; ci < 3; ci++)
            for (size_t oi = 0; oi < 2; oi++)
                for (size_t si = 0; si < 2; si++)
                    for (size_t ki = 0; ki < 4; ki++) {
                        nn_conv_group_cap = cap;
                        conv_dims d = conv_dims_make(3, Cs[ci], sizes[si][0], sizes[si][1], Os[oi], kinds[ki][0], kinds[ki][1], kinds[ki][2]);
                        size_t nin = (size_t)d.B * d.C * d.H * d.W, nw = (size_t)d.O * d.C * d.k * d.k, nout = (size_t)d.B * d.O * d.Ho * d.Wo;
                        float *in = malloc(nin * sizeof *in), *w = malloc(nw * sizeof *w), *b = malloc(d.O * sizeof *b), *out = malloc(nout * sizeof *out);
                        float *dout = malloc(nout * sizeof *dout), *din = calloc(nin, sizeof *din), *dw = calloc(nw, sizeof *dw), *db = calloc(d.O, sizeof *db);
                        double *rout = calloc(nout, sizeof *rout), *rdin = calloc(nin, sizeof *rdin), *rdw = calloc(nw, sizeof *rdw), *rdb = calloc(d.O, sizeof *rdb);
                        size_t ns = conv2d_scratch_size(&d);
                        float *scratch = malloc((ns + 1) * sizeof *scratch);
                        ts_rng r;
                        rng_seed(&r, 1000 + (uint64_t)cases);
                        for (size_t i = 0; i < nin; i++) in[i] = (float)rng_normal(&r);
                        for (size_t i = 0; i < nw; i++) w[i] = (float)rng_normal(&r);
                        for (int i = 0; i < d.O; i++) b[i] = (float)rng_normal(&r);
                        for (size_t i = 0; i < nout; i++) dout[i] = (float)rng_normal(&r);
                        conv2d_forward(out, in, w, b, &d, scratch);
                        conv2d_backward(din, dw, db, dout, in, w, &d, scratch);
                        conv_ref_forward(rout, in, w, b, &d);
                        conv_ref_backward(rdin, rdw, rdb, dout, in, w, &d);
                        double e4[4] = {nerr_d(out, rout, nout), nerr_d(din, rdin, nin), nerr_d(dw, rdw, nw), nerr_d(db, rdb, (size_t)d.O)};
                        for (int q = 0; q < 4; q++)
                            if (!(e4[q] <= worst)) {
                                worst = e4[q], worst_case = cases;
                                snprintf(worst_what, sizeof worst_what, "C=%d O=%d %dx%d k=%d s=%d p=%d cap=%d, %s", d.C, d.O, d.H, d.W, d.k, d.stride, d.pad, cap,
                                         q == 0 ? "out" : q == 1 ? "din" : q == 2 ? "dw" : "db");
                            }
                        cases++;
                        free(in), free(w), free(b), free(out), free(dout), free(din), free(dw), free(db), free(scratch);
                        free(rout), free(rdin), free(rdw), free(rdb);
                    }
    nn_conv_group_cap = 0;
    char what[300];
    snprintf(what, sizeof what, "conv2d over %d shapes x paths (C 3/16/48, odd sizes, stride 2, no padding, 2-image groups): out, din, dw, db within 1e-5 of a direct loop", cases);
    CHECK(what, worst < 1e-5 && worst_case >= 0, "worst %.3g at %s", worst, worst_what);
}

/* The linear layer's bias and bias-gradient loops, threaded above the grain
 * (rows, and stripes of 16 outputs), give the serial loops' bits: a size
 * that threads, with a short last stripe (O 40). */
static void linear_threaded_bias_case(void) {
    int N = 2048, In = 24, O = 40;
    size_t no = (size_t)N * O;
    float *x = malloc((size_t)N * In * 4), *w = malloc((size_t)O * In * 4), *b = malloc(O * 4), *dout = malloc(no * 4);
    float *out = malloc(no * 4), *plain = malloc(no * 4), *db = malloc(O * 4), *db_ref = malloc(O * 4);
    ts_rng r;
    rng_seed(&r, 61);
    for (size_t i = 0; i < (size_t)N * In; i++) x[i] = (float)rng_normal(&r);
    for (int i = 0; i < O * In; i++) w[i] = (float)rng_normal(&r);
    for (int i = 0; i < O; i++) b[i] = (float)rng_normal(&r), db[i] = db_ref[i] = PREFILL;
    for (size_t i = 0; i < no; i++) dout[i] = (float)rng_normal(&r);
    linear_forward(out, x, w, b, N, In, O);
    linear_forward(plain, x, w, NULL, N, In, O);
    for (int n = 0; n < N; n++)
        for (int o = 0; o < O; o++) plain[(size_t)n * O + o] += b[o];
    linear_backward(NULL, NULL, db, dout, x, w, N, In, O);
    for (int n = 0; n < N; n++)
        for (int o = 0; o < O; o++) db_ref[o] += dout[(size_t)n * O + o];
    CHECK("linear at 2,048 x 40: the threaded bias and bias-gradient loops give the serial loops' bits",
          !memcmp(out, plain, no * 4) && !memcmp(db, db_ref, O * 4), "out %s, db %s", memcmp(out, plain, no * 4) ? "differs" : "same",
          memcmp(db, db_ref, O * 4) ? "differs" : "same");
    free(x), free(w), free(b), free(dout), free(out), free(plain), free(db), free(db_ref);
}

/* Triplane sampling over the threads (from 1,024 points) gives each point
 * the bits of sampling it alone, inside the planes and past their edges. */
static void triplane_sample_threads_case(void) {
    int C = 4, R = 8;
    size_t N = 3001, np = (size_t)3 * C * R * R;
    float *planes = malloc(np * 4), *pts = malloc(3 * N * 4), *feat = malloc(N * C * 4), *one = malloc(N * C * 4);
    ts_rng r;
    rng_seed(&r, 67);
    for (size_t i = 0; i < np; i++) planes[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < 3 * N; i++) pts[i] = (float)rng_range(&r, -1.1, 1.1);
    triplane_sample_forward(feat, planes, C, R, pts, N);
    for (size_t n = 0; n < N; n++) triplane_sample_forward(one + n * C, planes, C, R, pts + 3 * n, 1);
    CHECK("triplane sampling of 3,001 points over the threads: each point's bits as sampled alone", !memcmp(feat, one, N * C * 4), "differ");
    free(planes), free(pts), free(feat), free(one);
}

/* The fused GroupNorm + scale-shift + SiLU against the three kernels in turn
 * (the resblock's code before the fusion): the same bits, forward and
 * backward, on shapes that thread and with a scale-shift row per triplane. */
static void gn_silu_separate(float *act, float *y, float *t, float *mean, float *rstd, const float *x, const float *gamma, const float *beta,
                             const float *mod, int ld, int planes, int B, int C, int S, int G) {
    groupnorm_forward(y, mean, rstd, x, gamma, beta, B, C, S, G, 1e-5f);
    size_t n = (size_t)B * C * S;
    if (mod)
        for (int i = 0; i < B; i++)
            for (int c = 0; c < C; c++) {
                const float *e = mod + (size_t)(i / planes) * ld;
                float sc = 1.0f + e[c], sh = e[C + c];
                for (int k = 0; k < S; k++) t[((size_t)i * C + c) * S + k] = y[((size_t)i * C + c) * S + k] * sc + sh;
            }
    silu_forward(act, mod ? t : y, n);
}

static void gn_silu_separate_bwd(float *din, float *dgamma, float *dbeta, float *dmod, float *d, float *dhn, const float *x, const float *y,
                                 const float *t, const float *mean, const float *rstd, const float *gamma, const float *mod, int ld, int planes,
                                 int B, int C, int S, int G) {
    silu_backward_inplace(d, mod ? t : y, (size_t)B * C * S);
    if (mod)
        for (int c = 0; c < C; c++)
            for (int i = 0; i < B; i++) {
                const float *e = mod + (size_t)(i / planes) * ld;
                float *de = dmod + (size_t)(i / planes) * ld, sc = 1.0f + e[c];
                const float *g = d + ((size_t)i * C + c) * S, *hv = y + ((size_t)i * C + c) * S;
                float *dst = dhn + ((size_t)i * C + c) * S;
                double ds = 0, dsh = 0;
                for (int k = 0; k < S; k++) {
                    dst[k] = g[k] * sc;
                    ds += (double)g[k] * hv[k];
                    dsh += g[k];
                }
                de[c] += (float)ds, de[C + c] += (float)dsh;
            }
    groupnorm_backward(din, dgamma, dbeta, mod ? dhn : d, x, mean, rstd, gamma, B, C, S, G);
}

static void gn_silu_bits_case(void) {
    const struct {
        int B, C, S, G, planes, mod;
    } shapes[] = {{6, 64, 256, 32, 3, 1}, {4, 32, 1024, 32, 1, 1}, {3, 48, 49, 16, 1, 0}, {6, 16, 45, 4, 3, 1}};
    int same = 0, total = 0;
    char where[120] = "";
    for (size_t k = 0; k < sizeof shapes / sizeof *shapes; k++) {
        int B = shapes[k].B, C = shapes[k].C, S = shapes[k].S, G = shapes[k].G, P = shapes[k].planes, ld = GS_LD(C);
        size_t n = (size_t)B * C * S, nm = (size_t)(B / P) * ld;
        ts_rng r;
        rng_seed(&r, 71 + k);
        float *x = malloc(n * 4), *dout = malloc(n * 4), *gamma = malloc(C * 4), *beta = malloc(C * 4), *mod = shapes[k].mod ? malloc(nm * 4) : NULL;
        for (size_t i = 0; i < n; i++) x[i] = (float)rng_normal(&r) * 2 + 0.5f, dout[i] = (float)rng_normal(&r);
        for (int i = 0; i < C; i++) gamma[i] = 1 + 0.3f * (float)rng_normal(&r), beta[i] = 0.3f * (float)rng_normal(&r);
        for (size_t i = 0; mod && i < nm; i++) mod[i] = 0.5f * (float)rng_normal(&r);
        float *out[2][9]; /* act, y, mean, rstd, din, dgamma, dbeta, dmod, d */
        size_t len[9] = {n, n, (size_t)B * G, (size_t)B * G, n, (size_t)C, (size_t)C, nm, n};
        for (int p = 0; p < 2; p++)
            for (int j = 0; j < 9; j++) {
                out[p][j] = malloc(len[j] * 4 + 4);
                for (size_t i = 0; i < len[j]; i++) out[p][j][i] = j >= 4 && j <= 7 ? PREFILL : 0.0f;
            }
        float *t = malloc(n * 4), *dhn = malloc(n * 4);
        memcpy(out[0][8], dout, n * 4), memcpy(out[1][8], dout, n * 4);
        gn_silu_separate(out[0][0], out[0][1], t, out[0][2], out[0][3], x, gamma, beta, mod, ld, P, B, C, S, G);
        gn_silu_separate_bwd(out[0][4], out[0][5], out[0][6], out[0][7], out[0][8], dhn, x, out[0][1], t, out[0][2], out[0][3], gamma, mod, ld, P,
                             B, C, S, G);
        groupnorm_silu_forward(out[1][0], out[1][1], out[1][2], out[1][3], x, gamma, beta, mod, ld, P, B, C, S, G, 1e-5f);
        groupnorm_silu_backward(out[1][4], out[1][5], out[1][6], mod ? out[1][7] : NULL, out[1][8], x, out[1][1], out[1][2], out[1][3], gamma, mod,
                                ld, P, B, C, S, G);
        static const char *names[8] = {"act", "y", "mean", "rstd", "din", "dgamma", "dbeta", "dmod"};
        for (int j = 0; j < 8; j++) {
            if (j == 7 && !mod) continue;
            total++;
            if (!memcmp(out[0][j], out[1][j], len[j] * 4)) same++;
            else if (!where[0]) snprintf(where, sizeof where, "%s at B %d C %d S %d planes %d", names[j], B, C, S, P);
        }
        for (int p = 0; p < 2; p++)
            for (int j = 0; j < 9; j++) free(out[p][j]);
        free(x), free(dout), free(gamma), free(beta), free(mod), free(t), free(dhn);
    }
    CHECK("groupnorm + scale-shift + silu fused: the separate kernels' bits (act, y, statistics, every gradient; 4 shapes)", same == total,
          "%d of %d the same; first difference: %s", same, total, where);
}

/* The "same" conv's shifted GEMMs in column blocks (nn_same_block_cols):
 * images large enough that the output positions span several blocks with a
 * remainder (3 x 33 x 31: 3,231 positions, four blocks of 1,024; at 333 a
 * block, ten), on the copies path (4 channels) and the tap path (16, 32),
 * against the direct loop in double, and bit for bit against one block over
 * all positions. */
static void same_conv_blocks_case(void) {
    const int shapes[][5] = {{3, 4, 32, 33, 31}, {2, 32, 16, 32, 32}, {2, 16, 40, 17, 45}}; /* B, C, O, H, W */
    const int blocks[] = {1024, 333, 0}, keep = nn_same_block_cols;
    double worst = 0;
    int same = 1;
    char at[120] = "";
    for (size_t k = 0; k < sizeof shapes / sizeof *shapes; k++) {
        conv_dims d = conv_dims_make(shapes[k][0], shapes[k][1], shapes[k][3], shapes[k][4], shapes[k][2], 3, 1, 1);
        size_t nin = (size_t)d.B * d.C * d.H * d.W, nw = (size_t)d.O * d.C * 9, nout = (size_t)d.B * d.O * d.H * d.W;
        float *in = malloc(nin * sizeof *in), *w = malloc(nw * sizeof *w), *b = malloc(d.O * sizeof *b), *dout = malloc(nout * sizeof *dout);
        float *got[3][3];
        double *rout = calloc(nout, sizeof *rout), *rdin = calloc(nin, sizeof *rdin), *rdw = calloc(nw, sizeof *rdw), *rdb = calloc(d.O, sizeof *rdb);
        ts_rng r;
        rng_seed(&r, 300 + k);
        for (size_t i = 0; i < nin; i++) in[i] = (float)rng_normal(&r);
        for (size_t i = 0; i < nw; i++) w[i] = (float)rng_normal(&r);
        for (int i = 0; i < d.O; i++) b[i] = (float)rng_normal(&r);
        for (size_t i = 0; i < nout; i++) dout[i] = (float)rng_normal(&r);
        conv_ref_forward(rout, in, w, b, &d);
        conv_ref_backward(rdin, rdw, rdb, dout, in, w, &d);
        for (int v = 0; v < 3; v++) {
            nn_same_block_cols = blocks[v];
            float *scratch = malloc((conv2d_scratch_size(&d) + 1) * sizeof *scratch), *db = calloc(d.O, sizeof *db);
            got[v][0] = malloc(nout * sizeof(float)), got[v][1] = calloc(nin, sizeof(float)), got[v][2] = calloc(nw, sizeof(float));
            conv2d_forward(got[v][0], in, w, b, &d, scratch);
            conv2d_backward(got[v][1], got[v][2], db, dout, in, w, &d, scratch);
            double e = th_fmax(th_fmax(nerr_d(got[v][0], rout, nout), nerr_d(got[v][1], rdin, nin)), nerr_d(got[v][2], rdw, nw));
            if (!(e <= worst)) worst = e, snprintf(at, sizeof at, "B=%d C=%d O=%d %dx%d, %d columns a block", d.B, d.C, d.O, d.H, d.W, blocks[v]);
            free(scratch), free(db);
        }
        for (int v = 0; v < 2; v++)
            same = same && !memcmp(got[v][0], got[2][0], nout * sizeof(float)) && !memcmp(got[v][1], got[2][1], nin * sizeof(float)) &&
                   !memcmp(got[v][2], got[2][2], nw * sizeof(float));
        for (int v = 0; v < 3; v++) free(got[v][0]), free(got[v][1]), free(got[v][2]);
        free(in), free(w), free(b), free(dout), free(rout), free(rdin), free(rdw), free(rdb);
    }
    nn_same_block_cols = keep;
    CHECK("same convs in column blocks of 1,024 and 333 (several blocks and a remainder; C 4, 16, 32): out, din, dw within 1e-5 of a direct loop",
          worst < 1e-5, "worst %.3g at %s", worst, at);
    CHECK("same convs in column blocks give the bits of one block over all positions", same, "differ");
    /* the threads' shares of the blocks (omp's static schedule: contiguous, equal counts): 12 images of
     * 32 x 32 (13,034 positions; 1,024 a block gave one of two threads 7,168 and the other 5,866), 3,231, 1,000, 200,000 */
    const size_t nqs[] = {13034, 3231, 1000, 200000};
    int balanced = 1;
    char bad[160] = "";
    for (size_t k = 0; k < sizeof nqs / sizeof *nqs; k++)
        for (int T = 1; T <= 3; T++) {
            size_t bc = nn_same_block_width(nqs[k], T), nblk = (nqs[k] + bc - 1) / bc, share[3] = {0};
            for (size_t bi = 0; bi < nblk; bi++) share[bi * T / nblk] += NN_MIN(bc, nqs[k] - bi * bc);
            size_t lo = share[0], hi = share[0];
            for (int t = 1; t < T; t++) lo = NN_MIN(lo, share[t]), hi = hi > share[t] ? hi : share[t];
            int ok = bc <= 1024 && (nblk == 1 || bc % 16 == 0) && (T == 1 || nblk == 1 || hi - lo <= hi / 20);
            if (!ok && balanced) balanced = 0, snprintf(bad, sizeof bad, "%zu positions, %d threads: %zu blocks of %zu, shares %zu..%zu", nqs[k], T, nblk, bc, lo, hi);
        }
    CHECK("same convs' column blocks: at most 1,024 wide, to 16 columns, the threads' shares within 5% of each other", balanced, "%s", bad);
}

/* The Winograd F(4x4, 3x3) path over a grid of 3x3 "same" convs: sizes that
 * are and are not multiples of the 4x4 tile (4, 7, 9x5, 13x6, 32), images
 * split across GEMM groups (cap 2) or not, against the direct loop in double,
 * and the direct path (nn_conv_winograd 0) on the same data. Bound: the
 * transforms multiply by up to 8 (A) and 5 (B) and divide by 24 (G), so each
 * output is a sum of about 36 C rounded terms whose sizes reach 40x a direct
 * product's; float's 6e-8 relative rounding over such sums gives a normalized
 * error of a few 1e-6 (measured: worst 8.5e-6), where the direct path's is
 * about 6e-7. 5e-5 sits six times above the worst seen; a wrong transform
 * coefficient gives errors of 1e-2 and more. */
static double winograd_case(int B, int C, int O, int H, int W, int cap, uint64_t seed, double *direct_err) {
    nn_conv_group_cap = cap;
    conv_dims d = conv_dims_make(B, C, H, W, O, 3, 1, 1);
    size_t nin = (size_t)B * C * H * W, nw = (size_t)O * C * 9, nout = (size_t)B * O * H * W;
    float *in = malloc(nin * sizeof *in), *w = malloc(nw * sizeof *w), *b = malloc(O * sizeof *b), *out = malloc(nout * sizeof *out);
    float *dout = malloc(nout * sizeof *dout), *din = calloc(nin, sizeof *din), *dw = calloc(nw, sizeof *dw), *db = calloc(O, sizeof *db);
    float *out2 = malloc(nout * sizeof *out2), *din2 = calloc(nin, sizeof *din2), *dw2 = calloc(nw, sizeof *dw2), *db2 = calloc(O, sizeof *db2);
    double *rout = calloc(nout, sizeof *rout), *rdin = calloc(nin, sizeof *rdin), *rdw = calloc(nw, sizeof *rdw), *rdb = calloc(O, sizeof *rdb);
    ts_rng r;
    rng_seed(&r, seed);
    for (size_t i = 0; i < nin; i++) in[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < nw; i++) w[i] = (float)rng_normal(&r);
    for (int i = 0; i < O; i++) b[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < nout; i++) dout[i] = (float)rng_normal(&r);
    conv_ref_forward(rout, in, w, b, &d);
    conv_ref_backward(rdin, rdw, rdb, dout, in, w, &d);
    double worst = 0;
    for (int wino = 1; wino >= 0; wino--) {
        nn_conv_winograd = wino;
        float *o = wino ? out : out2, *di = wino ? din : din2, *dww = wino ? dw : dw2, *dbb = wino ? db : db2;
        float *scratch = malloc((conv2d_scratch_size(&d) + 1) * sizeof *scratch);
        conv2d_forward(o, in, w, b, &d, scratch);
        conv2d_backward(di, dww, dbb, dout, in, w, &d, scratch);
        free(scratch);
        double e = th_fmax(th_fmax(nerr_d(o, rout, nout), nerr_d(di, rdin, nin)), nerr_d(dww, rdw, nw));
        if (wino) worst = e;
        else *direct_err = e;
    }
    nn_conv_winograd = 1, nn_conv_group_cap = 0;
    free(in), free(w), free(b), free(out), free(dout), free(din), free(dw), free(db), free(out2), free(din2), free(dw2), free(db2);
    free(rout), free(rdin), free(rdw), free(rdb);
    return worst;
}

static void winograd_grid_cases(void) {
    const int CO[][2] = {{48, 48}, {64, 48}, {48, 72}}, sizes[][2] = {{4, 4}, {7, 7}, {9, 5}, {13, 6}, {32, 32}, {40, 36}, {3, 700}};
    double worst = 0, worst_direct = 0;
    char at[120] = "";
    int cases = 0;
    conv_dims probe = conv_dims_make(1, 48, 8, 8, 48, 3, 1, 1), small = conv_dims_make(1, 32, 8, 8, 48, 3, 1, 1);
    CHECK("a 3x3 same conv of 48 channels runs by Winograd, one of 32 does not", winograd3_applies(&probe) && !winograd3_applies(&small), "%d %d", winograd3_applies(&probe), winograd3_applies(&small));
    for (int cap = 0; cap <= 2; cap += 2)
        for (size_t k = 0; k < sizeof CO / sizeof *CO; k++)
            for (size_t s = 0; s < sizeof sizes / sizeof *sizes; s++) {
                /* the large cases once each (the reference loop is slow): 32 x 32; 40 x 36, whose
                 * second chunk of 64 tiles starts inside a tile row; 3 x 700, 175 tiles in one row */
                if (sizes[s][0] * sizes[s][1] > 500 && (cap || k)) continue;
                double de = 0, e = winograd_case(3, CO[k][0], CO[k][1], sizes[s][0], sizes[s][1], cap, 5000 + (uint64_t)cases, &de);
                if (!(e <= worst)) worst = e, snprintf(at, sizeof at, "C=%d O=%d %dx%d cap=%d", CO[k][0], CO[k][1], sizes[s][0], sizes[s][1], cap);
                worst_direct = th_fmax(worst_direct, de);
                cases++;
            }
    char what[300];
    snprintf(what, sizeof what, "Winograd F(4,3) conv over %d shapes (tile remainders, 2-image groups, chunks from inside a tile row, one long tile row): out, din, dw within 5e-5 of a direct loop (worst %.2g; direct path %.2g)",
             cases, worst, worst_direct);
    CHECK(what, worst < 5e-5 && worst_direct < 1e-5, "worst %.3g at %s", worst, at);
}

/* The cross-plane means and their backward, threaded above the grain, give
 * the same bits at one and two threads, and the means equal the spread
 * vectors of the aggregate (crossplane_forward, checked against PyTorch) */
static void crossplane_means_threads_case(void) {
    const int B = 3, C = 8, R = 32;
    size_t nx = (size_t)B * 3 * C * R * R, nm = (size_t)B * 3 * 2 * C * R;
    float *x = malloc(nx * sizeof *x), *g = malloc(nm * sizeof *g), *m[2], *dx[2];
    ts_rng r;
    rng_seed(&r, 91);
    for (size_t i = 0; i < nx; i++) x[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < nm; i++) g[i] = (float)rng_normal(&r);
    for (int k = 0; k < 2; k++) {
        nn_set_threads(k ? 1 : 2);
        m[k] = malloc(nm * sizeof(float)), dx[k] = calloc(nx, sizeof(float));
        crossplane_means(m[k], x, B, C, R);
        crossplane_means_backward(dx[k], g, B, C, R);
    }
    nn_set_threads(2);
    int same = !memcmp(m[0], m[1], nm * sizeof(float)) && !memcmp(dx[0], dx[1], nx * sizeof(float));
    CHECK("the cross-plane means and their backward give the same bits at one and two threads", same, "differ");
    /* the reference: the aggregate (checked against PyTorch above), whose channels C..3C of plane P are the spread means */
    float *agg = malloc(nx * 3 * sizeof *agg);
    crossplane_forward(agg, x, B, C, R);
    double worst = 0;
    for (int b = 0; b < B; b++)
        for (int P = 0; P < 3; P++)
            for (int slot = 0; slot < 2; slot++) {
                int rows = crossplane_along_rows(P, slot);
                for (int c = 0; c < C; c++)
                    for (int i = 0; i < R; i++) {
                        const float *a = agg + (((size_t)b * 3 + P) * 3 * C + (size_t)(slot + 1) * C + c) * R * R;
                        double want = rows ? a[(size_t)i * R] : a[i];
                        worst = th_fmax(worst, fabs(m[0][(((size_t)b * 3 + P) * 2 + slot) * C * R + (size_t)c * R + i] - want));
                    }
            }
    CHECK("the cross-plane means equal the aggregate's spread vectors", worst < 1e-6, "maxdiff %.2e", worst);
    free(agg);
    for (int k = 0; k < 2; k++) free(m[k]), free(dx[k]);
    free(x), free(g);
}

/* The Winograd path's bits do not depend on the thread count: each plane's
 * transforms are one thread's, each of the 36 GEMMs runs single-threaded. */
static void winograd_threads_case(void) {
    conv_dims d = conv_dims_make(4, 48, 13, 16, 56, 3, 1, 1);
    size_t nin = (size_t)d.B * d.C * d.H * d.W, nw = (size_t)d.O * d.C * 9, nout = (size_t)d.B * d.O * d.H * d.W;
    float *in = malloc(nin * sizeof *in), *w = malloc(nw * sizeof *w), *b = malloc(d.O * sizeof *b), *dout = malloc(nout * sizeof *dout);
    float *got[2][3];
    ts_rng r;
    rng_seed(&r, 77);
    for (size_t i = 0; i < nin; i++) in[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < nw; i++) w[i] = (float)rng_normal(&r);
    for (int i = 0; i < d.O; i++) b[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < nout; i++) dout[i] = (float)rng_normal(&r);
    for (int k = 0; k < 2; k++) {
        nn_set_threads(k ? 1 : 2);
        float *scratch = malloc((conv2d_scratch_size(&d) + 1) * sizeof *scratch);
        got[k][0] = malloc(nout * sizeof(float)), got[k][1] = calloc(nin, sizeof(float)), got[k][2] = calloc(nw, sizeof(float));
        conv2d_forward(got[k][0], in, w, b, &d, scratch);
        conv2d_backward(got[k][1], got[k][2], NULL, dout, in, w, &d, scratch);
        free(scratch);
    }
    nn_set_threads(2);
    int same = !memcmp(got[0][0], got[1][0], nout * sizeof(float)) && !memcmp(got[0][1], got[1][1], nin * sizeof(float)) &&
               !memcmp(got[0][2], got[1][2], nw * sizeof(float));
    CHECK("the Winograd conv gives the same bits at one and two threads (out, din, dw)", winograd3_applies(&d) && same, "applies %d, same %d",
          winograd3_applies(&d), same);
    for (int k = 0; k < 2; k++)
        for (int q = 0; q < 3; q++) free(got[k][q]);
    free(in), free(w), free(b), free(dout);
}

/* The Winograd path reads a block of input channels of a wider weight (rows
 * ldw apart, as the cross-plane conv does) and writes its gradient there:
 * the same bits as the compact weight, and the rest of the row untouched. */
static void winograd_ld_case(void) {
    conv_dims d = conv_dims_make(2, 48, 9, 12, 48, 3, 1, 1);
    int K = d.C * 9, ldw = K + 5 * 9;
    size_t nin = (size_t)d.B * d.C * d.H * d.W, nout = (size_t)d.B * d.O * d.H * d.W, nw = (size_t)d.O * K, nwide = (size_t)d.O * ldw;
    float *in = malloc(nin * sizeof *in), *w = malloc(nw * sizeof *w), *wide = malloc(nwide * sizeof *wide), *dout = malloc(nout * sizeof *dout);
    float *o1 = malloc(nout * sizeof *o1), *o2 = malloc(nout * sizeof *o2), *di1 = calloc(nin, sizeof *di1), *di2 = calloc(nin, sizeof *di2);
    float *dw1 = calloc(nw, sizeof *dw1), *dw2 = calloc(nwide, sizeof *dw2);
    ts_rng r;
    rng_seed(&r, 91);
    for (size_t i = 0; i < nin; i++) in[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < nwide; i++) wide[i] = (float)rng_normal(&r);
    for (int o = 0; o < d.O; o++) memcpy(w + (size_t)o * K, wide + (size_t)o * ldw, (size_t)K * sizeof *w);
    for (size_t i = 0; i < nout; i++) dout[i] = (float)rng_normal(&r);
    float *scratch = malloc((conv2d_scratch_size(&d) + 1) * sizeof *scratch);
    conv2d_forward(o1, in, w, NULL, &d, scratch);
    conv2d_backward(di1, dw1, NULL, dout, in, w, &d, scratch);
    conv2d_forward_ld(o2, in, wide, ldw, NULL, &d, scratch);
    conv2d_backward_ld(di2, dw2, NULL, dout, in, wide, ldw, &d, scratch);
    int same = !memcmp(o1, o2, nout * sizeof *o1) && !memcmp(di1, di2, nin * sizeof *di1), rest = 1;
    for (int o = 0; o < d.O; o++) {
        same &= !memcmp(dw1 + (size_t)o * K, dw2 + (size_t)o * ldw, (size_t)K * sizeof *dw1);
        for (int k = K; k < ldw; k++) rest &= dw2[(size_t)o * ldw + k] == 0.0f;
    }
    CHECK("the Winograd conv on a block of a wider weight (ldw) gives the compact weight's bits and leaves the rest of the rows alone",
          winograd3_applies(&d) && same && rest, "applies %d, same %d, rest %d", winograd3_applies(&d), same, rest);
    free(in), free(w), free(wide), free(dout), free(o1), free(o2), free(di1), free(di2), free(dw1), free(dw2), free(scratch);
}

/* The transforms a Winograd forward keeps for its backward give the bits of
 * computing them again: one group and several (a group cap of 2 over 5
 * images, the last group short), both gradients, each alone, a kept conv's
 * forward run twice before its backward (the second input wins), and the
 * scratch poisoned in between. */
static void winograd_keep_case(void) {
    conv_dims d = conv_dims_make(5, 48, 10, 13, 64, 3, 1, 1);
    size_t nin = (size_t)d.B * d.C * d.H * d.W, nw = (size_t)d.O * d.C * 9, nout = (size_t)d.B * d.O * d.H * d.W;
    float *in = malloc(nin * 4), *other = malloc(nin * 4), *w = malloc(nw * 4), *b = malloc(d.O * 4), *dout = malloc(nout * 4);
    ts_rng r;
    rng_seed(&r, 83);
    for (size_t i = 0; i < nin; i++) in[i] = (float)rng_normal(&r), other[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < nw; i++) w[i] = (float)rng_normal(&r);
    for (int i = 0; i < d.O; i++) b[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < nout; i++) dout[i] = (float)rng_normal(&r);
    int keep_cap = nn_conv_group_cap, same = 0, total = 0;
    char first[80] = "";
    for (int cap = 0; cap <= 2; cap += 2)
        for (int grads = 1; grads <= 3; grads++) { /* 1 din, 2 dw, 3 both */
            nn_conv_group_cap = cap;
            float *scratch = malloc((conv2d_scratch_size(&d) + 1) * 4), *keep = malloc((conv2d_keep_size(&d) + 1) * 4), *got[2][3];
            for (int k = 0; k < 2; k++) {
                got[k][0] = malloc(nout * 4), got[k][1] = calloc(nin, 4), got[k][2] = calloc(nw, 4);
                if (k) conv2d_forward_keep(got[k][0], other, w, d.C * 9, b, &d, scratch, keep); /* overwritten next */
                conv2d_forward_keep(got[k][0], in, w, d.C * 9, b, &d, scratch, k ? keep : NULL);
                if (k) /* the backward reads what was kept, nothing the forward left in the scratch */
                    for (size_t i = 0; i < conv2d_scratch_size(&d); i++) scratch[i] = NAN;
                conv2d_backward_keep(grads & 1 ? got[k][1] : NULL, grads & 2 ? got[k][2] : NULL, NULL, dout, in, w, d.C * 9, &d, scratch,
                                     k ? keep : NULL);
            }
            size_t len[3] = {nout, nin, nw};
            for (int q = 0; q < 3; q++) {
                total++;
                if (!memcmp(got[0][q], got[1][q], len[q] * 4)) same++;
                else if (!first[0]) snprintf(first, sizeof first, "%s with group cap %d, gradients %d", q ? q == 1 ? "din" : "dw" : "out", cap, grads);
            }
            for (int k = 0; k < 2; k++)
                for (int q = 0; q < 3; q++) free(got[k][q]);
            free(scratch), free(keep);
        }
    nn_conv_group_cap = keep_cap;
    CHECK("the Winograd transforms kept from the forward give the backward the bits of computing them again (one group and three, each gradient)",
          winograd3_applies(&d) && conv2d_keep_size(&d) > 0 && same == total, "%d of %d the same; first difference: %s", same, total, first);
    conv_dims direct = conv_dims_make(2, 32, 8, 8, 32, 3, 1, 1);
    CHECK("a conv Winograd does not run keeps nothing", conv2d_keep_size(&direct) == 0, "%zu floats", conv2d_keep_size(&direct));
    free(in), free(other), free(w), free(b), free(dout);
}

/* ---- the other kernels over grids of shapes: forward against a direct
 * loop in double, every gradient by finite differences (as ggml's
 * test-backend-ops): sizes around the vector widths, channel counts 3, 16
 * and 48, one and several groups, heads and images. The bounds sit an order
 * above the worst seen, so a gradient 1% off fails. */

typedef void (*ref_fn)(const opcase *c, double *out);

static void lin_ref(const opcase *c, double *out) {
    const int *d = c->dims;
    for (int n = 0; n < d[0]; n++)
        for (int o = 0; o < d[2]; o++) {
            double acc = c->t[2][o];
            for (int i = 0; i < d[1]; i++) acc += (double)c->t[0][n * d[1] + i] * c->t[1][o * d[1] + i];
            out[n * d[2] + o] = acc;
        }
}

static void gn_ref(const opcase *c, double *out) {
    const int *d = c->dims;
    int B = d[0], C = d[1], S = d[2], G = d[3], per = C / G;
    for (int b = 0; b < B; b++)
        for (int g = 0; g < G; g++) {
            const float *x = c->t[0] + ((size_t)b * C + (size_t)g * per) * S;
            double m = 0, v = 0;
            for (int i = 0; i < per * S; i++) m += x[i];
            m /= per * S;
            for (int i = 0; i < per * S; i++) v += (x[i] - m) * (x[i] - m);
            double rstd = 1 / sqrt(v / (per * S) + 1e-5);
            for (int k = 0; k < per; k++) {
                int ch = g * per + k;
                for (int i = 0; i < S; i++)
                    out[((size_t)b * C + ch) * S + i] = (x[k * S + i] - m) * rstd * c->t[1][ch] + c->t[2][ch];
            }
        }
}

static void gs_ref(const opcase *c, double *out) {
    const int *d = c->dims;
    int C = d[1], S = d[2];
    gn_ref(c, out);
    for (int b = 0; b < d[0]; b++)
        for (int ch = 0; ch < C; ch++)
            for (int i = 0; i < S; i++) {
                double *o = out + ((size_t)b * C + ch) * S + i, t = *o;
                if (c->nt > 3) {
                    const float *e = c->t[3] + (size_t)(b / d[4]) * GS_LD(C);
                    t = t * (1.0 + e[ch]) + e[C + ch];
                }
                *o = t / (1 + exp(-t));
            }
}

static void silu_ref(const opcase *c, double *out) {
    for (size_t i = 0; i < c->nout; i++) out[i] = c->t[0][i] / (1 + exp(-(double)c->t[0][i]));
}

static void up_ref(const opcase *c, double *out) {
    const int *d = c->dims;
    for (int q = 0; q < d[0]; q++)
        for (int y = 0; y < 2 * d[1]; y++)
            for (int x = 0; x < 2 * d[2]; x++) out[((size_t)q * 2 * d[1] + y) * 2 * d[2] + x] = c->t[0][((size_t)q * d[1] + y / 2) * d[2] + x / 2];
}

static void pool_ref(const opcase *c, double *out) {
    const int *d = c->dims;
    int Ho = d[1] / 2, Wo = d[2] / 2;
    for (int q = 0; q < d[0]; q++)
        for (int y = 0; y < Ho; y++)
            for (int x = 0; x < Wo; x++) {
                const float *p = c->t[0] + ((size_t)q * d[1] + 2 * y) * d[2] + 2 * x;
                out[((size_t)q * Ho + y) * Wo + x] = ((double)p[0] + p[1] + p[d[2]] + p[d[2] + 1]) / 4;
            }
}

/* QKVAttentionLegacy: per image and head, channels q, k, v of ch each */
static void att_ref(const opcase *c, double *out) {
    const int *d = c->dims;
    int B = d[0], H = d[1], ch = d[2], T = d[3];
    double *w = malloc((size_t)T * sizeof *w);
    for (int bh = 0; bh < B * H; bh++) {
        const float *q = c->t[0] + (size_t)bh * 3 * ch * T, *k = q + (size_t)ch * T, *v = k + (size_t)ch * T;
        for (int t = 0; t < T; t++) {
            double mx = -INFINITY, sum = 0;
            for (int s2 = 0; s2 < T; s2++) {
                double a = 0;
                for (int j = 0; j < ch; j++) a += (double)q[j * T + t] * k[j * T + s2];
                w[s2] = a / sqrt((double)ch);
                mx = fmax(mx, w[s2]);
            }
            for (int s2 = 0; s2 < T; s2++) sum += w[s2] = exp(w[s2] - mx);
            for (int j = 0; j < ch; j++) {
                double a = 0;
                for (int s2 = 0; s2 < T; s2++) a += w[s2] / sum * v[j * T + s2];
                out[((size_t)bh * ch + j) * T + t] = a;
            }
        }
    }
    free(w);
}

/* one grid point: random tensors of the sizes in tn, forward against the
 * reference, backward (onto prefilled gradients) by finite differences;
 * the errors into fwd_err and fd_err */
static void grid_point(opcase *c, const size_t *tn, size_t nout, ref_fn ref, uint64_t seed, double *fwd_err, double *fd_err) {
    ts_rng r;
    rng_seed(&r, seed);
    for (int i = 0; i < c->nt; i++) {
        c->tn[i] = tn[i];
        c->t[i] = malloc((tn[i] + 1) * sizeof(float)), c->g[i] = malloc((tn[i] + 1) * sizeof(float));
        for (size_t k = 0; k < tn[i]; k++) c->t[i][k] = (float)rng_normal(&r), c->g[i][k] = PREFILL;
    }
    c->nout = nout;
    c->out = calloc(nout + 1, sizeof(float)), c->dout = malloc((nout + 1) * sizeof(float));
    for (size_t k = 0; k < nout; k++) c->dout[k] = (float)rng_normal(&r);
    double *want = calloc(nout + 1, sizeof *want);
    c->fwd(c);
    ref(c, want);
    *fwd_err = nerr_d(c->out, want, nout);
    c->bwd(c);
    *fd_err = 0;
    for (int i = 0; i < c->nt; i++) {
        for (size_t k = 0; k < tn[i]; k++) c->g[i][k] -= PREFILL;
        *fd_err = th_fmax(*fd_err, fd_error(c, i, tn[i]));
    }
    for (int i = 0; i < c->nt; i++) free(c->t[i]), free(c->g[i]);
    free(c->out), free(c->dout), free(want);
}

/* the worst errors over an op's grid, and where */
typedef struct {
    int points;
    double fwd, fd;
    char fwd_at[96], fd_at[96];
} grid_worst;

static void grid_note(grid_worst *w, double fe, double de, const opcase *c) {
    char at[96];
    snprintf(at, sizeof at, "dims %d %d %d %d", c->dims[0], c->dims[1], c->dims[2], c->dims[3]);
    if (!(fe <= w->fwd)) w->fwd = fe, snprintf(w->fwd_at, sizeof w->fwd_at, "%s", at);
    if (!(de <= w->fd)) w->fd = de, snprintf(w->fd_at, sizeof w->fd_at, "%s", at);
    w->points++;
}

static void grid_report(const char *op, const char *shapes, const grid_worst *w, double fd_tol) {
    char what[300];
    snprintf(what, sizeof what, "%s over %d shapes (%s): forward within 1e-5 of a direct loop (worst %.2e)", op, w->points, shapes, w->fwd);
    CHECK(what, w->fwd <= 1e-5 && w->points > 0, "worst %.3g at %s", w->fwd, w->fwd_at);
    snprintf(what, sizeof what, "%s over %d shapes: every gradient by finite differences (worst %.2e)", op, w->points, w->fd);
    CHECK(what, w->fd <= fd_tol && w->points > 0, "worst %.3g at %s", w->fd, w->fd_at);
}

static void op_grid_cases(void) {
    grid_worst w = {0};
    const int Ns[] = {1, 7, 33}, Ins[] = {3, 16, 48}, Os[] = {5, 16};
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++)
            for (int o = 0; o < 2; o++) {
                opcase c = {.nt = 3, .dims = {Ns[a], Ins[b], Os[o]}, .fwd = lin_f, .bwd = lin_b};
                size_t tn[3] = {(size_t)Ns[a] * Ins[b], (size_t)Os[o] * Ins[b], (size_t)Os[o]};
                double fe, de;
                grid_point(&c, tn, (size_t)Ns[a] * Os[o], lin_ref, 11 + (uint64_t)w.points, &fe, &de);
                grid_note(&w, fe, de, &c);
            }
    grid_report("linear", "N 1/7/33, in 3/16/48, out 5/16", &w, 1e-3);

    memset(&w, 0, sizeof w);
    const int CG[][2] = {{3, 1}, {16, 4}, {48, 16}, {64, 32}}, Ss[] = {1, 45, 49};
    for (int B = 1; B <= 3; B += 2)
        for (int k = 0; k < 4; k++)
            for (int si = 0; si < 3; si++) {
                int C = CG[k][0], G = CG[k][1], S = Ss[si];
                opcase c = {.nt = 3, .dims = {B, C, S, G}, .fwd = gn_f, .bwd = gn_b};
                c.save_a = malloc((size_t)B * G * sizeof(float)), c.save_b = malloc((size_t)B * G * sizeof(float));
                size_t tn[3] = {(size_t)B * C * S, (size_t)C, (size_t)C};
                double fe, de;
                grid_point(&c, tn, tn[0], gn_ref, 23 + (uint64_t)w.points, &fe, &de);
                grid_note(&w, fe, de, &c);
                free(c.save_a), free(c.save_b);
            }
    grid_report("groupnorm", "B 1/3, C/groups 3/1 16/4 48/16 64/32, H*W 1/45/49", &w, 3e-3);

    /* H*W 3, not 1: a group of two values normalises to about +-1 whatever
     * they are, so its input gradient is near zero and finite differences
     * of a 1e-2 step measure the step, not the gradient */
    memset(&w, 0, sizeof w);
    const int Sf[] = {3, 45, 49};
    for (int k = 0; k < 4; k++)
        for (int si = 0; si < 3; si++)
            for (int mode = 0; mode < 3; mode++) { /* no scale-shift; a row per image; a row per three images */
                int C = CG[k][0], G = CG[k][1], S = Sf[si], planes = mode == 2 ? 3 : 1, B = 3 * planes; /* three triplanes */
                opcase c = {.nt = mode ? 4 : 3, .dims = {B, C, S, G, planes}, .fwd = gs_f, .bwd = gs_b};
                size_t n = (size_t)B * C * S;
                c.save_a = malloc((size_t)B * G * sizeof(float)), c.save_b = malloc((size_t)B * G * sizeof(float));
                c.scratch = malloc(2 * (n + 1) * sizeof(float));
                size_t tn[4] = {n, (size_t)C, (size_t)C, (size_t)(B / planes) * GS_LD(C)};
                double fe, de;
                grid_point(&c, tn, n, gs_ref, 29 + (uint64_t)w.points, &fe, &de);
                grid_note(&w, fe, de, &c);
                free(c.save_a), free(c.save_b), free(c.scratch);
            }
    grid_report("groupnorm + scale-shift + silu", "B 3 or 6, C/groups 3/1 16/4 48/16 64/32, H*W 3/45/49, no / per-image / per-triplane scale-shift", &w,
                3e-3);

    memset(&w, 0, sizeof w);
    for (int B = 1; B <= 2; B++)
        for (int H = 1; H <= 3; H += 2)
            for (int ch = 3; ch <= 16; ch += 13)
                for (int T = 1; T <= 45; T = T == 1 ? 7 : T == 7 ? 45 : 99) {
                    opcase c = {.nt = 1, .dims = {B, H, ch, T}, .fwd = att_f, .bwd = att_b};
                    c.save_a = malloc((size_t)B * H * T * T * sizeof(float)), c.scratch = malloc((attention_scratch_size(T) + 1) * sizeof(float));
                    size_t tn[1] = {(size_t)B * H * 3 * ch * T};
                    double fe, de;
                    grid_point(&c, tn, (size_t)B * H * ch * T, att_ref, 37 + (uint64_t)w.points, &fe, &de);
                    grid_note(&w, fe, de, &c);
                    free(c.save_a), free(c.scratch);
                }
    grid_report("attention", "B 1/2, heads 1/3, channels 3/16, T 1/7/45", &w, 1e-3);

    memset(&w, 0, sizeof w);
    const size_t ns[] = {1, 7, 16, 33, 1000};
    for (int k = 0; k < 5; k++) {
        opcase c = {.nt = 1, .dims = {(int)ns[k]}, .fwd = silu_f, .bwd = silu_b};
        double fe, de;
        grid_point(&c, &ns[k], ns[k], silu_ref, 41 + (uint64_t)k, &fe, &de);
        grid_note(&w, fe, de, &c);
    }
    grid_report("silu", "1/7/16/33/1000 values", &w, 1e-3);

    memset(&w, 0, sizeof w);
    grid_worst wp = {0};
    const int HW[][2] = {{2, 2}, {4, 6}, {6, 10}, {3, 5}};
    for (int BC = 1; BC <= 5; BC += 4)
        for (int k = 0; k < 4; k++) {
            int H = HW[k][0], W = HW[k][1];
            opcase c = {.nt = 1, .dims = {BC, H, W}, .fwd = up_f, .bwd = up_b};
            size_t tn = (size_t)BC * H * W;
            double fe, de;
            grid_point(&c, &tn, 4 * tn, up_ref, 53 + (uint64_t)w.points, &fe, &de);
            grid_note(&w, fe, de, &c);
            if (H % 2 || W % 2) continue;
            opcase p = {.nt = 1, .dims = {BC, H, W}, .fwd = pool_f, .bwd = pool_b};
            grid_point(&p, &tn, tn / 4, pool_ref, 59 + (uint64_t)wp.points, &fe, &de);
            grid_note(&wp, fe, de, &p);
        }
    grid_report("upsample2x", "1/5 images of 2x2 4x6 6x10 3x5", &w, 1e-3);
    grid_report("avgpool2x", "1/5 images of 2x2 4x6 6x10", &wp, 1e-3);
}

int main(void) {
    TEST_BEGIN();
    triplane_regs_cases();
    mirror_cases();
    ts_err e = {0};
    if (h5_open_read(&F, FIX, &e)) { printf("FAIL fixtures: %s\n", e.msg); return 1; }
    /* each vector path and thread count (one thread takes a conv image by
     * image, two batch the images into one GEMM) */
    vmath_cases();
    diffusion_cases();
    isa_level best = isa_best();
    const struct {
        isa_level isa;
        int threads;
    } runs[] = {{best, 2}, {best, 1}, {ISA_PORTABLE, 2}};
    for (size_t k = 0; k < sizeof runs / sizeof *runs; k++) {
        isa_force(runs[k].isa);
        nn_set_threads(runs[k].threads);
        printf("-- kernels: %s, %d thread%s\n", isa_name(isa_current()), runs[k].threads, runs[k].threads > 1 ? "s" : "");
        kernel_cases();
        conv_grid_cases();
        same_conv_blocks_case();
        gn_silu_bits_case();
        linear_threaded_bias_case();
        triplane_sample_threads_case();
        winograd_grid_cases();
        op_grid_cases();
    }
    isa_force(best);
    winograd_threads_case();
    crossplane_means_threads_case();
    winograd_ld_case();
    winograd_keep_case();
    h5_close(&F);

    /* a fixture that is not there is named */
    float *d = NULL;
    ts_err e2 = {0};
    h5_open_read(&F, FIX, &e2);
    int rc = h5_read_f32(&F, "linear/nothing", &d, NULL, NULL, NULL, &e2);
    CHECK("a missing dataset is named", rc == TS_EINPUT && strstr(e2.msg, "linear/nothing"), "rc %d: %s", rc, e2.msg);
    h5_close(&F);
    ts_err e3 = {0};
    rc = h5_open_read(&F, "tests/data/nn/none.h5", &e3);
    CHECK("a missing file is named", rc == TS_EINPUT && strstr(e3.msg, "none.h5"), "rc %d: %s", rc, e3.msg);
    return TEST_END();
}
