#include "geom/surface.h"

#include <math.h>
#include <stdlib.h>

int surface_sample(const mesh *m, size_t n, ts_rng *r, float *out, float *nrm, ts_err *err) {
    double *cum = ts_malloc((m->nf + 1) * sizeof *cum, err);
    if (!cum) return TS_EINTERNAL;
    double total = 0;
    for (size_t t = 0; t < m->nf; t++) {
        const float *a = m->v + 3 * m->f[3 * t], *b = m->v + 3 * m->f[3 * t + 1], *c = m->v + 3 * m->f[3 * t + 2];
        double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        double x = u[1] * w[2] - u[2] * w[1], y = u[2] * w[0] - u[0] * w[2], z = u[0] * w[1] - u[1] * w[0];
        total += 0.5 * sqrt(x * x + y * y + z * z);
        cum[t] = total;
    }
    if (!(total > 0)) { free(cum); return ts_fail(err, TS_EINPUT, "cannot sample a surface of zero area"); }
    for (size_t i = 0; i < n; i++) {
        double target = rng_uniform(r) * total;
        size_t lo = 0, hi = m->nf - 1;
        while (lo < hi) { size_t mid = (lo + hi) / 2; if (cum[mid] <= target) lo = mid + 1; else hi = mid; }
        const float *a = m->v + 3 * m->f[3 * lo], *b = m->v + 3 * m->f[3 * lo + 1], *c = m->v + 3 * m->f[3 * lo + 2];
        double s = sqrt(rng_uniform(r)), t2 = rng_uniform(r);
        double wa = 1 - s, wb = s * (1 - t2), wc = s * t2;
        for (int k = 0; k < 3; k++) out[3 * i + k] = (float)(wa * a[k] + wb * b[k] + wc * c[k]);
        if (nrm) {
            double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
            double x = u[1] * w[2] - u[2] * w[1], y = u[2] * w[0] - u[0] * w[2], z = u[0] * w[1] - u[1] * w[0];
            double L = sqrt(x * x + y * y + z * z);
            nrm[3 * i] = (float)(x / L); nrm[3 * i + 1] = (float)(y / L); nrm[3 * i + 2] = (float)(z / L);
        }
    }
    free(cum);
    return TS_OK;
}

int surface_cloud(const mesh *m, const char *id, uint64_t seed, size_t n, float *out, ts_err *err) {
    ts_rng r;
    rng_stream(&r, seed, hash64_str(id));
    return surface_sample(m, n, &r, out, NULL, err);
}
