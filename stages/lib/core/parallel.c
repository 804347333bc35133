#include "core/parallel.h"

#include <pthread.h>
#include <stdlib.h>

typedef struct {
    ts_range_fn fn;
    void *ctx;
    size_t begin, end;
    int thread;
} chunk;

static void *run_chunk(void *arg) {
    chunk *c = arg;
    c->fn(c->ctx, c->begin, c->end, c->thread);
    return NULL;
}

void ts_parallel_for(size_t n, int threads, ts_range_fn fn, void *ctx) {
    if (threads < 2 || n < 2) { fn(ctx, 0, n, 0); return; }
    if ((size_t)threads > n) threads = (int)n;
    chunk *c = malloc((size_t)threads * sizeof *c);
    pthread_t *t = malloc((size_t)threads * sizeof *t);
    if (!c || !t) { free(c); free(t); fn(ctx, 0, n, 0); return; }
    int *ok = calloc((size_t)threads, sizeof *ok);
    for (int i = 0; i < threads; i++) {
        c[i] = (chunk){fn, ctx, n * (size_t)i / (size_t)threads, n * (size_t)(i + 1) / (size_t)threads, i};
        if (i > 0 && ok) ok[i] = pthread_create(&t[i], NULL, run_chunk, &c[i]) == 0;
    }
    run_chunk(&c[0]);
    for (int i = 1; i < threads; i++) {
        if (ok && ok[i]) pthread_join(t[i], NULL);
        else run_chunk(&c[i]); /* no thread for it: do it here */
    }
    free(ok);
    free(c);
    free(t);
}
