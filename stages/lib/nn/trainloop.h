/* trainloop.h — the training loop train and classify share: batches in a
 * seeded per-epoch order, a step callback that fills the arena's gradients
 * and returns the loss, gradient clipping, Adam or AdamW, EMA, the loss
 * history, checkpoints every `checkpoint_every` steps and on SIGINT/SIGTERM
 * (TS_EINTR then), and resume from the checkpoint. The checkpoint holds
 * everything the next step depends on (weights, EMA, moments, step, RNG
 * state, epoch order and cursor, loss history), so a resumed run ends with
 * the uninterrupted run's bytes at the same thread count. */
#ifndef TS_NN_TRAINLOOP_H
#define TS_NN_TRAINLOOP_H

#include <stddef.h>

#include "core/err.h"
#include "core/metrics.h"
#include "core/progress.h"
#include "core/rng.h"
#include "core/stage.h"
#include "nn/arena.h"
#include "nn/dist.h"
#include "nn/optim.h"

/* One step's forward and backward over the training items items[0..B) (this
 * rank's share of the global batch): gradients into the arena (zeroed
 * before the call), *loss the mean loss over these items. r[b] is item b's
 * own RNG (its noise and timestep: the same stream whichever rank takes the
 * item), r[B] one for the whole share (dropout). */
enum { TRAINLOOP_LR_CONSTANT = 0, TRAINLOOP_LR_COSINE = 1, TRAINLOOP_LR_LINEAR = 2 };

typedef int (*trainloop_step_fn)(void *ctx, const size_t *items, int B, ts_rng *r, double *loss, ts_err *err);

typedef struct {
    nn_arena *arena;
    size_t nitems;          /* the epoch order is a shuffle of 0..nitems-1 */
    int batch;
    long steps, checkpoint_every;
    adam_config adam;       /* adam.lr is the base rate; the schedule sets each step's */
    float ema_rate, grad_clip;
    int ema_warmup;         /* the EMA's rate is min(ema_rate, (1 + s) / (10 + s)) at step s */
    long lr_warmup;         /* steps of linear learning-rate warm-up */
    int lr_schedule;        /* TRAINLOOP_LR_*: after the warm-up */
    uint64_t seed, stream;  /* the loop's RNG: rng_stream(seed, stream) */
    const char *checkpoint; /* path */
    const char *config;     /* YAML stored with every checkpoint */
    const char *stage;      /* "train": progress lines and the kill point "<stage>.step" */
    prog_mode progress;
    int resume;             /* load the checkpoint if it exists */
    int checkpoint_at_end;  /* also after the last step: long work follows (train's samples), and an interrupt there keeps the training */
    const ts_dist *dist;    /* data-parallel ranks (NULL: one process): each takes a contiguous share
                               of every global batch; gradients are summed in rank order; rank 0 writes */
    /* out */
    float *history;         /* [steps], malloc'd by the loop */
    long first_step;        /* where this process started (0, or the resumed step) */
    double seconds;         /* time in this process's steps */
} trainloop;

/* The settings every training stage reads alike from its params:
 * batch_size, steps, checkpoint_every, lr (Adam), ema_rate, ema_warmup,
 * lr_warmup, lr_schedule, grad_clip, seed.
 * The caller adds the arena, items, RNG stream, paths, config and stage. */
void trainloop_from_stage(trainloop *L, const stage_ctx *S);

/* The learning rate of step `step` (from 0) under L's schedule. */
float trainloop_lr(const trainloop *L, long step);

/* The partial output folder of a training stage (core/stage.h) and its
 * checkpoint's path, <partial>/.checkpoint.h5; *resumed as stage_out_dir_begin. */
int trainloop_output_begin(const char *out, int resume, char *part, size_t cap, char *ckpt, size_t ckpt_cap, int *resumed, ts_err *err);
/* The same for every rank of a data-parallel stage: rank 0 prepares the
 * folder, the others only learn its paths; all return after rank 0 has. */
int trainloop_output_begin_ranks(const ts_dist *d, const char *out, int resume, char *part, size_t cap, char *ckpt, size_t ckpt_cap, int *resumed,
                                 ts_err *err);
/* <dir>/loss.tsv (every step's loss, atomically) and <dir>/loss.png is the caller's */
int trainloop_write_losses(const trainloop *L, const char *dir, ts_err *err);
/* Drops the checkpoint and publishes the partial output folder. */
int trainloop_output_commit(const char *out, const char *part, const char *ckpt, ts_err *err);

/* Runs to `steps`; TS_EINTR after an interrupt (checkpoint saved). Frees nothing of the caller's. */
int trainloop_run(trainloop *L, trainloop_step_fn fn, void *ctx, ts_err *err);
/* The loop's own metrics: loss_final (the mean of the last losses), steps_per_s (this process's), ranks. */
void trainloop_metrics(const trainloop *L, ts_metrics *m);
/* The mean of the last min(50, steps) losses. */
double trainloop_final_loss(const trainloop *L);
void trainloop_free(trainloop *L);

#endif
