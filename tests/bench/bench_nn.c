/* The NN core's 3x3 convolution (im2col + sgemm, through each GEMM backend)
 * against PyTorch CPU on the same shape, with the best sgemm on a square
 * problem as the ceiling, at 1 and 2 threads. PyTorch runs with its best
 * allocator settings (see the README). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/progress.h"
#include "core/rng.h"
#include "nn/ops.h"
#include "bench/benchhelp.h"


static float *randn(size_t n, ts_rng *r) {
    float *x = malloc(n * sizeof *x);
    for (size_t i = 0; i < n; i++) x[i] = (float)rng_normal(r);
    return x;
}


int main(int argc, char **argv) {
    const char *filter = argc > 1 ? argv[1] : "";
    if (strncmp("conv", filter, strlen(filter))) return 0;
    int B = 4, C = 128, H = 32, O = 128;
    ts_rng r;
    rng_seed(&r, 2);
    float *x = randn((size_t)B * C * H * H, &r), *w = randn((size_t)O * C * 9, &r), *b = randn(O, &r);
    float *y = malloc((size_t)B * O * H * H * sizeof *y);
    conv_dims d = conv_dims_make(B, C, H, H, O, 3, 1, 1);
    float *scratch = malloc(conv2d_scratch_size(&d) * sizeof *scratch);
    double flop = 2.0 * B * O * H * H * (double)C * 9;
    for (int threads = 1; threads <= 2; threads++) {
        nn_set_threads(threads);
        double ceil_blas = sgemm_gflops(1024, GEMM_OPENBLAS), ceil_dnnl = sgemm_gflops(1024, GEMM_DNNL);
        double ceiling = ceil_dnnl > ceil_blas ? ceil_dnnl : ceil_blas, best = 1e30, best_blas = 1e30;
        for (int be = 0; be < 2; be++) {
            gemm_use(be ? GEMM_OPENBLAS : GEMM_DNNL);
            for (int k = 0; k < 10; k++) {
                double t0 = ts_now();
                conv2d_forward(y, x, w, b, &d, scratch);
                double t = ts_now() - t0;
                double *bt = be ? &best_blas : &best;
                if (k && t < *bt) *bt = t;
            }
        }
        gemm_use(GEMM_DNNL);
        char cmd[256];
        snprintf(cmd, sizeof cmd,
                 "MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=17179869184 MALLOC_TOP_PAD_=268435456 OPENBLAS_NUM_THREADS=1 "
                 "/usr/bin/python3 tests/bench/peer_nn.py %d %d %d %d %d",
                 B, C, H, O, threads);
        FILE *p = popen(cmd, "r");
        double tp = 0;
        if (!p || fscanf(p, "%lf", &tp) != 1) tp = 0;
        if (p) pclose(p);
        printf("bench conv3x3_4x128x32x32_t%d ours=%.1fms peer=torch.conv2d peer_value=%.1fms speedup=%.2f ours_gflops=%.0f "
               "sgemm_gflops=%.0f of_sgemm=%.0f%% onednn_sgemm_gflops=%.0f openblas_sgemm_gflops=%.0f\n",
               threads, best * 1e3, tp * 1e3, tp / best, flop / best * 1e-9, ceiling, 100 * flop / best * 1e-9 / ceiling, ceil_dnnl, ceil_blas);
        printf("bench conv3x3_4x128x32x32_t%d_openblas ours=%.1fms peer=torch.conv2d peer_value=%.1fms speedup=%.2f ours_gflops=%.0f of_sgemm=%.0f%%\n",
               threads, best_blas * 1e3, tp * 1e3, tp / best_blas, flop / best_blas * 1e-9, 100 * flop / best_blas * 1e-9 / ceiling);
    }
    free(x), free(w), free(b), free(y), free(scratch);
    return 0;
}
