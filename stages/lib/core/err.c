#include "core/err.h"

#include <signal.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static atomic_long g_alloc_budget = -1; /* <0: unlimited; atomic: threads allocate too */

void ts_alloc_fault_init(void) {
    const char *s = getenv("TS_FAIL_ALLOC_AFTER");
    if (s && *s) g_alloc_budget = strtol(s, NULL, 10);
}

static int (*g_term_seen)(void);

void ts_kill_point_term_check(int (*seen)(void)) { g_term_seen = seen; }

void ts_kill_point(const char *name) {
    static atomic_long hits, term_hits;
    size_t n = strlen(name);
    const char *t = getenv("TS_TERM_AT"); /* the same, but a SIGTERM: the stage checkpoints and exits 75 */
    if (t && !strncmp(t, name, n) && t[n] == ':' && atomic_fetch_add(&term_hits, 1) + 1 == strtol(t + n + 1, NULL, 10)) {
        kill(getpid(), SIGTERM); /* to the process: the thread that takes signals sees it */
        /* back only once it has: the next check for an interrupt sees it, so the point is exact */
        for (int i = 0; g_term_seen && !g_term_seen() && i < 5000; i++) usleep(1000);
    }
    const char *s = getenv("TS_KILL_AT");
    if (!s || strncmp(s, name, n) || s[n] != ':') return;
    /* TS_KILL_RANK=R: only that rank of a data-parallel stage dies */
    const char *only = getenv("TS_KILL_RANK"), *mine = getenv("OMPI_COMM_WORLD_RANK");
    if (only && (!mine || strcmp(only, mine))) return;
    if (atomic_fetch_add(&hits, 1) + 1 == strtol(s + n + 1, NULL, 10)) raise(SIGKILL);
}

static int alloc_allowed(void) {
    long b = atomic_load(&g_alloc_budget);
    while (b > 0 && !atomic_compare_exchange_weak(&g_alloc_budget, &b, b - 1)) {
    }
    return b != 0; /* unlimited, or one of the budget taken */
}

int ts_fail(ts_err *err, int code, const char *fmt, ...) {
    if (!err) return code;
    if (err->code != TS_OK) return err->code;
    err->code = code;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err->msg, sizeof err->msg, fmt, ap);
    va_end(ap);
    return code;
}

int ts_wrap(ts_err *err, const char *fmt, ...) {
    if (!err) return TS_EINTERNAL;
    char prefix[512], old[sizeof err->msg];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(prefix, sizeof prefix, fmt, ap);
    va_end(ap);
    memcpy(old, err->msg, sizeof old);
    snprintf(err->msg, sizeof err->msg, "%.500s: %.500s", prefix, old);
    if (err->code == TS_OK) err->code = TS_EINTERNAL;
    return err->code;
}

void ts_err_clear(ts_err *err) {
    err->code = TS_OK;
    err->msg[0] = 0;
}

void *ts_malloc(size_t n, ts_err *err) {
    void *p = alloc_allowed() ? malloc(n ? n : 1) : NULL;
    if (!p) ts_fail(err, TS_EINTERNAL, "out of memory (%zu bytes)", n);
    return p;
}

void *ts_calloc(size_t n, size_t size, ts_err *err) {
    void *p = alloc_allowed() ? calloc(n ? n : 1, size ? size : 1) : NULL;
    if (!p) ts_fail(err, TS_EINTERNAL, "out of memory (%zu x %zu bytes)", n, size);
    return p;
}

void *ts_realloc(void *old, size_t n, ts_err *err) {
    void *p = alloc_allowed() ? realloc(old, n ? n : 1) : NULL;
    if (!p) ts_fail(err, TS_EINTERNAL, "out of memory (%zu bytes)", n);
    return p;
}

void *ts_aligned_alloc(size_t align, size_t n, ts_err *err) {
    size_t rounded = (n ? n : 1) + align - 1;
    void *p = alloc_allowed() ? aligned_alloc(align, rounded - rounded % align) : NULL;
    if (!p) ts_fail(err, TS_EINTERNAL, "out of memory (%zu bytes)", n);
    return p;
}

char *ts_strdup(const char *s) {
    size_t n = strlen(s) + 1;
    char *p = malloc(n);
    if (p) memcpy(p, s, n);
    return p;
}
