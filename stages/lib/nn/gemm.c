#include "nn/gemm.h"

#include <assert.h>
#include <cblas.h>
#include <dnnl.h>
#include <omp.h>

void openblas_set_num_threads(int);

static gemm_backend backend = GEMM_DNNL;

void gemm_use(gemm_backend b) { backend = b; }
gemm_backend gemm_current(void) { return backend; }
void gemm(int trans_a, int trans_b, int M, int N, int K, float alpha, const float *A, int lda, const float *B, int ldb, float beta, float *C,
          int ldc) {
    if (M <= 0 || N <= 0) return;
    if (backend == GEMM_OPENBLAS) {
        cblas_sgemm(CblasRowMajor, trans_a ? CblasTrans : CblasNoTrans, trans_b ? CblasTrans : CblasNoTrans, M, N, K, alpha, A, lda, B, ldb, beta,
                    C, ldc);
        return;
    }
    dnnl_status_t s = dnnl_sgemm(trans_a ? 'T' : 'N', trans_b ? 'T' : 'N', M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
    assert(s == dnnl_success); /* only invalid dimensions fail, and callers derive them from checked shapes */
    (void)s;
}

void nn_set_threads(int n) {
    if (n < 1) n = 1;
    omp_set_num_threads(n);
    openblas_set_num_threads(n);
}

