/* isa.h — which vector instruction set the hot kernels use.
 *
 * A kernel is written once, in plain C that the compiler vectorises, and
 * compiled three times (ISA_TARGET_AVX512, ISA_TARGET_AVX2 and the baseline
 * x86-64); isa_current() picks the variant at run time from what the
 * processor reports, so a binary runs on any x86-64 machine. Tests force
 * each level and compare: the variants evaluate the same float operations
 * in the same order (no contraction into FMA under -std=c11, reductions with
 * a fixed lane count), so they agree to the bit. */
#ifndef TS_CORE_ISA_H
#define TS_CORE_ISA_H

typedef enum { ISA_PORTABLE, ISA_AVX2, ISA_AVX512 } isa_level;

/* the best level the processor supports */
isa_level isa_best(void);
/* the level in use: the best, or what isa_force set (never above the best) */
isa_level isa_current(void);
void isa_force(isa_level l);
const char *isa_name(isa_level l);

#define ISA_TARGET_AVX512 __attribute__((target("avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")))
#define ISA_TARGET_AVX2 __attribute__((target("avx2,fma")))
#define ISA_INLINE static inline __attribute__((always_inline))

/* ISA_VARIANTS(name, (params), (args)): from the always-inline function
 * name##_body, the three compiled variants and name##_isa, which calls the
 * one isa_current() selects. */
#define ISA_VARIANTS(name, params, args)                                     \
    ISA_TARGET_AVX512 static void name##_avx512 params { name##_body args; } \
    ISA_TARGET_AVX2 static void name##_avx2 params { name##_body args; }     \
    static void name##_portable params { name##_body args; }                 \
    static void name##_isa params {                                          \
        switch (isa_current()) {                                             \
        case ISA_AVX512: name##_avx512 args; break;                          \
        case ISA_AVX2: name##_avx2 args; break;                              \
        default: name##_portable args; break;                                \
        }                                                                    \
    }

#endif
