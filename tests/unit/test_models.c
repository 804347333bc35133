/* Whole models against PyTorch: the fixture (tests/reference/
 * make_model_fixtures.py -> tests/data/nn/models.h5) holds guided-diffusion
 * state_dicts with random weights, an input, the output, an upstream
 * gradient and every gradient. The C model loads the weights by name,
 * and its output, input gradient and every parameter gradient must match
 * to a normalized error of 1e-4. */
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/isa.h"
#include "nn/gemm.h"
#include "nn/h5.h"
#include "nn/mlp.h"
#include "nn/ops.h"
#include "nn/optim.h"
#include "nn/unet.h"
#include "testhelp.h"

#define FIX "tests/data/nn/models.h5"
#define MODEL_TOL 1e-4

#define nerr th_normalized_error

static float *get(h5file *f, const char *grp, const char *name, size_t *n) {
    char path[256];
    snprintf(path, sizeof path, "%s/%s", grp, name);
    float *d = NULL;
    ts_err e = {0};
    if (h5_read_f32(f, path, &d, n, NULL, NULL, &e)) { printf("  fixture: %s\n", e.msg); exit(1); }
    return d;
}

static unet_config small_config(int cross, int scale_shift, int updown, int mult1) {
    unet_config c = {0};
    c.in_channels = c.out_channels = cross ? 4 : 12;
    c.model_channels = 32;
    c.num_res_blocks = 1;
    c.levels = 2;
    c.channel_mult[0] = 1, c.channel_mult[1] = mult1;
    c.n_attention = 1, c.attention_ds[0] = 2;
    c.num_head_channels = 16;
    c.use_scale_shift_norm = scale_shift, c.resblock_updown = updown, c.cross = cross;
    return c;
}

static void unet_case(const char *grp, int cross, int ss, int updown, int mult1, int encoder) {
    h5file f;
    ts_err e = {0};
    if (h5_open_read(&f, FIX, &e)) { printf("FAIL fixtures: %s\n", e.msg); exit(1); }
    unet u;
    unet_config c = small_config(cross, ss, updown, mult1);
    if (encoder) c.encoder = 1, c.image_size = 8, c.out_channels = 2;
    int rc = unet_build(&u, &c, &e);
    char what[200], pg[64];
    snprintf(pg, sizeof pg, "%s/params", grp);
    if (!rc) rc = arena_load(&u.arena, FIX, pg, NULL, &e);
    snprintf(what, sizeof what, "%s: builds and loads the state_dict by name", grp);
    CHECK(what, rc == 0, "%s", e.msg);
    if (rc) { h5_close(&f); return; }
    size_t n, nt, nparams_ref;
    float *np = get(&f, grp, "nparams", &nparams_ref);
    size_t count = 0;
    for (size_t i = 0; i < u.arena.np; i++) count += u.arena.p[i].n;
    snprintf(what, sizeof what, "%s: parameter count equals PyTorch's (%zu)", grp, count);
    CHECK(what, (double)count == np[0], "ours %zu, PyTorch %.0f", count, np[0]);
    size_t nout;
    float *x = get(&f, grp, "x", &n), *t = get(&f, grp, "t", &nt), *out = get(&f, grp, "out", &nout), *dout = get(&f, grp, "dout", &nout),
          *dx = get(&f, grp, "dx", &n);
    int planes = cross ? 3 : 1;
    t4 xin = {x, (int)nt * planes, c.in_channels, 8, 8};
    t4 y = unet_forward(&u, xin, t, NULL);
    double ef = nerr(y.d, out, t4_len(y));
    snprintf(what, sizeof what, "%s forward matches PyTorch (maxdiff %.2e)", grp, ef);
    CHECK(what, ef <= MODEL_TOL && t4_len(y) == nout, "normalized error %.3g, %zu outputs (want %zu)", ef, t4_len(y), nout);
    arena_zero_grad(&u.arena);
    t4 dyt = y;
    dyt.d = dout;
    t4 g = unet_backward(&u, dyt);
    double ex = nerr(g.d, dx, n);
    snprintf(what, sizeof what, "%s input gradient matches PyTorch (maxdiff %.2e)", grp, ex);
    CHECK(what, ex <= MODEL_TOL, "normalized error %.3g", ex);
    /* A conv bias right before GroupNorm with one channel per group has a
     * gradient of exactly 0 in theory; both sides then hold rounding noise.
     * So each tensor's error is normalized by its largest gradient, but by
     * no less than 1e-3 of the model's largest. */
    double gmax = 0;
    for (size_t i = 0; i < u.arena.np; i++) {
        char name[160];
        snprintf(name, sizeof name, "grads/%s", u.arena.p[i].name);
        size_t m;
        float *ref = get(&f, grp, name, &m);
        for (size_t k = 0; k < m; k++) gmax = fmax(gmax, fabs(ref[k]));
        free(ref);
    }
    double worst = 0;
    const char *worst_name = "";
    for (size_t i = 0; i < u.arena.np; i++) {
        char name[160];
        snprintf(name, sizeof name, "grads/%s", u.arena.p[i].name);
        size_t m;
        float *ref = get(&f, grp, name, &m);
        const float *got = arena_g(&u.arena, u.arena.p[i].off);
        double md = 0, mr = 0;
        for (size_t k = 0; k < m; k++) md = th_fmax(md, fabs((double)got[k] - ref[k])), mr = th_fmax(mr, fabs(ref[k]));
        double er = md / fmax(mr, 1e-3 * gmax);
        if (er > worst) worst = er, worst_name = u.arena.p[i].name;
        if (er > MODEL_TOL) printf("  %s: %.3g\n", u.arena.p[i].name, er);
        free(ref);
    }
    snprintf(what, sizeof what, "%s: all %zu parameter gradients match PyTorch (maxdiff %.2e)", grp, u.arena.np, worst);
    CHECK(what, worst <= MODEL_TOL, "worst %s: %.3g", worst_name, worst);
    free(np), free(x), free(t), free(out), free(dout), free(dx);
    unet_free(&u);
    h5_close(&f);
}

/* compares every parameter gradient of an arena with "<grp>/grads/<name>"
 * (parameters without one in the fixture get no gradient: must be zero) */
static void compare_grads(h5file *f, const char *grp, const nn_arena *a) {
    double worst = 0;
    const char *worst_name = "";
    for (size_t i = 0; i < a->np; i++) {
        char name[200];
        snprintf(name, sizeof name, "%s/grads/%s", grp, a->p[i].name);
        const float *got = a->grads + a->p[i].off;
        double er;
        if (h5_exists(f, name)) {
            size_t m;
            float *ref = get(f, grp, name + strlen(grp) + 1, &m);
            er = nerr(got, ref, m);
            free(ref);
        } else {
            er = 0;
            for (size_t k = 0; k < a->p[i].n; k++) er = th_fmax(er, fabs(got[k]));
        }
        if (er > worst) worst = er, worst_name = a->p[i].name;
    }
    char what[200];
    snprintf(what, sizeof what, "%s: all %zu parameter gradients match PyTorch (maxdiff %.2e)", grp, a->np, worst);
    CHECK(what, worst <= MODEL_TOL, "worst %s: %.3g", worst_name, worst);
}

static void pointnet_case(void) {
    h5file f;
    ts_err e = {0};
    h5_open_read(&f, FIX, &e);
    pointnet p;
    int mlp[3] = {16, 32, 64}, fc[2] = {32, 16};
    int rc = pointnet_build(&p, mlp, fc, 5, 1, &e);
    if (!rc) rc = arena_load(&p.arena, FIX, "pointnet/params", NULL, &e);
    CHECK("pointnet: builds and loads by name", rc == 0, "%s", e.msg);
    size_t n, no;
    float *pts = get(&f, "pointnet", "pts", &n), *out = get(&f, "pointnet", "out", &no), *dout = get(&f, "pointnet", "dout", &no);
    float *lg = pointnet_forward(&p, pts, 3, 50);
    double ef = nerr(lg, out, no);
    char what[120];
    snprintf(what, sizeof what, "pointnet forward matches PyTorch (maxdiff %.2e)", ef);
    CHECK(what, ef <= MODEL_TOL, "normalized error %.3g", ef);
    arena_zero_grad(&p.arena);
    pointnet_backward(&p, dout);
    compare_grads(&f, "pointnet", &p.arena);
    free(pts), free(out), free(dout);
    pointnet_free(&p);
    h5_close(&f);
}

static void decoder_case(void) {
    h5file f;
    ts_err e = {0};
    h5_open_read(&f, FIX, &e);
    decoder d;
    int rc = decoder_build(&d, 4, 8, 16, 128, 1, &e);
    if (!rc) rc = arena_load(d.a, FIX, "decoder/params", NULL, &e);
    CHECK("decoder: builds and loads by name", rc == 0, "%s", e.msg);
    size_t n, no, np;
    float *planes = get(&f, "decoder", "planes", &np), *pts = get(&f, "decoder", "points", &n), *out = get(&f, "decoder", "out", &no),
          *dout = get(&f, "decoder", "dout", &no), *dplanes_ref = get(&f, "decoder", "dplanes", &np);
    float *y = decoder_forward(&d, planes, pts, n / 3);
    double ef = nerr(y, out, no);
    char what[120];
    snprintf(what, sizeof what, "decoder forward matches PyTorch (maxdiff %.2e)", ef);
    CHECK(what, ef <= MODEL_TOL, "normalized error %.3g", ef);
    arena_zero_grad(d.a);
    float *dpl = calloc(np, sizeof *dpl);
    decoder_backward(&d, dout, dpl);
    double ep = nerr(dpl, dplanes_ref, np);
    snprintf(what, sizeof what, "decoder gradient to the planes matches PyTorch (maxdiff %.2e)", ep);
    CHECK(what, ep <= MODEL_TOL, "normalized error %.3g", ep);
    compare_grads(&f, "decoder", d.a);
    free(planes), free(pts), free(out), free(dout), free(dplanes_ref), free(dpl);
    decoder_free(&d);
    h5_close(&f);
}

/* ---- training: a tiny cross-plane UNet, one fixed batch */

typedef struct {
    float *x, *target, *t, *dy;
    int B, C, R;
} batch;

static batch make_batch(uint64_t seed) {
    batch b = {0};
    b.B = 2, b.C = 4, b.R = 8;
    size_t n = (size_t)b.B * 3 * b.C * b.R * b.R;
    b.x = malloc(n * sizeof(float)), b.target = malloc(n * sizeof(float)), b.dy = malloc(n * sizeof(float)), b.t = malloc(2 * sizeof(float));
    ts_rng r;
    rng_seed(&r, seed);
    for (size_t i = 0; i < n; i++) b.x[i] = (float)rng_normal(&r), b.target[i] = (float)rng_normal(&r);
    b.t[0] = 10, b.t[1] = 500;
    return b;
}

static void free_batch(batch *b) { free(b->x), free(b->target), free(b->dy), free(b->t); }

static unet_config tiny_config(float dropout) {
    unet_config c = {0};
    c.in_channels = c.out_channels = 4;
    c.model_channels = 32;
    c.num_res_blocks = 1;
    c.levels = 2;
    c.channel_mult[0] = 1, c.channel_mult[1] = 1;
    c.n_attention = 1, c.attention_ds[0] = 2;
    c.num_head_channels = 32;
    c.use_scale_shift_norm = 1, c.cross = 1, c.dropout = dropout;
    return c;
}

/* one step: loss, backward, clip, Adam, EMA; returns the loss */
static double train_step(unet *u, batch *b, ts_rng *rng, long step) {
    t4 x = {b->x, 3 * b->B, b->C, b->R, b->R};
    arena_zero_grad(&u->arena);
    t4 y = unet_forward(u, x, b->t, rng);
    size_t n = t4_len(y);
    double loss = mse_forward(y.d, b->target, n);
    memset(b->dy, 0, n * sizeof(float));
    mse_backward(b->dy, y.d, b->target, n, 1.0f);
    t4 dy = y;
    dy.d = b->dy;
    unet_backward(u, dy);
    nn_arena *a = &u->arena;
    clip_grad_norm(a->grads, a->total, 1.0);
    adam_config ac = adam_defaults(2e-3f);
    adam_step(a->params, a->grads, a->m, a->v, a->total, &ac, step);
    ema_update(a->ema, a->params, a->total, 0.99f);
    return loss;
}

static void test_overfit(void) {
    unet u;
    ts_err e = {0};
    unet_config c = tiny_config(0);
    int rc = unet_build(&u, &c, &e);
    CHECK("tiny cross-plane UNet builds", rc == 0, "%s", e.msg);
    if (rc) return;
    unet_reset(&u, 7);
    batch b = make_batch(5);
    double first = 0, last = 0;
    long steps = 60;
    for (long s = 1; s <= steps; s++) {
        double l = train_step(&u, &b, NULL, s);
        if (s == 1) first = l;
        last = l;
    }
    printf("  overfit: loss %.4g -> %.4g in %ld steps\n", first, last, steps);
    CHECK("a tiny UNet overfits one batch: loss falls 100x", last < first / 100, "loss %.4g -> %.4g", first, last);
    unet_free(&u);
    free_batch(&b);
}

/* N steps straight == N/2, save the training state, load it into a new
 * model, N/2 more: bitwise, dropout (and so the RNG) included */
static void test_resume_bitwise(void) {
    const long N = 8;
    unet a, b;
    ts_err e = {0};
    unet_config c = tiny_config(0.1f);
    unet_build(&a, &c, &e);
    unet_reset(&a, 3);
    batch d = make_batch(9);
    ts_rng r;
    rng_seed(&r, 11);
    for (long s = 1; s <= N; s++) train_step(&a, &d, &r, s);

    unet_build(&b, &c, &e);
    unet_reset(&b, 3);
    ts_rng r2;
    rng_seed(&r2, 11);
    for (long s = 1; s <= N / 2; s++) train_step(&b, &d, &r2, s);
    char path[] = "/tmp/ts-state-XXXXXX";
    int fd = mkstemp(path);
    close(fd);
    long long order[3] = {2, 0, 1};
    nn_train_state st = {N / 2, r2, order, 3};
    int rc = arena_save_state(&b.arena, path, &st, "model_channels: 32\n", &e);
    unet_free(&b);
    unet_build(&b, &c, &e);
    unet_reset(&b, 99); /* different weights: the load must replace them all */
    long long step = 0, *extra = NULL;
    size_t nextra = 0;
    ts_rng r3;
    if (!rc) rc = arena_load_state(&b.arena, path, &step, &r3, &extra, &nextra, &e);
    CHECK("training state saves and loads", rc == 0 && step == N / 2 && nextra == 3 && extra && extra[0] == 2 && extra[2] == 1, "rc %d %s step %lld",
          rc, e.msg, step);
    h5file hf;
    char *cfg = NULL;
    int ok = !h5_open_read(&hf, path, &e) && !h5_get_attr(&hf, "config", &cfg, &e) && !strcmp(cfg, "model_channels: 32\n") &&
             h5_exists(&hf, "weights/out.2.weight") && h5_exists(&hf, "ema/out.2.weight") && h5_exists(&hf, "adam/m/out.2.weight") &&
             h5_exists(&hf, "adam/v/out.2.weight");
    CHECK("checkpoint layout: /weights, /ema, /adam/{m,v}, config attribute", ok, "%s", e.msg);
    free(cfg);
    h5_close(&hf);
    for (long s = step + 1; s <= N; s++) train_step(&b, &d, &r3, s);
    size_t bytes = a.arena.total * sizeof(float);
    CHECK("N steps = N/2 + save + load + N/2, bitwise (weights, EMA, moments)",
          !memcmp(a.arena.params, b.arena.params, bytes) && !memcmp(a.arena.ema, b.arena.ema, bytes) && !memcmp(a.arena.m, b.arena.m, bytes) &&
              !memcmp(a.arena.v, b.arena.v, bytes),
          "differ");

    /* a checkpoint of another shape is refused, naming the tensor, and changes nothing */
    unet w;
    unet_config cw = c;
    cw.in_channels = cw.out_channels = 8;
    unet_build(&w, &cw, &e);
    float keep = w.arena.params[0];
    ts_err e2 = {0};
    rc = arena_load_state(&w.arena, path, &step, &r3, NULL, NULL, &e2);
    CHECK("a checkpoint of other shapes is refused, naming the tensor and both shapes",
          rc == TS_EINPUT && strstr(e2.msg, "weights/input_blocks.0.0.weight") && strstr(e2.msg, "[32, 12, 3, 3]") && strstr(e2.msg, "[32, 24, 3, 3]") &&
              w.arena.params[0] == keep,
          "rc %d: %s", rc, e2.msg);
    unlink(path);
    free(extra);
    unet_free(&w);
    unet_free(&a);
    unet_free(&b);
    free_batch(&d);
}

/* the tiny UNet after `steps` training steps (0: one forward and backward);
 * returns its parameters, or with steps 0 its gradients */
static float *after_steps_of(const unet_config *c, int steps, size_t *kept_bytes) {
    unet u;
    ts_err e = {0};
    if (unet_build(&u, c, &e)) return NULL;
    unet_reset(&u, 7);
    batch b = make_batch(5);
    if (steps)
        for (long s = 1; s <= steps; s++) train_step(&u, &b, NULL, s);
    else {
        t4 x = {b.x, 3 * b.B, b.C, b.R, b.R};
        arena_zero_grad(&u.arena);
        t4 y = unet_forward(&u, x, b.t, NULL);
        memset(b.dy, 0, t4_len(y) * sizeof(float));
        mse_backward(b.dy, y.d, b.target, t4_len(y), 1.0f);
        y.d = b.dy;
        unet_backward(&u, y);
    }
    float *p = malloc(u.arena.total * sizeof *p);
    if (p) memcpy(p, steps ? u.arena.params : u.arena.grads, u.arena.total * sizeof *p);
    if (kept_bytes) *kept_bytes = nn_conv_kept_bytes();
    unet_free(&u);
    free_batch(&b);
    return p;
}

static float *after_steps(int steps) {
    unet_config c = tiny_config(0);
    return after_steps_of(&c, steps, NULL);
}

/* A UNet whose convs run by Winograd (64 channels) trains to the same bits
 * whether its convs keep their transforms for the backward or not, and the
 * budget bounds what they keep. */
static void test_conv_keep(void) {
    unet_config c = tiny_config(0);
    c.model_channels = 64, c.num_head_channels = 64;
    size_t keep_budget = nn_conv_keep_budget, kept = 0, none = 1, small = 1;
    float *with = after_steps_of(&c, 3, &kept);
    nn_conv_keep_budget = 0;
    float *without = after_steps_of(&c, 3, &none);
    nn_conv_keep_budget = kept / 2;
    float *half = after_steps_of(&c, 3, &small);
    nn_conv_keep_budget = keep_budget;
    unet u;
    ts_err e = {0};
    unet_build(&u, &c, &e);
    size_t n = u.arena.total;
    unet_free(&u);
    CHECK("three training steps of a 64-channel UNet: the bits whether its convs keep Winograd's transforms or not (or half of them)",
          with && without && half && !memcmp(with, without, n * sizeof *with) && !memcmp(with, half, n * sizeof *with), "differ");
    CHECK("the convs keep transforms within the budget, none at 0, at most half at half of it", kept > 0 && none == 0 && small <= kept / 2,
          "kept %zu bytes, %zu at 0, %zu at half", kept, none, small);
    CHECK("freeing the model returns what its convs kept", nn_conv_kept_bytes() == 0, "%zu bytes still counted", nn_conv_kept_bytes());
    free(with), free(without), free(half);
}

/* The vector paths give the bits of the portable one; another thread count
 * may round differently (GEMM splits, conv batching), but the gradients
 * agree. (Not the weights after Adam steps: Adam turns a rounding
 * difference in a near-zero gradient into a different step.) */
static void test_paths_agree(void) {
    unet_config c = tiny_config(0);
    unet u;
    ts_err e = {0};
    unet_build(&u, &c, &e);
    size_t n = u.arena.total;
    unet_free(&u);
    isa_level best = isa_best();
    nn_set_threads(2);
    float *a = after_steps(3), *g2 = after_steps(0);
    isa_force(ISA_PORTABLE);
    float *b = after_steps(3);
    isa_force(best);
    nn_set_threads(1);
    float *g1 = after_steps(0);
    nn_set_threads(2);
    char what[160];
    snprintf(what, sizeof what, "three training steps: %s kernels give the portable ones' bits", isa_name(best));
    CHECK(what, a && b && !memcmp(a, b, n * sizeof *a), "differ");
    double ne = g1 && g2 ? nerr(g1, g2, n) : 1;
    snprintf(what, sizeof what, "gradients at 1 and 2 threads agree (maxdiff %.2e)", ne);
    CHECK(what, ne <= MODEL_TOL, "normalized error %.3g", ne);
    free(a), free(b), free(g1), free(g2);
}

/* one forward and backward with dropout: the output and the gradients,
 * copied; NULL where the model ran out of memory */
static int fwd_bwd(unet *u, batch *b, uint64_t seed, float **out, float **grads) {
    ts_rng r;
    rng_seed(&r, seed);
    t4 x = {b->x, 3 * b->B, b->C, b->R, b->R};
    arena_zero_grad(&u->arena);
    t4 y = unet_forward(u, x, b->t, &r);
    if (!y.d) return -1;
    size_t n = t4_len(y);
    if (out) *out = malloc(n * sizeof(float)), memcpy(*out, y.d, n * sizeof(float));
    memset(b->dy, 0, n * sizeof(float));
    mse_backward(b->dy, y.d, b->target, n, 1.0f);
    y.d = b->dy;
    if (!unet_backward(u, y).d) return -2;
    if (grads) *grads = malloc(u->arena.total * sizeof(float)), memcpy(*grads, u->arena.grads, u->arena.total * sizeof(float));
    return 0;
}

static void set_alloc_budget(long n) {
    char v[32];
    snprintf(v, sizeof v, "%ld", n);
    setenv("TS_FAIL_ALLOC_AFTER", v, 1);
    ts_alloc_fault_init();
}

/* The reserve pass sizes every buffer: the calls after it allocate nothing
 * and give the bits of a model without it. Running out of memory at any
 * buffer of a forward or backward returns NULL with a message, and the same
 * model runs correctly once memory is back. */
static void test_reserve_and_out_of_memory(void) {
    unet_config c = tiny_config(0.1f);
    batch b = make_batch(3);
    unet plain, reserved;
    ts_err e = {0};
    float *y0 = NULL, *g0 = NULL, *y1 = NULL, *g1 = NULL;
    unet_build(&plain, &c, &e);
    unet_reset(&plain, 7);
    size_t before = nn_buf_growths;
    int rc0 = fwd_bwd(&plain, &b, 11, &y0, &g0);
    size_t growths = nn_buf_growths - before; /* every buffer a fresh model grows */
    size_t ny = (size_t)b.B * 3 * b.C * b.R * b.R, np = plain.arena.total;
    unet_free(&plain);
    unet_build(&reserved, &c, &e);
    unet_reset(&reserved, 7);
    int rr = unet_reserve(&reserved, b.B + 1, b.R, 1, &e);
    int grads_zero = 1;
    for (size_t i = 0; i < np; i++) grads_zero &= reserved.arena.grads[i] == 0;
    size_t grown = nn_buf_growths;
    int rc1 = fwd_bwd(&reserved, &b, 11, &y1, &g1);
    CHECK("unet_reserve: the gradients are left zero", rr == 0 && grads_zero, "rc %d %s", rr, e.msg);
    CHECK("after unet_reserve(B + 1) a forward and backward at B grow no buffer", !rc1 && nn_buf_growths == grown, "rc %d, %zu growths",
          rc1, nn_buf_growths - grown);
    CHECK("... and give the bits of the model without a reserve (dropout's draws included)",
          !rc0 && y0 && y1 && g0 && g1 && !memcmp(y0, y1, ny * sizeof *y0) && !memcmp(g0, g1, np * sizeof *g0), "differ");
    unet_free(&reserved);

    unet u;
    unet_build(&u, &c, &e);
    unet_reset(&u, 7);
    int fails_fwd = 0, fails_bwd = 0, k;
    for (k = 0; k < 4000; k++) {
        set_alloc_budget(k > 0); /* then one buffer further each time: the one after it fails */
        int rc = fwd_bwd(&u, &b, 11, NULL, NULL);
        set_alloc_budget(-1);
        if (!rc) break;
        fails_fwd += rc == -1, fails_bwd += rc == -2;
    }
    ts_err m = {0};
    nn_out_of_memory(&m, "the test's forward");
    /* the model keeps what it grew, so each try fails at the next buffer */
    CHECK("out of memory in the forward and in the backward return NULL, at every buffer in turn",
          fails_fwd > 0 && fails_bwd > 0 && (size_t)(fails_fwd + fails_bwd) == growths, "%d forward, %d backward failures, %zu buffers", fails_fwd,
          fails_bwd, growths);
    CHECK("... with a message that names the call", m.code == TS_EINTERNAL && strstr(m.msg, "out of memory in the test's forward: "), "%s", m.msg);
    float *y2 = NULL, *g2 = NULL;
    unet_free(&u);
    unet_build(&u, &c, &e);
    unet_reset(&u, 7);
    set_alloc_budget(20);
    int first = fwd_bwd(&u, &b, 11, NULL, NULL);
    set_alloc_budget(-1);
    int rc2 = fwd_bwd(&u, &b, 11, &y2, &g2);
    CHECK("a model that ran out of memory runs again once memory is back, with the same bits", first && !rc2 && y2 && g2 &&
          !memcmp(y0, y2, ny * sizeof *y0) && !memcmp(g0, g2, np * sizeof *g0), "first %d, then %d", first, rc2);
    unet_free(&u);
    free(y0), free(g0), free(y1), free(g1), free(y2), free(g2);
    free_batch(&b);
}

/* The class-conditional UNet (guided-diffusion's label_emb): with label k its output is the
 * unconditional model's with time_embed.2's bias moved by label_emb[k] (the same weights
 * otherwise), NULL labels read the last class, and label_emb's gradient matches central
 * differences of sum(y * dy) while the rows no triplane used get none. */
static double label_loss(unet *u, const float *x, const float *t, const float *dy, size_t n, int in_c) {
    t4 xin = {(float *)x, 6, in_c, 8, 8};
    t4 y = unet_forward(u, xin, t, NULL);
    double l = 0;
    for (size_t i = 0; i < n; i++) l += (double)y.d[i] * dy[i];
    return l;
}

static void test_label_embedding(void) {
    ts_err e = {0};
    unet_config c = small_config(1, 1, 0, 2), c0 = c;
    c.num_classes = 3;
    unet u, u0;
    int rc = unet_build(&u, &c, &e) || unet_build(&u0, &c0, &e);
    CHECK("class-conditional UNet: builds with label_emb.weight [3][128]", rc == 0 && u.arena.np == u0.arena.np + 1, "%s", e.msg);
    if (rc) return;
    unet_reset(&u, 7);
    for (size_t i = 0; i < u0.arena.np; i++) /* the same weights by name */
        for (size_t j = 0; j < u.arena.np; j++)
            if (!strcmp(u0.arena.p[i].name, u.arena.p[j].name))
                memcpy(arena_p(&u0.arena, u0.arena.p[i].off), arena_p(&u.arena, u.arena.p[j].off), u.arena.p[j].n * sizeof(float));
    size_t bias = 0, n = (size_t)6 * 4 * 64;
    for (size_t i = 0; i < u0.arena.np; i++)
        if (!strcmp(u0.arena.p[i].name, "time_embed.2.bias")) bias = u0.arena.p[i].off;
    float *x = malloc(n * sizeof *x), *dy = malloc(n * sizeof *dy), *keep = malloc(128 * sizeof *keep), t[2] = {3, 17};
    ts_rng r;
    rng_seed(&r, 11);
    for (size_t i = 0; i < n; i++) x[i] = (float)rng_normal(&r), dy[i] = (float)rng_normal(&r);
    memcpy(keep, arena_p(&u0.arena, bias), 128 * sizeof *keep);
    double worst = 0;
    for (int k = 0; k < 4; k++) { /* k 3: NULL labels, the last class */
        int labels[2] = {k % 3, k % 3};
        int cls = k < 3 ? k : 2;
        u.labels = k < 3 ? labels : NULL;
        t4 xin = {x, 6, 4, 8, 8};
        float *got = malloc(n * sizeof *got);
        memcpy(got, unet_forward(&u, xin, t, NULL).d, n * sizeof *got);
        const float *L = arena_p(&u.arena, u.label_emb) + (size_t)cls * 128;
        for (int j = 0; j < 128; j++) arena_p(&u0.arena, bias)[j] = keep[j] + L[j];
        worst = fmax(worst, nerr(got, unet_forward(&u0, xin, t, NULL).d, n));
        memcpy(arena_p(&u0.arena, bias), keep, 128 * sizeof *keep);
        free(got);
    }
    CHECK("class-conditional UNet: label k gives the unconditional output with the embedding's bias moved by label_emb[k] (NULL: the last)",
          worst < 1e-5, "normalized error %.3g", worst);
    int labels[2] = {0, 2};
    u.labels = labels;
    arena_zero_grad(&u.arena);
    t4 xin = {x, 6, 4, 8, 8};
    t4 y = unet_forward(&u, xin, t, NULL);
    t4 dyt = y;
    dyt.d = dy;
    unet_backward(&u, dyt);
    float *g = u.arena.grads + u.label_emb, *w = arena_p(&u.arena, u.label_emb);
    double fd_worst = 0, unused = 0;
    for (int j = 0; j < 128; j++) unused = fmax(unused, fabs(g[128 + j]));
    for (int row = 0; row < 3; row += 2)
        for (int j = 0; j < 128; j += 16) {
            float *p = w + (size_t)row * 128 + j, v = *p;
            const double h = 1e-2;
            *p = v + (float)h;
            double lp = label_loss(&u, x, t, dy, n, 4);
            *p = v - (float)h;
            double lm = label_loss(&u, x, t, dy, n, 4);
            *p = v;
            double fd = (lp - lm) / (2 * h), an = g[(size_t)row * 128 + j];
            fd_worst = fmax(fd_worst, fabs(fd - an) / fmax(1e-3, fabs(fd)));
        }
    CHECK("class-conditional UNet: label_emb's gradient matches central differences (16 entries of the two used rows, rel. error < 2e-2); the unused row's is 0",
          fd_worst < 2e-2 && unused == 0, "relative error %.3g, unused row %.3g", fd_worst, unused);
    free(x), free(dy), free(keep);
    unet_free(&u), unet_free(&u0);
}

int main(void) {
    TEST_BEGIN();
    for (int threads = 2; threads >= 1; threads--) {
        nn_set_threads(threads);
        printf("-- models against PyTorch, %d thread%s\n", threads, threads > 1 ? "s" : "");
        unet_case("unet_cross", 1, 1, 1, 1, 0);
        unet_case("unet_concat", 0, 0, 0, 2, 0);
        unet_case("classifier_cross", 1, 1, 1, 1, 1);
    }
    nn_set_threads(2);
    test_paths_agree();
    test_label_embedding();
    pointnet_case();
    decoder_case();
    test_overfit();
    test_resume_bitwise();
    test_conv_keep();
    test_reserve_and_out_of_memory();
    return TEST_END();
}
