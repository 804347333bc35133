/* teststage.h — for tests that run stage executables: a shell command's
 * exit status, and byte-for-byte file comparison. */
#ifndef TS_TESTSTAGE_H
#define TS_TESTSTAGE_H

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include "core/fsutil.h"

/* exit status of the command (128 + signal when it was killed) */
static inline int sh(const char *fmt, ...) {
    char cmd[8192];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(cmd, sizeof cmd, fmt, ap);
    va_end(ap);
    int st = system(cmd);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

static inline int same_file(const char *a, const char *b) {
    char *x = NULL, *y = NULL;
    size_t nx = 0, ny = 0;
    ts_err e = {0};
    int ok = !fs_read_all(a, 1 << 28, &x, &nx, &e) && !fs_read_all(b, 1 << 28, &y, &ny, &e) && nx == ny && !memcmp(x, y, nx);
    free(x), free(y);
    return ok;
}

/* 1 when the file holds the text (a stage's log naming what was wrong) */
static inline int file_has(const char *path, const char *text) {
    char *x = NULL;
    ts_err e = {0};
    int ok = !fs_read_all(path, 1 << 28, &x, NULL, &e) && strstr(x, text) != NULL;
    free(x);
    return ok;
}

#endif
