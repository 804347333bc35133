#include "core/tsv.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"

#include <unistd.h>

static size_t count_fields(const char *line) {
    size_t n = 1;
    for (; *line; line++) n += *line == '\t';
    return n;
}

/* Cuts line at its tabs; stores at most max cell starts; returns the field count. */
static size_t split(char *line, char **cells, size_t max) {
    size_t n = 0;
    char *p = line;
    for (;;) {
        char *tab = strchr(p, '\t');
        if (n < max) cells[n] = p;
        n++;
        if (!tab) break;
        *tab = 0;
        p = tab + 1;
    }
    return n;
}

static int tsv_parse(tsv_table *t, const char *path, size_t len, ts_err *err);

int tsv_read(tsv_table *t, const char *path, ts_err *err) {
    memset(t, 0, sizeof *t);
    size_t len;
    int rc = fs_read_all(path, (size_t)1 << 30, &t->text, &len, err);
    if (rc) return rc;
    return tsv_parse(t, path, len, err);
}

/* Parses t->text (len bytes), which t then owns. */
static int tsv_parse(tsv_table *t, const char *path, size_t len, ts_err *err) {
    if (memchr(t->text, 0, len)) { tsv_free(t); return ts_fail(err, TS_EINPUT, "%s: binary data in a text table", path); }
    size_t nlines = 0;
    for (size_t i = 0; i < len; i++) nlines += t->text[i] == '\n';
    char **lines = ts_calloc(nlines + 2, sizeof *lines, err);
    if (!lines) { tsv_free(t); return TS_EINTERNAL; }
    size_t nl = 0;
    for (char *p = t->text; *p;) {
        char *nlp = strchr(p, '\n');
        if (nlp) *nlp = 0;
        size_t L = strlen(p);
        if (L && p[L - 1] == '\r') p[L - 1] = 0;
        if (*p) lines[nl++] = p;
        if (!nlp) break;
        p = nlp + 1;
    }
    if (!nl) { free(lines); tsv_free(t); return ts_fail(err, TS_EINPUT, "%s: empty table (no header line)", path); }
    size_t nc = count_fields(lines[0]);
    t->header = ts_calloc(nc, sizeof *t->header, err);
    t->rows = ts_calloc(nl, sizeof *t->rows, err);
    if (!t->header || !t->rows) { free(lines); tsv_free(t); return TS_EINTERNAL; }
    split(lines[0], t->header, nc);
    t->ncols = nc;
    for (size_t i = 1; i < nl; i++) {
        char **cells = ts_calloc(nc, sizeof *cells, err);
        if (!cells) { free(lines); tsv_free(t); return TS_EINTERNAL; }
        t->rows[t->nrows++] = cells;
        size_t got = split(lines[i], cells, nc);
        if (got != nc) {
            free(lines);
            tsv_free(t);
            return ts_fail(err, TS_EINPUT, "%s: line %zu has %zu fields, the header has %zu", path, i + 1, got, nc);
        }
    }
    free(lines);
    return TS_OK;
}

void tsv_free(tsv_table *t) {
    for (size_t i = 0; i < t->nrows; i++) free(t->rows[i]);
    free(t->rows);
    free(t->header);
    free(t->text);
    memset(t, 0, sizeof *t);
}

int tsv_col(const tsv_table *t, const char *name) {
    for (size_t i = 0; i < t->ncols; i++)
        if (!strcmp(t->header[i], name)) return (int)i;
    return -1;
}

int tsv_require(const tsv_table *t, const char *path, const char *const *cols, size_t n, ts_err *err) {
    for (size_t i = 0; i < n; i++)
        if (tsv_col(t, cols[i]) < 0) return ts_fail(err, TS_EINPUT, "%s: missing column '%s'", path, cols[i]);
    return TS_OK;
}

void tsv_clean(char *out, size_t cap, const char *s) {
    size_t j = 0;
    for (; *s && j + 1 < cap; s++) out[j++] = (*s == '\t' || *s == '\n' || *s == '\r') ? ' ' : *s;
    out[j] = 0;
}

int tsv_log_append(const char *path, const char *header, const char *line, ts_err *err) {
    int fresh = !fs_exists(path);
    FILE *f = fopen(path, "ab");
    if (!f) return ts_fail(err, TS_EINTERNAL, "%s: cannot append: %s", path, strerror(errno));
    if (fresh) fprintf(f, "%s\n", header);
    fprintf(f, "%s\n", line);
    int bad = fflush(f) != 0 || fsync(fileno(f)) != 0;
    bad |= fclose(f) != 0;
    return bad ? ts_fail(err, TS_EINTERNAL, "%s: write failed", path) : TS_OK;
}

int tsv_log_load(const char *path, tsv_table *t, ts_err *err) {
    memset(t, 0, sizeof *t);
    if (!fs_exists(path)) return TS_OK;
    size_t len;
    int rc = fs_read_all(path, (size_t)1 << 30, &t->text, &len, err);
    if (rc) return rc;
    /* a kill during an append leaves a last line without its newline: not a record */
    while (len && t->text[len - 1] != '\n') t->text[--len] = 0;
    if (!len) { free(t->text); t->text = NULL; return TS_OK; }
    return tsv_parse(t, path, len, err);
}

char **tsv_find(const tsv_table *t, const char *key) {
    for (size_t i = 0; i < t->nrows; i++)
        if (!strcmp(t->rows[i][0], key)) return t->rows[i];
    return NULL;
}
