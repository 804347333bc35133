#include "nn/trainloop.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/stage.h"

/* epoch order: a seeded shuffle of the n training items */
static void shuffle(long long *order, size_t n, ts_rng *r) {
    for (size_t i = 0; i < n; i++) order[i] = (long long)i;
    for (size_t i = n; i > 1; i--) {
        size_t j = (size_t)(rng_u64(r) % i);
        long long t = order[i - 1];
        order[i - 1] = order[j], order[j] = t;
    }
}

static int save(const trainloop *L, long long step, const ts_rng *r, const long long *state, ts_err *err) {
    nn_train_state st = {step, *r, state, L->nitems + 1, L->history, (size_t)step};
    return arena_save_state(L->arena, L->checkpoint, &st, L->config, err);
}

static int load(trainloop *L, long long *step, ts_rng *r, long long *state, ts_err *err) {
    long long *extra = NULL;
    size_t ne = 0, nh = 0;
    float *h = NULL;
    int rc = arena_load_state(L->arena, L->checkpoint, step, r, &extra, &ne, err);
    if (!rc && ne != L->nitems + 1)
        rc = ts_fail(err, TS_EINPUT, "%s: the checkpoint's data order has %zu entries, the data %zu items", L->checkpoint, ne, L->nitems + 1);
    if (!rc && (*step < 0 || *step > L->steps)) rc = ts_fail(err, TS_EINPUT, "%s: step %lld is outside 0..%ld", L->checkpoint, *step, L->steps);
    if (!rc) memcpy(state, extra, (L->nitems + 1) * sizeof *state);
    if (!rc) rc = arena_load_history(L->checkpoint, &h, &nh, err);
    if (!rc && nh != (size_t)*step) rc = ts_fail(err, TS_EINPUT, "%s: %zu losses for %lld steps", L->checkpoint, nh, *step);
    if (!rc && nh) memcpy(L->history, h, nh * sizeof *h);
    free(extra), free(h);
    return rc;
}

int trainloop_run(trainloop *L, trainloop_step_fn fn, void *ctx, ts_err *err) {
    size_t nd = L->nitems;
    const ts_dist one = {.rank = 0, .size = 1}, *D = L->dist ? L->dist : &one;
    /* state: the epoch order (nd entries) and the cursor into it */
    long long step = 0, *state = malloc((nd + 1) * sizeof *state);
    size_t *items = malloc((size_t)L->batch * sizeof *items);
    ts_rng *item_rng = malloc(((size_t)L->batch + 1) * sizeof *item_rng);
    L->history = calloc((size_t)L->steps + 1, sizeof *L->history);
    if (!state || !items || !item_rng || !L->history) {
        free(state), free(items), free(item_rng);
        return ts_fail(err, TS_EINTERNAL, "out of memory for the training state of %zu items", nd);
    }
    ts_rng r;
    rng_stream(&r, L->seed, L->stream);
    shuffle(state, nd, &r);
    state[nd] = 0;
    int rc = TS_OK;
    if (L->resume && fs_exists(L->checkpoint)) {
        rc = load(L, &step, &r, state, err);
        if (rc && strstr(err->msg, ARENA_DAMAGED)) {
            /* nothing of it was taken: start again from the first step, saying so */
            if (D->rank == 0) fprintf(stderr, "trishift-%s: %s; starting again from step 0\n", L->stage, err->msg);
            ts_err_clear(err);
            rc = TS_OK;
            step = 0;
            rng_stream(&r, L->seed, L->stream);
            shuffle(state, nd, &r);
            state[nd] = 0;
        } else if (!rc && D->rank == 0) fprintf(stderr, "trishift-%s: resuming at step %lld of %ld\n", L->stage, step, L->steps);
    }
    char kill_name[96];
    snprintf(kill_name, sizeof kill_name, "%s.step", L->stage);
    ts_progress pr;
    progress_begin(&pr, L->progress, L->stage, "step", L->steps);
    double t0 = ts_now();
    L->first_step = (long)step;
    /* this rank's share of every global batch */
    int lo = (int)((long)L->batch * D->rank / D->size), hi = (int)((long)L->batch * (D->rank + 1) / D->size), share = hi - lo;
    float scale = (float)share / (float)L->batch;
    while (!rc && step < L->steps) {
        if (dist_any(D, stage_interrupted())) { /* every rank stops at the same step */
            if (D->rank == 0) rc = save(L, step, &r, state, err);
            if (!rc) rc = ts_fail(err, TS_EINTR, "interrupted at step %lld of %ld; checkpoint saved", step, L->steps);
            break;
        }
        for (int b = 0; b < L->batch; b++) {
            if (state[nd] >= (long long)nd) { shuffle(state, nd, &r); state[nd] = 0; }
            items[b] = (size_t)state[state[nd]++];
        }
        uint64_t step_seed = rng_u64(&r);
        for (int b = 0; b < share; b++) rng_stream(&item_rng[b], step_seed, (uint64_t)(lo + b));
        rng_stream(&item_rng[share], step_seed, 0x7368617265ull << 16 | (uint64_t)D->rank);
        arena_zero_grad(L->arena);
        double loss = 0;
        if (share > 0 && (rc = fn(ctx, items + lo, share, item_rng, &loss, err))) break;
        if (D->size > 1) { /* the global batch's mean: each share weighted by its size */
            loss *= scale;
            for (size_t k = 0; k < L->arena->total; k++) L->arena->grads[k] *= scale;
            if ((rc = dist_sum(D, L->arena->grads, L->arena->total, err)) || (rc = dist_sum_double(D, &loss, err))) break;
        }
        if (!isfinite(loss)) {
            rc = ts_fail(err, TS_EINTERNAL, "step %lld: the loss is %g: training diverged (lower lr or check the input)", step + 1, loss);
            break;
        }
        if (L->grad_clip > 0) clip_grad_norm(L->arena->grads, L->arena->total, L->grad_clip);
        adam_config ad = L->adam;
        ad.lr = trainloop_lr(L, (long)step);
        step++;
        adam_step(L->arena->params, L->arena->grads, L->arena->m, L->arena->v, L->arena->total, &ad, (long)step);
        ema_update(L->arena->ema, L->arena->params, L->arena->total, ema_rate_at(L->ema_rate, (long)step, L->ema_warmup));
        L->history[step - 1] = (float)loss;
        if (step % 5 == 0 || step == L->steps) {
            char extra[96];
            snprintf(extra, sizeof extra, "loss=%.5f steps_per_s=%.2f", loss, (double)(step - L->first_step) / (ts_now() - t0));
            progress_update(&pr, (long)step, extra);
        }
        if (D->rank == 0 && ((step % L->checkpoint_every == 0 && step < L->steps) || (step == L->steps && L->checkpoint_at_end)))
            rc = save(L, step, &r, state, err);
        ts_kill_point(kill_name); /* the resume tests: killed right after a step (and its checkpoint, if due) */
    }
    L->seconds = ts_now() - t0;
    if (!rc) progress_end(&pr, NULL);
    free(state), free(items), free(item_rng);
    return rc;
}

float trainloop_lr(const trainloop *L, long step) {
    if (L->lr_schedule == TRAINLOOP_LR_COSINE) return lr_cosine_at(L->adam.lr, step, L->lr_warmup, L->steps);
    return lr_at(L->adam.lr, step, L->lr_warmup, L->lr_schedule == TRAINLOOP_LR_LINEAR ? L->steps : 0);
}

void trainloop_from_stage(trainloop *L, const stage_ctx *S) {
    L->batch = (int)stage_int(S, "batch_size");
    L->steps = stage_int(S, "steps");
    L->checkpoint_every = stage_int(S, "checkpoint_every");
    L->adam = adam_defaults((float)stage_float(S, "lr"));
    L->ema_rate = (float)stage_float(S, "ema_rate");
    L->ema_warmup = stage_bool(S, "ema_warmup");
    L->lr_warmup = stage_int(S, "lr_warmup");
    const char *sched = stage_str(S, "lr_schedule");
    L->lr_schedule = !strcmp(sched, "cosine") ? TRAINLOOP_LR_COSINE : !strcmp(sched, "linear") ? TRAINLOOP_LR_LINEAR : TRAINLOOP_LR_CONSTANT;
    L->grad_clip = (float)stage_float(S, "grad_clip");
    L->seed = (uint64_t)stage_int(S, "seed");
    L->progress = S->progress;
}

int trainloop_output_commit(const char *out, const char *part, const char *ckpt, ts_err *err) {
    remove(ckpt);
    return stage_out_dir_commit(out, part, err);
}

int trainloop_output_begin(const char *out, int resume, char *part, size_t cap, char *ckpt, size_t ckpt_cap, int *resumed, ts_err *err) {
    int rc = stage_out_dir_begin(out, resume, part, cap, resumed, err);
    if (!rc && snprintf(ckpt, ckpt_cap, "%s/.checkpoint.h5", part) >= (int)ckpt_cap) rc = ts_fail(err, TS_EINPUT, "%s: path too long", part);
    return rc;
}

int trainloop_write_losses(const trainloop *L, const char *dir, ts_err *err) {
    char p[4096 + 16];
    snprintf(p, sizeof p, "%s/loss.tsv", dir);
    fs_atomic fa;
    int rc = fs_atomic_open(&fa, p, err);
    if (rc) return rc;
    fprintf(fa.f, "step\tloss\n");
    for (long i = 0; i < L->steps; i++) fprintf(fa.f, "%ld\t%.6g\n", i + 1, L->history[i]);
    return fs_atomic_commit(&fa, err);
}

double trainloop_final_loss(const trainloop *L) {
    long tail = L->steps < 50 ? L->steps : 50;
    double s = 0;
    for (long i = L->steps - tail; i < L->steps; i++) s += L->history[i];
    return tail ? s / (double)tail : 0;
}

void trainloop_free(trainloop *L) {
    free(L->history);
    L->history = NULL;
}

int trainloop_output_begin_ranks(const ts_dist *d, const char *out, int resume, char *part, size_t cap, char *ckpt, size_t ckpt_cap, int *resumed,
                                 ts_err *err) {
    int rc = TS_OK;
    if (d->rank == 0) rc = trainloop_output_begin(out, resume, part, cap, ckpt, ckpt_cap, resumed, err);
    else {
        snprintf(part, cap, "%s.partial", out);
        snprintf(ckpt, ckpt_cap, "%s/.checkpoint.h5", part);
        *resumed = resume;
    }
    /* the others read the checkpoint only once rank 0 has kept or wiped the folder */
    if (dist_any(d, rc != TS_OK) && !rc) rc = ts_fail(err, TS_EINTERNAL, "rank 0 could not prepare the output folder %s", out);
    return rc;
}

void trainloop_metrics(const trainloop *L, ts_metrics *m) {
    metrics_num(m, "loss_final", trainloop_final_loss(L));
    metrics_num(m, "steps_per_s", L->seconds > 0 ? (double)(L->steps - L->first_step) / L->seconds : 0);
    if (L->dist && L->dist->size > 1) metrics_int(m, "ranks", L->dist->size);
}
