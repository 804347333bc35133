/* testhelp.h — a tiny test harness. Each CHECK prints one "PASS name" or
 * "FAIL name: why" line; tests/run.sh counts them across every program.
 *
 *   TEST_BEGIN();
 *   CHECK("sha256 of abc", strcmp(hex, "ba78...") == 0, "got %s", hex);
 *   CHECK_NEAR("sphere volume", v, 4.18879, 1e-2);
 *   return TEST_END();                                                    */
#ifndef TS_TESTHELP_H
#define TS_TESTHELP_H

#include <math.h>
#include <stddef.h>
#include <stdio.h>

static int th_passed = 0, th_failed = 0;

#define TEST_BEGIN() setvbuf(stdout, NULL, _IOLBF, 0)

#define CHECK(name, cond, ...)                                   \
    do {                                                         \
        if (cond) {                                              \
            th_passed++;                                         \
            printf("PASS %s\n", name);                           \
        } else {                                                 \
            th_failed++;                                         \
            printf("FAIL %s (%s:%d): ", name, __FILE__, __LINE__); \
            printf(__VA_ARGS__);                                 \
            printf("\n");                                        \
        }                                                        \
    } while (0)

/* |got - want| <= tol, printing both and the difference. */
#define CHECK_NEAR(name, got, want, tol)                                                      \
    do {                                                                                      \
        double th_g = (got), th_w = (want);                                                   \
        CHECK(name, fabs(th_g - th_w) <= (tol), "got %.9g, want %.9g (diff %.3g, tol %.3g)", th_g, th_w, \
              fabs(th_g - th_w), (double)(tol));                                              \
    } while (0)

/* max |got - ref| / max |ref|: the error measure of the numeric tests. Any
 * non-finite value on either side is an infinite error, so NaN fails every
 * bound (a plain `d > max` would skip it). */
static inline double th_normalized_error(const float *got, const float *ref, size_t n) {
    double md = 0, mr = 0;
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(got[i]) || !isfinite(ref[i])) return INFINITY;
        double d = fabs((double)got[i] - ref[i]);
        if (d > md) md = d;
        if (fabs(ref[i]) > mr) mr = fabs(ref[i]);
    }
    return md / (mr > 0 ? mr : 1);
}

/* max that keeps NaN (fmax drops it): a NaN error then fails `err < tol` */
static inline double th_fmax(double a, double b) { return isnan(a) || isnan(b) ? NAN : a > b ? a : b; }

#define TEST_END() (printf("# %d passed, %d failed\n", th_passed, th_failed), th_failed ? 1 : 0)

#endif
