#include "core/setloop.h"

#include <stdio.h>

#include "core/progress.h"

int set_loop_run(set_loop *L, ts_err *err) {
    const stage_ctx *S = L->S;
    size_t total = 0;
    for (size_t i = 0; i < L->n; i++) total += !L->excluded || !L->excluded(L->ctx, i);
    if (L->rej) L->rej->empty_ok = S->shard_role == SHARD_PART; /* a share may hold nothing */
    L->kept = L->fresh = 0;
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
            L->kept++;
            progress_skip(&pr, (long)k);
            continue;
        }
        char why[1024] = "";
        if ((rc = L->process(L->ctx, i, why, sizeof why, err))) break;
        if (why[0] && !L->rej) {
            rc = ts_fail(err, TS_EINTERNAL, "%s %s: %s", L->unit, id, why); /* a stage without rejects fails instead */
            break;
        }
        if (why[0]) {
            rc = rejects_add(L->rej, id, L->source(L->ctx, i), why, err);
            continue;
        }
        L->kept++, L->fresh++;
        char extra[200];
        snprintf(extra, sizeof extra, "id=%s", id);
        progress_update(&pr, (long)k, extra);
    }
    if (!rc) progress_end(&pr, NULL);
    if (!rc && L->rej) rc = rejects_finish(L->rej, L->kept, total, err);
    return rc;
}
