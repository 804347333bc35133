/* benchhelp.h — what the benchmarks share: the sgemm rate of the running
 * machine through either GEMM backend, the ceiling the NN kernels are
 * measured against. */
#ifndef TS_BENCHHELP_H
#define TS_BENCHHELP_H

#include <stdlib.h>

#include "core/progress.h"
#include "nn/gemm.h"

/* GFLOP/s of an n x n x n sgemm through backend b: one warm-up call (oneDNN
 * generates its kernel on the first), then the best of 8 */
static inline double sgemm_gflops(int n, gemm_backend b) {
    float *x = malloc(sizeof(float) * n * n), *y = malloc(sizeof(float) * n * n), *z = malloc(sizeof(float) * n * n);
    for (int i = 0; i < n * n; i++) x[i] = y[i] = 0.5f;
    gemm_backend was = gemm_current();
    gemm_use(b);
    gemm(0, 0, n, n, n, 1.0f, x, n, y, n, 0.0f, z, n);
    double best = 1e30;
    for (int k = 0; k < 8; k++) {
        double t0 = ts_now();
        gemm(0, 0, n, n, n, 1.0f, x, n, y, n, 0.0f, z, n);
        double t = ts_now() - t0;
        if (t < best) best = t;
    }
    gemm_use(was);
    free(x), free(y), free(z);
    return 2.0 * n * n * (double)n / best * 1e-9;
}

#endif
