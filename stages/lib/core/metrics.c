#include "core/metrics.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"

void metrics_init(ts_metrics *m) { memset(m, 0, sizeof *m); }

void metrics_free(ts_metrics *m) {
    free(m->flat);
    free(m->tables);
    memset(m, 0, sizeof *m);
}

static void append(ts_metrics *m, char **buf, size_t *n, size_t *cap, const char *fmt, ...) {
    char tmp[2048];
    va_list ap;
    va_start(ap, fmt);
    int w = vsnprintf(tmp, sizeof tmp, fmt, ap);
    va_end(ap);
    if (w < 0) return;
    size_t len = (size_t)w < sizeof tmp ? (size_t)w : sizeof tmp - 1;
    if (*n + len + 1 > *cap) {
        size_t nc = (*cap ? *cap * 2 : 1024);
        while (nc < *n + len + 1) nc *= 2;
        char *nb = realloc(*buf, nc);
        if (!nb) { m->failed = 1; return; }
        *buf = nb;
        *cap = nc;
    }
    memcpy(*buf + *n, tmp, len + 1);
    *n += len;
}

void yaml_quote(char *out, size_t cap, const char *s) {
    size_t j = 0;
    if (cap < 3) { if (cap) out[0] = 0; return; }
    out[j++] = '"';
    for (; *s && j + 3 < cap; s++) {
        unsigned char c = (unsigned char)*s;
        if (c == '"' || c == '\\') { out[j++] = '\\'; out[j++] = (char)c; }
        else if (c == '\n') { out[j++] = '\\'; out[j++] = 'n'; }
        else if (c == '\t') { out[j++] = '\\'; out[j++] = 't'; }
        else if (c < 0x20) out[j++] = ' ';
        else out[j++] = (char)c;
    }
    out[j++] = '"';
    out[j] = 0;
}

void metrics_num(ts_metrics *m, const char *name, double v) {
    append(m, &m->flat, &m->nflat, &m->capflat, "%s: %.9g\n", name, v);
}

void metrics_int(ts_metrics *m, const char *name, long long v) {
    append(m, &m->flat, &m->nflat, &m->capflat, "%s: %lld\n", name, v);
}

void metrics_str(ts_metrics *m, const char *name, const char *v) {
    char q[1024];
    yaml_quote(q, sizeof q, v);
    append(m, &m->flat, &m->nflat, &m->capflat, "%s: %s\n", name, q);
}

void metrics_table(ts_metrics *m, const char *name, const char *const *cols, size_t ncols) {
    append(m, &m->tables, &m->ntab, &m->captab, "  %s:\n    columns: [", name);
    for (size_t i = 0; i < ncols; i++) append(m, &m->tables, &m->ntab, &m->captab, "%s%s", i ? ", " : "", cols[i]);
    append(m, &m->tables, &m->ntab, &m->captab, "]\n    rows:\n");
}

void metrics_row(ts_metrics *m, const char *const *cells, size_t ncells) {
    append(m, &m->tables, &m->ntab, &m->captab, "      - [");
    for (size_t i = 0; i < ncells; i++) {
        char q[512];
        yaml_quote(q, sizeof q, cells[i]);
        append(m, &m->tables, &m->ntab, &m->captab, "%s%s", i ? ", " : "", q);
    }
    append(m, &m->tables, &m->ntab, &m->captab, "]\n");
}

int metrics_write(const ts_metrics *m, const char *path, ts_err *err) {
    if (m->failed) return ts_fail(err, TS_EINTERNAL, "%s: out of memory while collecting metrics", path);
    fs_atomic a;
    int rc = fs_atomic_open(&a, path, err);
    if (rc) return rc;
    if (m->flat) fputs(m->flat, a.f);
    if (m->tables) { fputs("tables:\n", a.f); fputs(m->tables, a.f); }
    return fs_atomic_commit(&a, err);
}
