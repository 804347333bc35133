/* rng.h — xoshiro256** with explicit state, seeded through SplitMix64.
 *
 * A stream is named by (seed, stream id), so item k of a set gets the same
 * numbers whatever the item count or thread count: rng_stream(&r, seed, k).
 * The whole state is the struct; checkpoints store it as four u64 + spare. */
#ifndef TS_RNG_H
#define TS_RNG_H

#include <stdint.h>

typedef struct {
    uint64_t s[4];
    double spare;     /* second Box-Muller value, valid when has_spare */
    int has_spare;
} ts_rng;

void rng_seed(ts_rng *r, uint64_t seed);
/* Independent stream for (seed, stream): seeds from a hash of both. */
void rng_stream(ts_rng *r, uint64_t seed, uint64_t stream);
uint64_t rng_u64(ts_rng *r);
double rng_uniform(ts_rng *r);                 /* [0, 1), 53 bits */
double rng_range(ts_rng *r, double lo, double hi);
int rng_int(ts_rng *r, int lo, int hi_inclusive); /* unbiased */
double rng_normal(ts_rng *r);                  /* N(0, 1) */
uint64_t splitmix64(uint64_t *x);
/* 64-bit FNV-1a of a string, for naming streams ("armchair"). */
uint64_t hash64_str(const char *s);

#endif
