/* Meshing a triplane at 256^3: hierarchical occupancy decoding
 * (geom/hiergrid.h) with the sparse marching cubes, against dense decoding
 * in PyTorch plus scikit-image's marching cubes (tests/bench/peer_extract.py),
 * in one run, at 1 and 2 threads. The triplane is fitted here to an
 * analytic chair (seat, back, four legs) for a few hundred steps, so the
 * field has a realistic surface to find. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/parallel.h"
#include "core/progress.h"
#include "core/rng.h"
#include "geom/hiergrid.h"
#include "geom/mcubes.h"
#include "nn/gemm.h"
#include "nn/h5.h"
#include "nn/mlp.h"
#include "nn/ops.h"
#include "nn/optim.h"
#include "nn/planeset.h"

enum { C = 4, R = 32, M = 32, H = 128, RES = 256 };

static int in_box(const float *p, double x0, double x1, double y0, double y1, double z0, double z1) {
    return p[0] >= x0 && p[0] <= x1 && p[1] >= y0 && p[1] <= y1 && p[2] >= z0 && p[2] <= z1;
}
static float chair(const float *p) {
    int leg = 0;
    for (int i = 0; i < 4; i++) leg |= in_box(p, (i & 1 ? 0.25 : -0.3), (i & 1 ? 0.3 : -0.25), -0.5, -0.05, (i & 2 ? 0.25 : -0.3), (i & 2 ? 0.3 : -0.25));
    return (float)(leg || in_box(p, -0.3, 0.3, -0.05, 0.02, -0.3, 0.3) || in_box(p, -0.3, 0.3, 0.02, 0.5, -0.3, -0.24));
}

/* planes and decoder fitted to the chair (MSE on occupancy, Adam on both) */
static void fit(decoder *d, float *planes, int steps) {
    size_t pl = 3 * (size_t)C * R * R;
    int P = 8192;
    float *gp = malloc(pl * sizeof *gp), *mp = calloc(pl, sizeof *mp), *vp = calloc(pl, sizeof *vp), *pts = malloc((size_t)P * 3 * sizeof *pts),
          *occ = malloc((size_t)P * sizeof *occ), *dy = malloc((size_t)P * sizeof *dy);
    ts_rng r;
    rng_seed(&r, 2);
    for (size_t i = 0; i < pl; i++) planes[i] = (float)(0.1 * rng_normal(&r));
    adam_config ac = adam_defaults(1e-2f);
    for (int s = 1; s <= steps; s++) {
        for (int i = 0; i < P; i++) {
            for (int k = 0; k < 3; k++) pts[3 * i + k] = (float)rng_range(&r, -0.55, 0.55);
            occ[i] = chair(pts + 3 * i);
        }
        arena_zero_grad(d->a);
        memset(gp, 0, pl * sizeof *gp);
        float *y = decoder_forward(d, planes, pts, (size_t)P);
        memset(dy, 0, (size_t)P * sizeof *dy);
        mse_backward(dy, y, occ, (size_t)P, 1.0f);
        decoder_backward(d, dy, gp);
        adam_step(d->a->params, d->a->grads, d->a->m, d->a->v, d->a->total, &ac, s);
        adam_step(planes, gp, mp, vp, pl, &ac, s);
    }
    free(gp), free(mp), free(vp), free(pts), free(occ), free(dy);
}

typedef struct {
    decoder *views;
    int threads;
    const float *planes, *pts;
    float *out;
} field_ctx;
static void field_range(void *vc, size_t b, size_t e, int thread) {
    field_ctx *c = vc;
    if (b >= e) return;
    memcpy(c->out + b, decoder_forward(&c->views[thread], c->planes, c->pts + 3 * b, e - b), (e - b) * sizeof(float));
}
static int field(void *vc, const float *pts, size_t n, float *out, ts_err *err) {
    (void)err;
    field_ctx *c = vc;
    c->pts = pts, c->out = out;
    ts_parallel_for(n, c->threads, field_range, c);
    return TS_OK;
}

/* one meshing; returns seconds, faces and evaluations */
static double mesh_once(field_ctx *fc, int dense, size_t *faces, size_t *evals) {
    double t0 = ts_now();
    hg_config hc = {.res = RES, .res0 = 32, .lo = -0.55, .hi = 0.55, .iso = 0.5, .dense = dense, .batch = 65536, .field = field, .ctx = fc};
    hg_grid g;
    ts_err e = {0};
    mesh m;
    mesh_init(&m);
    int32_t *co = NULL;
    float *bv = NULL;
    size_t nb = 0;
    double step = 1.1 / RES;
    if (!hg_sample(&hc, &g, &e) && !hg_bricks(&hc, &g, 8, &co, &bv, &nb, &e)) {
        mc_sparse sp = {.brick = 8, .nbricks = nb, .coords = co, .values = bv, .origin = {-0.55, -0.55, -0.55}, .spacing = {step, step, step},
                        .iso = 0.5, .inside_above = 1};
        mc_extract_sparse(&sp, &m, &e);
    }
    double dt = ts_now() - t0;
    *faces = m.nf, *evals = g.evaluations;
    free(co), free(bv);
    hg_free(&g);
    mesh_free(&m);
    return dt;
}

int main(int argc, char **argv) {
    const char *filter = argc > 1 ? argv[1] : "";
    if (strncmp("extract", filter, strlen(filter) < 7 ? strlen(filter) : 7)) return 0;
    decoder d;
    ts_err e = {0};
    if (decoder_build(&d, C, R, M, H, 1, &e)) return 1;
    size_t pl = 3 * (size_t)C * R * R;
    float *planes = malloc(pl * sizeof *planes);
    nn_set_threads(2);
    fit(&d, planes, 600);
    char path[] = "/tmp/ts-bench-extract-XXXXXX.h5";
    int fd = mkstemps(path, 3);
    if (fd < 0) return 1;
    close(fd);
    h5file f;
    size_t dims[4] = {3, C, R, R};
    if (h5_create(&f, path, &e) || h5_write_f32(&f, "planes", planes, 4, dims, &e) || planeset_write_decoder(&f, d.a, d.a->total, &e)) {
        fprintf(stderr, "bench: %s\n", e.msg);
        return 1;
    }
    h5_close(&f);
    nn_set_threads(1);
    decoder views[2];
    for (int t = 0; t < 2; t++) decoder_view(&views[t], &d);
    for (int threads = 1; threads <= 2; threads++) {
        field_ctx fc = {.views = views, .threads = threads, .planes = planes};
        size_t faces = 0, evals = 0, dfaces = 0, devals = 0;
        double best = 1e30;
        for (int rep = 0; rep < 2; rep++) {
            double dt = mesh_once(&fc, 0, &faces, &evals);
            if (dt < best) best = dt;
        }
        double dense = mesh_once(&fc, 1, &dfaces, &devals);
        char cmd[512];
        snprintf(cmd, sizeof cmd,
                 "MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=17179869184 MALLOC_TOP_PAD_=268435456 OPENBLAS_NUM_THREADS=1 "
                 "/usr/bin/python3 tests/bench/peer_extract.py %s %d %d",
                 path, RES, threads);
        FILE *p = popen(cmd, "r");
        double pd = 0, pm = 0, pf = 0;
        int ok = p && fscanf(p, "%lf %lf %lf", &pd, &pm, &pf) == 3;
        if (p) pclose(p);
        printf("bench extract_%d_t%d ours=%.0fms peer=torch-tuned-malloc-dense+skimage.marching_cubes peer_value=%.0fms speedup=%.2f faces=%zu peer_faces=%.0f "
               "evaluations=%zu dense_evaluations=%zu ours_dense=%.0fms peer_decode=%.0fms peer_mc=%.0fms\n",
               RES, threads, best * 1e3, ok ? (pd + pm) * 1e3 : 0, ok ? (pd + pm) / best : 0, faces, pf, evals, devals, dense * 1e3, pd * 1e3,
               pm * 1e3);
        fflush(stdout);
    }
    unlink(path);
    for (int t = 0; t < 2; t++) decoder_free(&views[t]);
    decoder_free(&d);
    free(planes);
    return 0;
}
