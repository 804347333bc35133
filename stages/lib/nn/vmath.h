/* vmath.h — float math the compiler can vectorise, for the kernels'
 * ISA_VARIANTS bodies: libm's expf is a call per value and stops the
 * vectoriser. Same bits in every variant (plain float operations). */
#ifndef TS_NN_VMATH_H
#define TS_NN_VMATH_H

#include <stddef.h>

#include "core/isa.h"

/* Elementwise work goes over the OpenMP threads in chunks of NN_GRAIN
 * values; every value is computed by one thread in a fixed order, so results
 * do not depend on the thread count or the scheduling. */
#define NN_GRAIN 16384
#define NN_MIN(a, b) ((a) < (b) ? (a) : (b))

/* e^x, relative error < 2e-7 (Cephes' expf: 2^k p(r), r = x - k ln 2);
 * x is clamped to [-87, 88], where the result stays a normal float. */
ISA_INLINE float vexpf(float x) {
    /* two selects, not one nested: the nested form defeats if-conversion */
    x = x < -87.0f ? -87.0f : x;
    x = x > 88.0f ? 88.0f : x;
    /* round to nearest by adding and removing 1.5 * 2^23 */
    float n = (x * 1.44269504088896341f + 12582912.0f) - 12582912.0f;
    int k = (int)n;
    float r = x - n * 0.693359375f - n * -2.12194440e-4f;
    float p = 1.9875691500e-4f;
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * r * r + r + 1.0f;
    union {
        int i;
        float f;
    } s = {.i = (k + 127) << 23};
    return p * s.f;
}

/* 1 / (1 + e^-x) */
ISA_INLINE float vsigmoidf(float x) { return 1.0f / (1.0f + vexpf(-x)); }

/* Sums of n floats in 16 fixed lanes, combined in double: the same bits
 * at every vector width. */
#define VLANES 16
ISA_INLINE double vsum(const float *x, size_t n) {
    float acc[VLANES] = {0};
    size_t i = 0;
    for (; i + VLANES <= n; i += VLANES)
        for (int l = 0; l < VLANES; l++) acc[l] += x[i + l];
    double s = 0;
    for (; i < n; i++) s += x[i];
    for (int l = 0; l < VLANES; l++) s += acc[l];
    return s;
}

#endif
