#include "core/rejects.h"

#include <stdio.h>
#include <string.h>

#include "core/fsutil.h"

int rejects_begin(rejects *r, const char *stage, const char *partial_dir, int resumed, long long max_rejects, ts_err *err) {
    memset(r, 0, sizeof *r);
    r->stage = stage;
    r->max = max_rejects;
    snprintf(r->path, sizeof r->path, "%s/rejects.tsv", partial_dir);
    if (resumed) {
        int rc = tsv_log_load(r->path, &r->earlier, err);
        if (rc) return rc;
        r->n = r->earlier.nrows;
    }
    return TS_OK;
}

int rejects_earlier(const rejects *r, const char *id) { return tsv_find(&r->earlier, id) != NULL; }

int rejects_add(rejects *r, const char *id, const char *file, const char *reason, ts_err *err) {
    fprintf(stderr, "%s: rejected %s: %s\n", r->stage, id, reason);
    char line[2048], a[256], b[600], c[1024];
    tsv_clean(a, sizeof a, id);
    tsv_clean(b, sizeof b, file);
    tsv_clean(c, sizeof c, reason);
    snprintf(line, sizeof line, "%s\t%s\t%s", a, b, c);
    int rc = tsv_log_append(r->path, REJECTS_HEADER, line, err);
    if (rc) return rc;
    r->n++;
    if (r->max >= 0 && (long long)r->n > r->max)
        return ts_fail(err, TS_EINPUT, "%zu shapes rejected, more than max_rejects=%lld (see %s)", r->n, r->max, r->path);
    return TS_OK;
}

int rejects_finish(rejects *r, size_t kept, size_t total, ts_err *err) {
    if (!kept && r->empty_ok) kept = 1;
    if (!kept && !total) return ts_fail(err, TS_EINPUT, "the input holds no shapes");
    if (!kept) return ts_fail(err, TS_EINPUT, "all %zu shapes were rejected (see %s)", total, r->path);
    if (fs_exists(r->path)) return TS_OK;
    return fs_write_atomic(r->path, REJECTS_HEADER "\n", strlen(REJECTS_HEADER) + 1, err);
}

void rejects_free(rejects *r) { tsv_free(&r->earlier); }
