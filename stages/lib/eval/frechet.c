#include "eval/frechet.h"

#include <cblas.h>
#include <lapacke.h>
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* mean[d] and the unbiased covariance cov[d][d] of x[n][d] */
static void moments(const float *x, size_t n, int d, double *mean, double *cov, double *centred) {
    for (int j = 0; j < d; j++) mean[j] = 0;
    for (size_t i = 0; i < n; i++)
        for (int j = 0; j < d; j++) mean[j] += x[i * d + j];
    for (int j = 0; j < d; j++) mean[j] /= (double)n;
    for (size_t i = 0; i < n; i++)
        for (int j = 0; j < d; j++) centred[i * d + j] = x[i * d + j] - mean[j];
    cblas_dgemm(CblasRowMajor, CblasTrans, CblasNoTrans, d, d, (int)n, 1.0 / (double)(n - 1), centred, d, centred, d, 0.0, cov, d);
}

/* a <- its symmetric square root; w[d] scratch for eigenvalues, v[d][d] scratch */
static int sym_sqrt(double *a, int d, double *w, double *v, ts_err *err) {
    lapack_int info = LAPACKE_dsyevd(LAPACK_ROW_MAJOR, 'V', 'U', d, a, d, w);
    if (info != 0) return ts_fail(err, TS_EINTERNAL, "dsyevd failed (info %d)", (int)info);
    /* a holds the eigenvectors as columns: sqrt = V diag(sqrt w) V^T */
    for (int i = 0; i < d; i++)
        for (int k = 0; k < d; k++) v[i * d + k] = a[i * d + k] * sqrt(w[k] > 0 ? w[k] : 0);
    double *vt = malloc((size_t)d * d * sizeof *vt);
    if (!vt) return ts_fail(err, TS_EINTERNAL, "out of memory");
    memcpy(vt, a, (size_t)d * d * sizeof *vt);
    cblas_dgemm(CblasRowMajor, CblasNoTrans, CblasTrans, d, d, d, 1.0, v, d, vt, d, 0.0, a, d);
    free(vt);
    return TS_OK;
}

int frechet_distance(const float *a, size_t na, const float *b, size_t nb, int d, double *fd, ts_err *err) {
    if (na < 2 || nb < 2) return ts_fail(err, TS_EINPUT, "Fréchet distance: needs at least 2 vectors per set (have %zu and %zu)", na, nb);
    size_t dd = (size_t)d * d, nmax = na > nb ? na : nb;
    double *ma = malloc(d * sizeof *ma), *mb = malloc(d * sizeof *mb), *sa = malloc(dd * sizeof *sa), *sb = malloc(dd * sizeof *sb);
    double *t = malloc(dd * sizeof *t), *m = malloc(dd * sizeof *m), *w = malloc(d * sizeof *w), *c = malloc(nmax * d * sizeof *c);
    int rc = TS_OK;
    if (!ma || !mb || !sa || !sb || !t || !m || !w || !c) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    if (!rc) {
        moments(a, na, d, ma, sa, c);
        moments(b, nb, d, mb, sb, c);
        double tr = 0, dm = 0;
        for (int j = 0; j < d; j++) tr += sa[j * d + j] + sb[j * d + j], dm += (ma[j] - mb[j]) * (ma[j] - mb[j]);
        rc = sym_sqrt(sa, d, w, t, err); /* sa <- S_a^{1/2} */
        if (!rc) {
            cblas_dgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, d, d, d, 1.0, sa, d, sb, d, 0.0, t, d);
            cblas_dgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, d, d, d, 1.0, t, d, sa, d, 0.0, m, d);
            for (int i = 0; i < d; i++) /* symmetric up to rounding: average the halves */
                for (int j = i + 1; j < d; j++) m[i * d + j] = m[j * d + i] = 0.5 * (m[i * d + j] + m[j * d + i]);
            lapack_int info = LAPACKE_dsyevd(LAPACK_ROW_MAJOR, 'N', 'U', d, m, d, w);
            if (info != 0) rc = ts_fail(err, TS_EINTERNAL, "dsyevd failed (info %d)", (int)info);
            double root = 0, wmax = 0;
            for (int j = 0; !rc && j < d; j++) root += sqrt(w[j] > 0 ? w[j] : 0), wmax = fmax(wmax, w[j]);
            *fd = dm + tr - 2 * root;
            /* Rounding of identical sets: an eigenvalue that is 0 comes out as about eps * wmax, and its root as
             * sqrt(eps * wmax), so with singular covariances (fewer vectors than d) the sum of roots may be off by
             * up to d such terms. A distance below 0 within that is 0; beyond it, it is reported as computed. */
            if (*fd < 0 && *fd > -2.0 * d * sqrt(DBL_EPSILON * wmax) - 1e-9 * (tr + dm + 1)) *fd = 0;
        }
    }
    free(ma), free(mb), free(sa), free(sb), free(t), free(m), free(w), free(c);
    return rc;
}
