/* arena.h — a model's parameters by name, with their gradients, Adam
 * moments and EMA copy, in one allocation: five equal blocks [params |
 * grads | m | v | ema], each parameter at the same offset in every block.
 * Names and shapes are guided-diffusion's state_dict ones, so weights move
 * between PyTorch and here by name.
 *
 * Build: arena_add() every parameter (offsets are fixed then), arena_alloc()
 * once; kernels then read arena_p(a, off) / arena_g(a, off). */
#ifndef TS_NN_ARENA_H
#define TS_NN_ARENA_H

#include <stddef.h>

#include "core/err.h"
#include "core/rng.h"

typedef struct {
    char name[96];
    size_t off, n;
    int rank;
    size_t dims[4];
} nn_param;

typedef struct {
    nn_param *p;
    size_t np, cap, total;
    float *mem; /* 5 * total floats */
    float *params, *grads, *m, *v, *ema;
    int oom;    /* an arena_add failed; arena_alloc reports it */
    int input_grads_only; /* backward passes give the input's gradient only (arena_g is NULL): guidance through a model it does not train */
} nn_arena;

void arena_init(nn_arena *a);
void arena_free(nn_arena *a);
/* Registers a parameter; returns its offset. */
size_t arena_add(nn_arena *a, const char *name, int rank, const size_t *dims);
int arena_alloc(nn_arena *a, ts_err *err); /* everything zero */
static inline float *arena_p(const nn_arena *a, size_t off) { return a->params + off; }
/* NULL with input_grads_only: every kernel skips a NULL weight or bias gradient */
static inline float *arena_g(const nn_arena *a, size_t off) { return a->input_grads_only ? NULL : a->grads + off; }
void arena_zero_grad(nn_arena *a);

/* Initialisers as PyTorch's defaults: U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for
 * conv and linear weights and biases (kaiming_uniform with a = sqrt(5)). */
void arena_init_uniform(nn_arena *a, size_t off, size_t n, double bound, ts_rng *r);

/* Weights to HDF5 (docs/conventions.md §2): "/weights/<name>", "/ema/<name>" if with_ema,
 * the file attribute "config" (YAML text) if not NULL; written to a temp
 * name, fsync'd and renamed. */
int arena_save(const nn_arena *a, const char *path, int with_ema, const char *config, ts_err *err);
/* Loads "<group>/<name>" for every parameter ("weights" or "ema" for a
 * model file): a missing name or a shape that differs fails naming the
 * tensor and both shapes; nothing changes then. */
int arena_load(nn_arena *a, const char *path, const char *group, float *dst_block, ts_err *err);

/* Full training state: the model file plus "/adam/m/<name>", "/adam/v/<name>",
 * "/step", "/rng" and "/data_cursor" (any int64 state, e.g. the data order),
 * so a resumed run continues bit-exactly. */
typedef struct {
    long long step;
    ts_rng rng;
    const long long *extra; /* written */
    size_t nextra;
    const float *history;   /* e.g. the loss of every step so far ("/loss_history") */
    size_t nhistory;
} nn_train_state;
int arena_save_state(const nn_arena *a, const char *path, const nn_train_state *s, const char *config, ts_err *err);
/* The checkpoint also carries a sha256 of its contents (attribute
 * state_sha256); a file whose contents do not match is refused with a
 * message containing ARENA_DAMAGED and the arena left as it was.
 * *extra is malloc'd (NULL when none). */
#define ARENA_DAMAGED "checkpoint damaged"
int arena_load_state(nn_arena *a, const char *path, long long *step, ts_rng *rng, long long **extra, size_t *nextra, ts_err *err);
/* The history a checkpoint holds (*h malloc'd; empty when it has none). */
int arena_load_history(const char *path, float **h, size_t *n, ts_err *err);

#endif
