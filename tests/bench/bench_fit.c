/* Fitting throughput: point evaluations with backward per second of the
 * occupancy decoder (triplane sampling, Fourier features, MLP), one Adam
 * step on planes and decoder, against the same decoder in PyTorch with
 * grid_sample, in the same run, at 1 and 2 threads. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/progress.h"
#include "core/rng.h"
#include "nn/gemm.h"
#include "nn/mlp.h"
#include "nn/ops.h"
#include "nn/optim.h"


int main(int argc, char **argv) {
    const char *filter = argc > 1 ? argv[1] : "";
    if (strncmp("fit", filter, strlen(filter) < 3 ? strlen(filter) : 3)) return 0;
    int C = 4, R = 32, M = 32, H = 128, P = 2048;
    decoder d;
    ts_err e = {0};
    if (decoder_build(&d, C, R, M, H, 1, &e)) return 1;
    size_t pl = 3 * (size_t)C * R * R;
    float *planes = malloc(pl * sizeof *planes), *gp = malloc(pl * sizeof *gp), *mp = calloc(pl, sizeof *mp), *vp = calloc(pl, sizeof *vp);
    float *pts = malloc((size_t)P * 3 * sizeof *pts), *occ = malloc((size_t)P * sizeof *occ), *dy = malloc((size_t)P * sizeof *dy);
    ts_rng r;
    rng_seed(&r, 2);
    for (size_t i = 0; i < pl; i++) planes[i] = (float)(0.1 * rng_normal(&r));
    for (int i = 0; i < P; i++) {
        double s = 0;
        for (int k = 0; k < 3; k++) pts[3 * i + k] = (float)rng_range(&r, -0.55, 0.55), s += pts[3 * i + k] * pts[3 * i + k];
        occ[i] = s < 0.16 ? 1.0f : 0.0f;
    }
    adam_config ac = adam_defaults(1e-3f);
    for (int threads = 1; threads <= 2; threads++) {
        nn_set_threads(threads);
        double best = 1e30;
        for (int rep = 0; rep < 23; rep++) {
            double t0 = ts_now();
            arena_zero_grad(d.a);
            memset(gp, 0, pl * sizeof *gp);
            float *y = decoder_forward(&d, planes, pts, (size_t)P);
            memset(dy, 0, (size_t)P * sizeof *dy);
            mse_backward(dy, y, occ, (size_t)P, 1.0f);
            decoder_backward(&d, dy, gp);
            adam_step(d.a->params, d.a->grads, d.a->m, d.a->v, d.a->total, &ac, rep + 1);
            adam_step(planes, gp, mp, vp, pl, &ac, rep + 1);
            double t = ts_now() - t0;
            if (rep >= 3 && t < best) best = t;
        }
        char cmd[256];
        snprintf(cmd, sizeof cmd, "OPENBLAS_NUM_THREADS=1 /usr/bin/python3 tests/bench/peer_fit.py %d %d %d %d %d %d", threads, C, R, M, H, P);
        FILE *p = popen(cmd, "r");
        double tp = 0;
        if (!p || fscanf(p, "%lf", &tp) != 1) tp = 0;
        if (p) pclose(p);
        printf("bench fit_decoder_step_t%d ours=%.2fMpts/s peer=torch.grid_sample peer_value=%.2fMpts/s speedup=%.2f step_ms=%.2f\n", threads,
               P / best * 1e-6, tp > 0 ? P / tp * 1e-6 : 0, tp / best, best * 1e3);
    }
    decoder_free(&d);
    free(planes), free(gp), free(mp), free(vp), free(pts), free(occ), free(dy);
    return 0;
}
