#include "core/strvec.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/err.h"

static void push_owned(strvec *sv, char *s) {
    if (!s) { sv->failed = 1; return; }
    if (sv->n + 2 > sv->cap) {
        size_t cap = sv->cap ? 2 * sv->cap : 16;
        ts_err e = {0};
        char **v = ts_realloc(sv->v, cap * sizeof *v, &e);
        if (!v) { free(s); sv->failed = 1; return; }
        sv->v = v, sv->cap = cap;
    }
    sv->v[sv->n++] = s;
    sv->v[sv->n] = NULL;
}

void strvec_push(strvec *sv, const char *s) {
    ts_err e = {0};
    size_t len = strlen(s);
    char *c = ts_malloc(len + 1, &e);
    if (c) memcpy(c, s, len + 1);
    push_owned(sv, c);
}

void strvec_pushf(strvec *sv, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    int len = vsnprintf(NULL, 0, fmt, ap);
    va_end(ap);
    ts_err e = {0};
    char *s = len < 0 ? NULL : ts_malloc((size_t)len + 1, &e);
    if (s) {
        va_start(ap, fmt);
        vsnprintf(s, (size_t)len + 1, fmt, ap);
        va_end(ap);
    }
    push_owned(sv, s);
}

int strvec_ok(const strvec *sv) { return !sv->failed && sv->v; }

void strvec_clear(strvec *sv) {
    for (size_t i = 0; i < sv->n; i++) free(sv->v[i]);
    free(sv->v);
    memset(sv, 0, sizeof *sv);
}
