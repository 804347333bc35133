/* bootstrap.h — percentile bootstrap intervals for a mean: the items are
 * resampled with replacement `resamples` times from a seeded stream, and the
 * interval is the (1-level)/2 and (1+level)/2 quantiles of the resampled
 * means (linear interpolation between order statistics, numpy's default). */
#ifndef TS_BOOTSTRAP_H
#define TS_BOOTSTRAP_H

#include <stddef.h>
#include <stdint.h>

#include "core/err.h"

typedef struct {
    double mean, lo, hi;
    size_t n;
} ci_mean;

/* Non-finite values are refused (the message names the index). n == 0 gives NaNs. */
int bootstrap_mean(const double *v, size_t n, int resamples, double level, uint64_t seed, ci_mean *out, ts_err *err);

#endif
