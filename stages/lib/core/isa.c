#include "core/isa.h"

static int forced = -1; /* set by tests before any kernel runs */

isa_level isa_best(void) {
    static int cached = -1;
    int best = __atomic_load_n(&cached, __ATOMIC_RELAXED);
    if (best < 0) {
        __builtin_cpu_init();
        best = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq") &&
                       __builtin_cpu_supports("avx512bw")
                   ? ISA_AVX512
               : __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") ? ISA_AVX2
                                                                                  : ISA_PORTABLE;
        __atomic_store_n(&cached, best, __ATOMIC_RELAXED);
    }
    return (isa_level)best;
}

isa_level isa_current(void) {
    isa_level b = isa_best();
    return forced >= 0 && (isa_level)forced < b ? (isa_level)forced : b;
}

void isa_force(isa_level l) { forced = (int)l; }

const char *isa_name(isa_level l) { return l == ISA_AVX512 ? "avx512" : l == ISA_AVX2 ? "avx2" : "portable"; }
