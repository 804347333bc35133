/* rejects.h — the items a set stage could not process, in the partial
 * output's rejects.tsv (id, file, reason): loaded again on resume so a
 * rejected item is not retried, bounded by the stage's max_rejects, and
 * always present in the output (a header alone when nothing was rejected). */
#ifndef TS_REJECTS_H
#define TS_REJECTS_H

#include <limits.h>
#include <stddef.h>

#include "core/err.h"
#include "core/tsv.h"

#define REJECTS_HEADER "id\tfile\treason"

typedef struct {
    char path[PATH_MAX + 16];
    const char *stage;   /* names the messages: "trishift-sample" */
    long long max;       /* -1: no limit */
    size_t n;            /* rejected so far, earlier runs included */
    tsv_table earlier;   /* rejected before a resume */
    int empty_ok;        /* a share of a sharded run may keep nothing */
} rejects;

int rejects_begin(rejects *r, const char *stage, const char *partial_dir, int resumed, long long max_rejects, ts_err *err);
/* Rejected by an earlier run (skip it). */
int rejects_earlier(const rejects *r, const char *id);
/* Records one; fails with TS_EINPUT once more than max_rejects are rejected. */
int rejects_add(rejects *r, const char *id, const char *file, const char *reason, ts_err *err);
/* Writes the header-only file if nothing was rejected; fails when no item
 * out of `total` was kept. */
int rejects_finish(rejects *r, size_t kept, size_t total, ts_err *err);
void rejects_free(rejects *r);

#endif
