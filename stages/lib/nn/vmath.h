/* vmath.h — float math the compiler can vectorise, for the kernels'
 * ISA_VARIANTS bodies: libm's expf is a call per value and stops the
 * vectoriser. Same bits in every variant (plain float operations). */
#ifndef TS_NN_VMATH_H
#define TS_NN_VMATH_H

#include <stddef.h>
#include <string.h>

#include "core/isa.h"

/* Elementwise work goes over the OpenMP threads in chunks of NN_GRAIN
 * values; every value is computed by one thread in a fixed order, so results
 * do not depend on the thread count or the scheduling. */
#define NN_GRAIN 16384
#define NN_MIN(a, b) ((a) < (b) ? (a) : (b))

/* body, with lo and len set, for each NN_GRAIN chunk [lo, lo + len) of
 * [0, count), over the threads (on this one when count is small) */
#define NN_CHUNKS(count, body)                                                     \
    do {                                                                           \
        size_t nn_count_ = (count);                                                \
        _Pragma("omp parallel for schedule(static) if (nn_count_ > 2 * NN_GRAIN)") \
        for (size_t lo = 0; lo < nn_count_; lo += NN_GRAIN) {                      \
            size_t len = NN_MIN(NN_GRAIN, nn_count_ - lo);                         \
            body;                                                                  \
        }                                                                          \
    } while (0)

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
    } s = {.i = (int)((unsigned)(k + 127) << 23)}; /* unsigned: a shift of a negative int is undefined */
    return p * s.f;
}

/* sin and cos of x, absolute error < 1e-7 for |x| < 8192 (Cephes' sinf and
 * cosf: x reduced by pi/2 in three parts, the quadrant chosen by selects) */
ISA_INLINE void vsincosf(float x, float *s, float *c) {
    float j = (x * 0.636619772367581343f + 12582912.0f) - 12582912.0f; /* nearest multiple of pi/2 */
    int q = (int)j;
    float y = ((x - j * 1.5703125f) - j * 4.837512969970703125e-4f) - j * 7.54978995489188216e-8f;
    float z = y * y;
    float ps = ((-1.9515295891e-4f * z + 8.3321608736e-3f) * z - 1.6666654611e-1f) * z * y + y;
    float pc = ((2.443315711809948e-5f * z - 1.388731625493765e-3f) * z + 4.166664568298827e-2f) * z * z - 0.5f * z + 1.0f;
    int odd = q & 1, neg_s = q & 2, neg_c = (q + 1) & 2;
    float sv = odd ? pc : ps, cv = odd ? ps : pc;
    *s = neg_s ? -sv : sv;
    *c = neg_c ? -cv : cv;
}

/* 1 / (1 + e^-x) */
ISA_INLINE float vsigmoidf(float x) { return 1.0f / (1.0f + vexpf(-x)); }

/* SiLU, x sigmoid(x), and d silu'(x): one expression for every kernel that
 * applies them, so a fused kernel gives the separate ones' bits */
ISA_INLINE float vsiluf(float x) { return x * vsigmoidf(x); }
ISA_INLINE float vsilu_gradf(float d, float x) {
    float s = vsigmoidf(x);
    return d * s * (1.0f + x * (1.0f - s));
}

/* The fixed lanes of the sums, as one value (GCC's vector extension, which
 * clang shares): each step of a lane loop is then one vector operation.
 * Written as a loop over an array of lanes, gcc vectorised some of them
 * across the outer loop instead, with permutes: gn_bwd_sums ran 7x slower.
 * Elementwise float operations, so the same bits as the lane loop at every
 * vector width. */
#define VLANES 16
typedef float vlanes __attribute__((vector_size(VLANES * sizeof(float))));
#define VL_LOAD(v, p) memcpy(&(v), (p), sizeof(vlanes))

/* Sums of n floats in 16 fixed lanes, combined in double: the same bits
 * at every vector width. */
ISA_INLINE double vsum(const float *x, size_t n) {
    vlanes acc = {0}, v;
    size_t i = 0;
    for (; i + VLANES <= n; i += VLANES) {
        VL_LOAD(v, x + i);
        acc += v;
    }
    double s = 0;
    for (; i < n; i++) s += x[i];
    for (int l = 0; l < VLANES; l++) s += acc[l];
    return s;
}

#endif
