/* err.h — status codes and an error message carried up to main.
 *
 * Libraries never exit(): they fill a ts_err and return its code; only a
 * stage's or the runner's main() turns the code into an exit status. */
#ifndef TS_ERR_H
#define TS_ERR_H

#include <stddef.h>

enum {
    TS_OK = 0,
    TS_EFAIL = 1,     /* runner: a step failed */
    TS_EINPUT = 2,    /* bad input or usage: the message names file/key */
    TS_EINTERNAL = 3, /* a bug or an environment failure (I/O, memory) */
    TS_EINTR = 75,    /* interrupted, resumable (EX_TEMPFAIL) */
};

typedef struct {
    int code;
    char msg[1024];
} ts_err;

/* Sets err (if not NULL) and returns code, so callers can write
 * `return ts_fail(err, TS_EINPUT, "%s:%d: ...", ...)`. Only the first failure
 * is kept: a message from deeper down is more precise than one added later. */
int ts_fail(ts_err *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
/* Prefixes an existing message ("while reading X: <old message>"). */
int ts_wrap(ts_err *err, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
void ts_err_clear(ts_err *err);

/* Allocation that reports instead of aborting. */
void *ts_malloc(size_t n, ts_err *err);
void *ts_calloc(size_t n, size_t size, ts_err *err);
void *ts_realloc(void *p, size_t n, ts_err *err);
/* align a power of two; the size is rounded up to a multiple of it */
void *ts_aligned_alloc(size_t align, size_t n, ts_err *err);
char *ts_strdup(const char *s);

/* Fault injection: when TS_FAIL_ALLOC_AFTER=N is set, the N+1-th ts_malloc
 * family call fails, so tests can prove that out-of-memory is reported. */
void ts_alloc_fault_init(void);

/* Fault injection: when TS_KILL_AT=NAME:N is set, the N-th call of
 * ts_kill_point(NAME) kills the process with SIGKILL, so a resume test can
 * stop a stage at an exact point instead of racing it with a timer;
 * TS_KILL_RANK=R limits it to rank R of a data-parallel stage.
 * TS_TERM_AT=NAME:N sends SIGTERM there instead (an interrupt the stage must
 * checkpoint and exit 75 on); it returns once the interrupt is seen by
 * the check that ts_kill_point_term_check names (the stage contract's). */
void ts_kill_point(const char *name);
void ts_kill_point_term_check(int (*seen)(void));

#endif
