/* teststage.h — for tests that run stage executables: a shell command's
 * exit status, and byte-for-byte file comparison. */
#ifndef TS_TESTSTAGE_H
#define TS_TESTSTAGE_H

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "testhelp.h"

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

/* A test function run beside the caller in a child process, so that two single-threaded
 * stage runs share the two cores: the child's CHECK lines go to a temporary file, and
 * th_join prints them and counts them (testhelp.h's counters), failing when the child
 * crashed or could not start. Each side must use its own files, and the child must not
 * run OpenMP code once the parent has (libgomp's threads do not survive a fork). */
typedef struct {
    pid_t pid;
    FILE *out;
} th_job;

static inline th_job th_spawn(void (*fn)(void)) {
    th_job j = {-1, tmpfile()};
    fflush(stdout);
    if (j.out) j.pid = fork();
    if (j.pid == 0) {
        dup2(fileno(j.out), STDOUT_FILENO);
        fn();
        fflush(stdout);
        _exit(0);
    }
    return j;
}

static inline void th_join(th_job j, const char *name) {
    int st = 0;
    if (j.pid < 0 || waitpid(j.pid, &st, 0) != j.pid) {
        th_failed++;
        printf("FAIL %s: could not run in a child process\n", name);
        if (j.out) fclose(j.out);
        return;
    }
    char line[4096];
    rewind(j.out);
    while (fgets(line, sizeof line, j.out)) {
        fputs(line, stdout);
        if (!strncmp(line, "PASS ", 5)) th_passed++;
        else if (!strncmp(line, "FAIL ", 5)) th_failed++;
    }
    fclose(j.out);
    if (!WIFEXITED(st) || WEXITSTATUS(st)) {
        th_failed++;
        printf("FAIL %s: the child process ended with status %d\n", name, st);
    }
}

#endif
