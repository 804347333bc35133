/* benchhelp.h — what the benchmarks share: the OpenBLAS sgemm rate of the
 * running machine, the ceiling the NN kernels are measured against. */
#ifndef TS_BENCHHELP_H
#define TS_BENCHHELP_H

#include <cblas.h>
#include <stdlib.h>

#include "core/progress.h"

/* GFLOP/s of an n x n x n sgemm, best of 4 */
static inline double sgemm_gflops(int n) {
    float *a = malloc(sizeof(float) * n * n), *b = malloc(sizeof(float) * n * n), *c = malloc(sizeof(float) * n * n);
    for (int i = 0; i < n * n; i++) a[i] = b[i] = 0.5f;
    double best = 1e30;
    for (int k = 0; k < 4; k++) {
        double t0 = ts_now();
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, n, n, n, 1.0f, a, n, b, n, 0.0f, c, n);
        double t = ts_now() - t0;
        if (t < best) best = t;
    }
    free(a), free(b), free(c);
    return 2.0 * n * n * (double)n / best * 1e-9;
}

#endif
