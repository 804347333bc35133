#include "core/shardmerge.h"

#include <errno.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"

typedef struct {
    const char *id;
    size_t pos;
} id_pos;

typedef struct {
    size_t pos;
    char *line;
} table_row;

typedef struct {
    char name[256];
    char *header;
    table_row *rows;
    size_t n, cap;
} table;

static int cmp_id(const void *a, const void *b) { return strcmp(((const id_pos *)a)->id, ((const id_pos *)b)->id); }
static int cmp_row(const void *a, const void *b) {
    const table_row *x = a, *y = b;
    return (x->pos > y->pos) - (x->pos < y->pos);
}

/* Where the id of a table row stands in the input, or -1. */
static long position(const id_pos *ix, size_t n, const char *line) {
    char id[512];
    size_t L = strcspn(line, "\t");
    if (L >= sizeof id) return -1;
    memcpy(id, line, L);
    id[L] = 0;
    id_pos key = {id, 0};
    const id_pos *hit = bsearch(&key, ix, n, sizeof *ix, cmp_id);
    return hit ? (long)hit->pos : -1;
}

static table *table_get(table **ts, size_t *nt, const char *name, ts_err *err) {
    for (size_t i = 0; i < *nt; i++)
        if (!strcmp((*ts)[i].name, name)) return &(*ts)[i];
    table *g = realloc(*ts, (*nt + 1) * sizeof *g);
    if (!g) return ts_fail(err, TS_EINTERNAL, "out of memory"), NULL;
    *ts = g;
    table *t = &g[(*nt)++];
    memset(t, 0, sizeof *t);
    snprintf(t->name, sizeof t->name, "%s", name);
    return t;
}

/* the rows of one share's table, each placed by its id */
static int table_add(table *t, const char *path, const id_pos *ix, size_t nix, ts_err *err) {
    char *text;
    int rc = fs_read_all(path, (size_t)1 << 31, &text, NULL, err);
    if (rc) return rc;
    char *save = NULL, *line = strtok_r(text, "\n", &save);
    if (!line) { free(text); return ts_fail(err, TS_EINPUT, "%s: empty table (no header)", path); }
    if (!t->header) t->header = ts_strdup(line);
    else if (strcmp(t->header, line)) rc = ts_fail(err, TS_EINPUT, "%s: its header differs from another share's", path);
    for (line = strtok_r(NULL, "\n", &save); line && !rc; line = strtok_r(NULL, "\n", &save)) {
        long pos = position(ix, nix, line);
        if (pos < 0) { rc = ts_fail(err, TS_EINPUT, "%s: row '%.60s' names no item of the input", path, line); break; }
        if (t->n == t->cap) {
            t->cap = t->cap ? 2 * t->cap : 64;
            table_row *g = realloc(t->rows, t->cap * sizeof *g);
            if (!g) { rc = ts_fail(err, TS_EINTERNAL, "out of memory"); break; }
            t->rows = g;
        }
        t->rows[t->n].pos = (size_t)pos;
        t->rows[t->n++].line = ts_strdup(line);
    }
    free(text);
    return rc;
}

static int table_write(table *t, const char *dir, ts_err *err) {
    qsort(t->rows, t->n, sizeof *t->rows, cmp_row);
    char path[PATH_MAX + 300];
    snprintf(path, sizeof path, "%s/%s", dir, t->name);
    fs_atomic fa;
    int rc = fs_atomic_open(&fa, path, err);
    if (rc) return rc;
    fprintf(fa.f, "%s\n", t->header);
    for (size_t i = 0; i < t->n; i++) fprintf(fa.f, "%s\n", t->rows[i].line);
    return fs_atomic_commit(&fa, err);
}

/* an item file into place: a hard link, a copy where links cannot go */
static int place_file(const char *from, const char *to, ts_err *err) {
    char dir[PATH_MAX + 300];
    snprintf(dir, sizeof dir, "%s", to);
    char *slash = strrchr(dir, '/');
    if (slash) {
        *slash = 0;
        int rc = fs_mkdir_p(dir, err);
        if (rc) return rc;
    }
    if (fs_exists(to)) return ts_fail(err, TS_EINPUT, "%s: written by two shares", to);
    if (link(from, to) == 0) return TS_OK;
    if (errno != EXDEV && errno != EPERM && errno != EMLINK) return ts_fail(err, TS_EINTERNAL, "%s: cannot link to %s: %s", to, from, strerror(errno));
    return fs_copy_file(from, to, (size_t)1 << 34, err);
}

static int is_table(const char *rel) { size_t L = strlen(rel); return !strchr(rel, '/') && L > 4 && !strcmp(rel + L - 4, ".tsv"); }

int shard_merge_set(const stage_ctx *S, const char *name, const char *const *order, size_t n, shard_merge_counts *counts, ts_err *err) {
    memset(counts, 0, sizeof *counts);
    char *const *parts;
    size_t np = stage_shard_parts(S, name, &parts);
    const char *out = stage_out(S, name);
    char part[PATH_MAX];
    int resumed, rc = stage_out_dir_begin(out, 0, part, sizeof part, &resumed, err);
    if (rc) return rc;
    id_pos *ix = calloc(n + 1, sizeof *ix);
    if (!ix) return ts_fail(err, TS_EINTERNAL, "out of memory");
    for (size_t i = 0; i < n; i++) ix[i].id = order[i], ix[i].pos = i;
    qsort(ix, n, sizeof *ix, cmp_id);
    table *ts = NULL;
    size_t nt = 0;
    for (size_t s = 0; s < np && !rc; s++) {
        fs_list l;
        if ((rc = fs_walk(parts[s], &l, err))) break;
        for (size_t f = 0; f < l.n && !rc; f++) {
            const char *rel = l.paths[f];
            char from[PATH_MAX + 300], to[PATH_MAX + 300];
            snprintf(from, sizeof from, "%s/%s", parts[s], rel);
            snprintf(to, sizeof to, "%s/%s", part, rel);
            if (rel[0] == '.') continue; /* the output marker: the merge writes its own */
            ts_kill_point("shardmerge.file"); /* the interrupt test: a signal in the middle of the merge */
            if (stage_interrupted()) {
                rc = ts_fail(err, TS_EINTR, "interrupted merging share %zu of %zu; nothing is published, a rerun merges again", s + 1, np);
                break;
            }
            if (is_table(rel)) {
                table *t = table_get(&ts, &nt, rel, err);
                rc = t ? table_add(t, from, ix, n, err) : TS_EINTERNAL;
            } else {
                rc = place_file(from, to, err);
            }
        }
        fs_list_free(&l);
    }
    for (size_t i = 0; i < nt && !rc; i++) {
        rc = table_write(&ts[i], part, err);
        if (!strcmp(ts[i].name, "index.tsv")) counts->kept = ts[i].n;
        if (!strcmp(ts[i].name, "rejects.tsv")) counts->rejected = ts[i].n;
    }
    if (!rc && !counts->kept) rc = n ? ts_fail(err, TS_EINPUT, "all %zu items were rejected (see the shares' rejects.tsv)", n) : ts_fail(err, TS_EINPUT, "the input holds no items");
    if (!rc) rc = stage_out_dir_commit(out, part, err);
    for (size_t i = 0; i < nt; i++) {
        for (size_t r = 0; r < ts[i].n; r++) free(ts[i].rows[r].line);
        free(ts[i].rows);
        free(ts[i].header);
    }
    free(ts);
    free(ix);
    return rc;
}

int shard_merge_run(stage_ctx *S, const char *name, const char *const *order, size_t n, ts_err *err) {
    shard_merge_counts c;
    int rc = shard_merge_set(S, name, order, n, &c, err);
    if (rc) return rc;
    metrics_int(&S->metrics, "shapes", (long long)c.kept);
    metrics_int(&S->metrics, "rejected", (long long)c.rejected);
    metrics_int(&S->metrics, "shares", S->shard_n);
    printf("%s: %zu shapes (%zu rejected) merged from %d shares in %s\n", S->schema.stage, c.kept, c.rejected, S->shard_n, stage_out(S, name));
    return TS_OK;
}
