/* One guided reverse step of translate against the same step in PyTorch CPU
 * (tests/bench/peer_translate.py), in one run, at 1 and 2 threads: batch
 * 4 at the demo's model sizes (cross-plane UNet, mc 32, mult 1,2; the
 * classifier an EncoderUNet of the same width with resblock up/down), the
 * classifier's forward and backward to the input (its input gradient only, as
 * translate runs it; the line also times it with the weight gradients), the structure loss
 * through the box filter (k 4) and its gradient, and the DDPM update. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/progress.h"
#include "core/rng.h"
#include "diffusion/guidance.h"
#include "diffusion/schedule.h"
#include "nn/gemm.h"
#include "nn/unet.h"

enum { B = 4, C = 4, R = 32, K = 4 };

static double peer(int threads) {
    char cmd[256];
    snprintf(cmd, sizeof cmd,
             "MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=17179869184 MALLOC_TOP_PAD_=268435456 OPENBLAS_NUM_THREADS=1 "
             "/usr/bin/python3 tests/bench/peer_translate.py %d",
             threads);
    FILE *p = popen(cmd, "r");
    double v = 0;
    if (!p || fscanf(p, "%lf", &v) != 1) v = 0;
    if (p) pclose(p);
    return v;
}

static unet_config config(int encoder) {
    unet_config c = {0};
    c.in_channels = C, c.out_channels = encoder ? 2 : C;
    c.model_channels = 32, c.num_res_blocks = 1, c.levels = 2, c.channel_mult[0] = 1, c.channel_mult[1] = 2;
    c.n_attention = 1, c.attention_ds[0] = 4, c.num_head_channels = 32, c.use_scale_shift_norm = 1, c.cross = 1;
    c.resblock_updown = encoder, c.encoder = encoder, c.image_size = R;
    return c;
}

int main(int argc, char **argv) {
    const char *filter = argc > 1 ? argv[1] : "";
    if (strncmp("translate", filter, strlen(filter) < 9 ? strlen(filter) : 9)) return 0;
    unet model, cls;
    ts_err e = {0};
    unet_config mc = config(0), cc = config(1);
    if (unet_build(&model, &mc, &e) || unet_build(&cls, &cc, &e)) { fprintf(stderr, "bench: %s\n", e.msg); return 1; }
    dd_schedule s;
    dd_lowpass lp;
    dd_schedule_init(&s, 1000, &e);
    dd_lowpass_init(&lp, R, K, DD_FILTER_BOX, &e);
    size_t per = 3 * (size_t)C * R * R, n = B * per, nlo = 3 * (size_t)C * (R / K) * (R / K);
    float *y = malloc(n * sizeof *y), *g = malloc(n * sizeof *g), *g2 = malloc(n * sizeof *g2), *ref = malloc(B * nlo * sizeof *ref),
          *work = malloc((2 * nlo + per) * sizeof *work), *out = malloc(n * sizeof *out), tt[B];
    ts_rng r[B];
    for (int b = 0; b < B; b++) rng_stream(&r[b], 1, (uint64_t)b), tt[b] = 300;
    for (size_t i = 0; i < n; i++) y[i] = (float)rng_normal(&r[0]);
    for (size_t i = 0; i < B * nlo; i++) ref[i] = (float)rng_normal(&r[1]);
    for (int threads = 1; threads <= 2; threads++) {
        nn_set_threads(threads);
        double best = 1e30, best_wg = 1e30;
        /* as translate runs it (the classifier's input gradient only), then with its weight gradients too, as before */
        for (int rep = 0; rep < 12; rep++) {
            cls.arena.input_grads_only = rep % 2 == 0;
            double t0 = ts_now();
            t4 x = {y, 3 * B, C, R, R};
            dd_classifier_grad(&cls, x, 300, 1, g, NULL, NULL);
            for (int b = 0; b < B; b++) dd_structure_loss(&lp, y + b * per, ref + b * nlo, 3 * C, DD_REDUCE_SUM, g2 + b * per, work);
            for (size_t i = 0; i < n; i++) g[i] = y[i] - 0.2f * g[i] - g2[i];
            t4 xg = {g, 3 * B, C, R, R};
            t4 eps = unet_forward(&model, xg, tt, NULL);
            for (int b = 0; b < B; b++) dd_ddpm_step(&s, 300, g + b * per, eps.d + b * per, NULL, out + b * per, per, DD_VAR_SMALL, &r[b]);
            double dt = ts_now() - t0;
            double *bt = rep % 2 == 0 ? &best : &best_wg;
            if (rep > 1 && dt < *bt) *bt = dt; /* the first run of each sizes the buffers */
        }
        double pv = peer(threads);
        printf("bench translate_guided_step_b4_t%d ours=%.1fms peer=torch peer_value=%.1fms speedup=%.2f with_weight_grads=%.1fms input_only_gain=%.2f\n",
               threads, best * 1e3, pv * 1e3, pv > 0 ? pv / best : 0, best_wg * 1e3, best_wg / best);
        fflush(stdout);
    }
    unet_free(&model), unet_free(&cls);
    dd_schedule_free(&s);
    free(y), free(g), free(g2), free(ref), free(work), free(out);
    return 0;
}
