/* gemm.h — the NN core's one matrix multiply and its thread count.
 *
 * C[M][N] = alpha . op(A)[M][K] . op(B)[K][N] + beta . C, row-major, op = as is
 * or transposed. The default backend is oneDNN's sgemm, whose kernels are
 * generated at run time for what the processor reports (AVX-512, AVX2, SSE);
 * here it runs at 1.7-2x the rate of OpenBLAS's, whose build this machine
 * pins to a Haswell (AVX2) kernel. OpenBLAS stays selectable, for the
 * benchmarks' ceiling and for the tests that compare the two.
 *
 * Both backends give the same bits for the same call at the same thread
 * count, so training resumes to the bit; a different thread count may change
 * the last bits of a sum. */
#ifndef TS_NN_GEMM_H
#define TS_NN_GEMM_H

typedef enum { GEMM_DNNL, GEMM_OPENBLAS } gemm_backend;

void gemm(int trans_a, int trans_b, int M, int N, int K, float alpha, const float *A, int lda, const float *B, int ldb, float beta, float *C,
          int ldc);

void gemm_use(gemm_backend b);
gemm_backend gemm_current(void);

/* Threads of every GEMM the calling thread makes (both backends); a worker
 * thread that runs its own GEMMs sets 1 for itself. */
void nn_set_threads(int n);

#endif
