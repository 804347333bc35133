/* frechet.h — the Fréchet distance between two sets of feature vectors
 * (FID / FPD): |mu_a - mu_b|^2 + Tr(S_a + S_b - 2 (S_a S_b)^{1/2}), with
 * unbiased covariances (n - 1), as the FID reference code computes them.
 * The trace of the matrix square root is taken as
 * Tr((S_a^{1/2} S_b S_a^{1/2})^{1/2}): both roots of symmetric positive
 * semi-definite matrices, by eigendecomposition (LAPACK dsyevd), negative
 * rounding-level eigenvalues clamped to 0. */
#ifndef TS_FRECHET_H
#define TS_FRECHET_H

#include <stddef.h>

#include "core/err.h"

/* a[na][d], b[nb][d]; needs na, nb >= 2. */
int frechet_distance(const float *a, size_t na, const float *b, size_t nb, int d, double *fd, ts_err *err);

#endif
