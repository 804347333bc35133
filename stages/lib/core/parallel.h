/* parallel.h — a static parallel-for over pthreads. Work is split into
 * fixed contiguous chunks by index, so results never depend on scheduling. */
#ifndef TS_PARALLEL_H
#define TS_PARALLEL_H

#include <stddef.h>

typedef void (*ts_range_fn)(void *ctx, size_t begin, size_t end, int thread);

/* Runs fn over [0, n) in `threads` chunks (1: in the calling thread). */
void ts_parallel_for(size_t n, int threads, ts_range_fn fn, void *ctx);

#endif
