#include "core/setloop.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/parallel.h"
#include "core/progress.h"

/* An item of the batch worked on at once: its position, its rank among the
 * items considered, and what its work said. */
typedef struct {
    size_t i, k;
    int rc;
    char why[1024];
    ts_err err;
} pending;

typedef struct {
    set_loop *L;
    pending *items;
    int n;
} batch;

static void work_range(void *ctx, size_t begin, size_t end, int thread) {
    batch *B = ctx;
    (void)thread;
    for (size_t s = begin; s < end; s++) {
        pending *p = &B->items[s];
        p->rc = B->L->work(B->L->ctx, p->i, (int)s, p->why, sizeof p->why, &p->err);
    }
}

/* What the loop does with an item once it has been processed: a failure
 * ends the loop, a reject is recorded as one, the rest are kept. */
static int settle(set_loop *L, ts_progress *pr, size_t i, size_t k, int slot, const char *why, ts_err *err) {
    const char *id = L->id(L->ctx, i);
    if (why[0] && !L->rej) return ts_fail(err, TS_EINTERNAL, "%s %s: %s", L->unit, id, why); /* a stage without rejects fails instead */
    if (why[0]) return rejects_add(L->rej, id, L->source(L->ctx, i), why, err);
    int rc = L->record ? L->record(L->ctx, i, slot, err) : TS_OK;
    if (rc) return rc;
    L->kept++, L->fresh++;
    char extra[200];
    snprintf(extra, sizeof extra, "id=%s", id);
    progress_update(pr, (long)k, extra);
    return TS_OK;
}

/* Works on the batch's items at once, then settles them in input order;
 * after a failure the later items' work is dropped (a resume redoes it). */
static int flush(set_loop *L, ts_progress *pr, batch *B, ts_err *err) {
    if (!B->n) return TS_OK;
    ts_parallel_for((size_t)B->n, B->n, work_range, B);
    int rc = TS_OK;
    for (int s = 0; s < B->n && !rc; s++) {
        pending *p = &B->items[s];
        if (p->rc) {
            *err = p->err;
            rc = p->rc;
        } else rc = settle(L, pr, p->i, p->k, s, p->why, err);
    }
    B->n = 0;
    return rc;
}

int set_loop_slots(int threads, int max, size_t n) {
    int slots = threads < 1 ? 1 : threads;
    if (max > 0 && slots > max) slots = max;
    if ((size_t)slots > n) slots = n ? (int)n : 1;
    return slots;
}

int set_loop_slot_threads(int threads, int slots) {
    int share = slots > 0 ? threads / slots : threads;
    return share > 1 ? share : 1;
}

int set_loop_run(set_loop *L, ts_err *err) {
    const stage_ctx *S = L->S;
    size_t total = 0;
    for (size_t i = 0; i < L->n; i++) total += !L->excluded || !L->excluded(L->ctx, i);
    if (L->rej) L->rej->empty_ok = S->shard_role == SHARD_PART; /* a share may hold nothing */
    L->kept = L->fresh = 0;
    int slots = L->work ? (L->slots > 1 ? L->slots : 1) : 0;
    batch B = {L, NULL, 0};
    if (slots && !(B.items = ts_calloc((size_t)slots, sizeof *B.items, err))) return TS_EINTERNAL;
    ts_progress pr;
    progress_begin(&pr, S->progress, L->name, L->unit, (long)total);
    int rc = TS_OK;
    for (size_t i = 0, k = 0; i < L->n && !rc; i++) {
        if (L->excluded && L->excluded(L->ctx, i)) continue;
        k++;
        if (!stage_shard_takes(S, i)) continue;
        if (stage_interrupted()) { rc = ts_fail(err, TS_EINTR, "interrupted after %zu of %zu %ss", k - 1, total, L->unit); break; }
        const char *id = L->id(L->ctx, i);
        if (L->rej && rejects_earlier(L->rej, id)) continue;
        if (L->earlier(L->ctx, i)) {
            if ((rc = flush(L, &pr, &B, err))) break; /* the progress stays in order */
            L->kept++;
            progress_skip(&pr, (long)k);
            continue;
        }
        if (slots) {
            pending *p = &B.items[B.n++];
            memset(p, 0, sizeof *p);
            p->i = i, p->k = k;
            if (B.n == slots) rc = flush(L, &pr, &B, err);
            continue;
        }
        char why[1024] = "";
        if ((rc = L->process(L->ctx, i, why, sizeof why, err))) break;
        rc = settle(L, &pr, i, k, 0, why, err);
    }
    if (!rc) rc = flush(L, &pr, &B, err);
    free(B.items);
    if (!rc) progress_end(&pr, NULL);
    if (!rc && L->rej) rc = rejects_finish(L->rej, L->kept, total, err);
    return rc;
}
