#include "eval/bootstrap.h"

#include <math.h>
#include <stdlib.h>

#include "core/rng.h"

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double quantile(const double *sorted, size_t n, double q) {
    double pos = q * (double)(n - 1);
    size_t i = (size_t)floor(pos);
    if (i + 1 >= n) return sorted[n - 1];
    double f = pos - (double)i;
    return sorted[i] + f * (sorted[i + 1] - sorted[i]);
}

int bootstrap_mean(const double *v, size_t n, int resamples, double level, uint64_t seed, ci_mean *out, ts_err *err) {
    out->n = n;
    out->mean = out->lo = out->hi = NAN;
    if (n == 0) return TS_OK;
    double sum = 0;
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(v[i])) return ts_fail(err, TS_EINPUT, "bootstrap: value %zu is not finite (%g)", i, v[i]);
        sum += v[i];
    }
    out->mean = sum / (double)n;
    if (resamples < 2) return TS_OK;
    double *means = ts_malloc((size_t)resamples * sizeof *means, err);
    if (!means) return TS_EINTERNAL;
    ts_rng r;
    rng_stream(&r, seed, 0x626f6f74ull);
    for (int b = 0; b < resamples; b++) {
        double s = 0;
        for (size_t i = 0; i < n; i++) s += v[rng_int(&r, 0, (int)n - 1)];
        means[b] = s / (double)n;
    }
    qsort(means, (size_t)resamples, sizeof *means, cmp_double);
    out->lo = quantile(means, (size_t)resamples, 0.5 * (1 - level));
    out->hi = quantile(means, (size_t)resamples, 0.5 * (1 + level));
    free(means);
    return TS_OK;
}
