/* Stage A: the decoder and the subset's planes optimised together, checkpointed, resumed. */
#include "fit.h"

#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "nn/gemm.h"
#include "nn/optim.h"

/* ------------------------------------------------------------ stage A */

int stage_a(stage_ctx *S, const fit_cfg *c, shape *sh, size_t *subset, size_t nsub, decoder *dec, nn_arena *a, const char *part,
                   size_t *dec_total, ts_err *err) {
    decoder_register(dec, a, c->C, c->R, c->M, c->H);
    *dec_total = a->total;
    size_t *off = malloc((nsub + 1) * sizeof *off);
    if (!off) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t k = 0; k < nsub; k++) {
        char name[160];
        snprintf(name, sizeof name, "planes/%s", sh[subset[k]].id);
        size_t dims[4] = {3, (size_t)c->C, (size_t)c->R, (size_t)c->R};
        off[k] = arena_add(a, name, 4, dims);
    }
    int rc = arena_alloc(a, err);
    if (rc) { free(off); return rc; }
    decoder_reset(dec, c->seed);
    nn_set_threads(S->threads); /* stage A's bytes depend on the thread count, as training's do */
    for (size_t k = 0; k < nsub; k++) init_planes(a->params + off[k], &sh[subset[k]], c);
    ts_rng r;
    rng_stream(&r, c->seed, 0x5354414745415ull);
    long step = 0;
    char ckpt[PATH_MAX + 32];
    snprintf(ckpt, sizeof ckpt, "%s/.stage_a.h5", part);
    if (S->resume && fs_exists(ckpt)) {
        long long st = 0;
        rc = arena_load_state(a, ckpt, &st, &r, NULL, NULL, err);
        if (rc && strstr(err->msg, ARENA_DAMAGED)) { /* nothing of it was taken: stage A starts again */
            fprintf(stderr, "trishift-fit: %s; stage A starts again from step 0\n", err->msg);
            ts_err_clear(err);
            rc = TS_OK, st = 0;
        } else if (rc) {
            free(off);
            return rc;
        } else {
            fprintf(stderr, "trishift-fit: resuming stage A at step %lld of %ld\n", st, c->steps_a);
        }
        step = (long)st;
    }
    adam_config ad = adam_defaults((float)c->lr), ap = adam_defaults((float)c->lr_planes);
    batch_buf b = {0};
    rc = batch_reserve(&b, (size_t)c->P, err);
    ts_progress pr;
    progress_begin(&pr, S->progress, "fit", "step", c->steps_a);
    float scale = 1.0f / (float)nsub;
    while (step < c->steps_a && !rc) {
        if (stage_interrupted()) {
            nn_train_state ts = {step, r, NULL, 0};
            rc = arena_save_state(a, ckpt, &ts, NULL, err);
            if (!rc) rc = ts_fail(err, TS_EINTR, "interrupted in stage A at step %ld; checkpoint saved", step);
            break;
        }
        arena_zero_grad(a);
        double loss = 0;
        for (size_t k = 0; k < nsub; k++) {
            const shape *s = &sh[subset[k]];
            draw_batch(s, (size_t)c->P, &r, &b);
            double data;
            rc = data_term(dec, a->params + off[k], a->grads + off[k], &b, (size_t)c->P, c, scale, &data, &r, err);
            if (rc) break;
            loss += scale * data;
            loss += scale * plane_regs(a->params + off[k], a->grads + off[k], c, scale);
        }
        if (rc) break;
        step++;
        adam_config sd = ad, sp = ap;
        sd.lr = scheduled_lr(c, ad.lr, step - 1, c->steps_a), sp.lr = scheduled_lr(c, ap.lr, step - 1, c->steps_a);
        adam_step(a->params, a->grads, a->m, a->v, *dec_total, &sd, step);
        adam_step(a->params + *dec_total, a->grads + *dec_total, a->m + *dec_total, a->v + *dec_total, a->total - *dec_total, &sp, step);
        if (step % 10 == 0 || step == c->steps_a) {
            char extra[96];
            snprintf(extra, sizeof extra, "stage=A loss=%.5f", loss);
            progress_update(&pr, step, extra);
        }
        if (step % c->checkpoint_every == 0 && step < c->steps_a) {
            nn_train_state ts = {step, r, NULL, 0};
            rc = arena_save_state(a, ckpt, &ts, NULL, err);
        }
        ts_kill_point("fit.stage_a.step"); /* the resume tests: an exact point to stop stage A at */
    }
    if (!rc) progress_end(&pr, "stage=A");
    for (size_t k = 0; k < nsub && !rc; k++) {
        double loss, iou;
        rc = score(dec, a->params + off[k], &sh[subset[k]], c, &b, &loss, &iou, err);
        if (!rc) rc = record_shape(part, &sh[subset[k]], a->params + off[k], c, "A", loss, iou, NULL, err);
    }
    batch_free(&b);
    free(off);
    return rc;
}


/* ------------------------------------------------------------ run */

static int cmp_subset(const void *x, const void *y) {
    const uint64_t *a = x, *b = y;
    return a[0] < b[0] ? -1 : a[0] > b[0];
}


static int choose_subset(shape *sh, size_t n, const fit_cfg *c, size_t want, size_t *subset, size_t *nsub, ts_err *err) {
    uint64_t (*order)[2] = malloc((n + 1) * sizeof *order);
    if (!order) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t k = 0; k < n; k++) order[k][0] = hash64_str(sh[k].id) ^ (c->seed * 0x9E3779B97F4A7C15ull), order[k][1] = k;
    qsort(order, n, sizeof *order, cmp_subset);
    *nsub = 0;
    for (size_t pass = 0; *nsub < want && *nsub < n; pass++) {
        int added = 0;
        for (size_t k = 0; k < n && *nsub < want; k++) {
            int first = 1;
            for (size_t j = 0; j < k && first; j++) first = strcmp(sh[j].domain, sh[k].domain) != 0;
            if (!first) continue;
            size_t seen = 0;
            for (size_t q = 0; q < n; q++) {
                shape *t = &sh[order[q][1]];
                if (strcmp(t->domain, sh[k].domain)) continue;
                if (seen++ == pass) { t->in_subset = 1, subset[(*nsub)++] = order[q][1], added = 1; break; }
            }
        }
        if (!added) break;
    }
    free(order);
    return TS_OK;
}

/* The decoder: an input's, or stage A's (run now, or taken from the
 * checkpoint of an interrupted run that finished it). */
int decoder_phase(stage_ctx *S, const fit_cfg *c, shape *sh, size_t n, int resumed, const char *part, decoder *dec, nn_arena *arena,
                         size_t *dec_total, ts_err *err) {
    fit_cfg cc = *c;
    if (stage_in(S, "decoder")) {
        int rc = load_decoder(stage_in(S, "decoder"), &cc, dec, arena, err);
        *dec_total = arena->total;
        return rc;
    }
    size_t *subset = malloc((n + 1) * sizeof *subset), nsub = 0;
    if (!subset) return ts_fail(err, TS_EINTERNAL, "out of memory");
    int rc = choose_subset(sh, n, c, c->subset, subset, &nsub, err);
    char marker[PATH_MAX + 32], ck[PATH_MAX + 32];
    snprintf(marker, sizeof marker, "%s/.stage_a_done", part);
    snprintf(ck, sizeof ck, "%s/.stage_a.h5", part);
    if (!rc && resumed && fs_exists(marker)) {
        /* stage A finished before the interruption: its decoder is in the checkpoint */
        decoder_register(dec, arena, c->C, c->R, c->M, c->H);
        *dec_total = arena->total;
        for (size_t k = 0; k < nsub; k++) {
            char name[160];
            snprintf(name, sizeof name, "planes/%s", sh[subset[k]].id);
            size_t dims[4] = {3, (size_t)c->C, (size_t)c->R, (size_t)c->R};
            arena_add(arena, name, 4, dims);
        }
        long long st;
        ts_rng rr;
        rc = arena_alloc(arena, err);
        if (!rc) rc = arena_load_state(arena, ck, &st, &rr, NULL, NULL, err);
    } else if (!rc) {
        rc = stage_a(S, c, sh, subset, nsub, dec, arena, part, dec_total, err);
        if (!rc) {
            nn_train_state ts = {c->steps_a, {{0}}, NULL, 0};
            rc = arena_save_state(arena, ck, &ts, NULL, err);
            if (!rc) rc = fs_write_atomic(marker, "done\n", 5, err);
        }
    }
    free(subset);
    return rc;
}

/* Stage B over every shape `done` does not hold yet. */
