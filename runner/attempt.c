#include "attempt.h"

#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"

static void marker(const char *work, const char *name, char *out, size_t cap) { snprintf(out, cap, "%s/%s", work, name); }

int attempt_failed(const char *work) {
    char p[PATH_MAX + 16];
    marker(work, "FAILED", p, sizeof p);
    return fs_exists(p);
}

/* the counts the interrupted attempt ran with ("" when it left none) */
static void counts_then(const char *work, char *out, size_t cap) {
    char p[PATH_MAX + 16], *text = NULL;
    ts_err e = {0};
    out[0] = 0;
    marker(work, "ATTEMPT", p, sizeof p);
    if (fs_read_all(p, cap - 1, &text, NULL, &e) == TS_OK) snprintf(out, cap, "%s", text);
    free(text);
}

/* the resume's reason: after a kept internal error, or after an interruption */
static void resume_reason(const char *work, int keep_reason, char *reason, size_t cap) {
    char p[PATH_MAX + 24], *why_failed = NULL;
    ts_err e = {0};
    marker(work, "FAILED_RESUMABLE", p, sizeof p);
    if (fs_read_all(p, 4096, &why_failed, NULL, &e) == TS_OK) {
        if (!keep_reason) snprintf(reason, cap, "resumed: failed earlier (%.300s) (%.150s)", why_failed, work);
        remove(p);
    } else if (!keep_reason) {
        snprintf(reason, cap, "resumed: interrupted earlier (%.400s)", work);
    }
    free(why_failed);
}

int attempt_prepare(const char *work, const char *stage, const stage_schema *sc, int threads, int ranks, int keep_reason, int *resumed,
                    char *reason, size_t cap, ts_err *err) {
    char now_ran[64], then_ran[64];
    snprintf(now_ran, sizeof now_ran, "threads=%d ranks=%d\n", threads, ranks);
    *resumed = 0;
    if (fs_is_dir(work)) {
        counts_then(work, then_ran, sizeof then_ran);
        /* a stage whose bytes depend on the thread or rank count resumes only at the counts it started with */
        int other_counts = sc->thread_dependent && then_ran[0] && strcmp(then_ran, now_ran);
        if (sc->resumable && !attempt_failed(work) && !other_counts) {
            *resumed = 1;
            resume_reason(work, keep_reason, reason, cap);
        } else {
            if (other_counts) {
                then_ran[strcspn(then_ran, "\n")] = 0;
                snprintf(reason, cap, "restarted: the interrupted attempt ran with %s, this run has threads=%d ranks=%d (stage %s's bytes depend on them)",
                         then_ran, threads, ranks, stage);
            }
            int rc = fs_rm_rf(work, err);
            if (rc) return rc;
        }
    }
    char out[PATH_MAX + 8], scratch[PATH_MAX + 16], attempt[PATH_MAX + 16];
    snprintf(out, sizeof out, "%s/out", work);
    snprintf(scratch, sizeof scratch, "%s/scratch", work);
    marker(work, "ATTEMPT", attempt, sizeof attempt);
    int rc = fs_mkdir_p(out, err);
    if (!rc) rc = fs_mkdir_p(scratch, err);
    if (!rc && !*resumed) rc = fs_write_atomic(attempt, now_ran, strlen(now_ran), err);
    return rc;
}

void attempt_mark_failed(const char *work, const stage_schema *sc, int exit_code, char *reason, size_t cap) {
    char p[PATH_MAX + 24];
    ts_err e = {0};
    if (exit_code == 3 && sc->resumable) {
        marker(work, "FAILED_RESUMABLE", p, sizeof p);
        fs_write_atomic(p, reason, strlen(reason), &e);
        size_t L = strlen(reason);
        snprintf(reason + L, cap - L, "; its finished work is kept and the next run resumes it");
    } else {
        marker(work, "FAILED", p, sizeof p);
        fs_write_atomic(p, reason, strlen(reason), &e);
    }
}
