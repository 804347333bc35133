#include "geom/meshset.h"

#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/shardmerge.h"

int meshset_valid_id(const char *id) {
    if (!*id || *id == '.' || strlen(id) > 120) return 0;
    for (const char *p = id; *p; p++)
        if (!((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9') || *p == '-' || *p == '_' || *p == '.'))
            return 0;
    return 1;
}

void meshset_format_row(const meshset_row *r, char *out, size_t cap) {
    char src[512];
    tsv_clean(src, sizeof src, r->source);
    snprintf(out, cap, "%s\t%s\t%s\t%zu\t%zu\t%s\t%s\t%s", r->id, r->domain, r->file, r->vertices, r->faces, src,
             r->split[0] ? r->split : "-", r->counterpart[0] ? r->counterpart : "-");
}

int meshset_put_mesh(const char *dir, meshset_row *r, const mesh *m, ts_err *err) {
    if (!meshset_valid_id(r->id)) return ts_fail(err, TS_EINPUT, "mesh id '%s' is not a safe file name", r->id);
    char sub[PATH_MAX], path[PATH_MAX];
    if (fs_join(sub, sizeof sub, dir, "meshes")) return ts_fail(err, TS_EINPUT, "%s: path too long", dir);
    int rc = fs_mkdir_p(sub, err);
    if (rc) return rc;
    snprintf(r->file, sizeof r->file, "meshes/%s.ply", r->id);
    if (fs_join(path, sizeof path, dir, r->file)) return ts_fail(err, TS_EINPUT, "%s: path too long", dir);
    r->vertices = m->nv;
    r->faces = m->nf;
    return mesh_write_ply(m, path, err);
}

int meshset_write_index(const char *dir, const meshset_row *rows, size_t n, ts_err *err) {
    char path[PATH_MAX];
    if (fs_join(path, sizeof path, dir, "index.tsv")) return ts_fail(err, TS_EINPUT, "%s: path too long", dir);
    fs_atomic a;
    int rc = fs_atomic_open(&a, path, err);
    if (rc) return rc;
    fprintf(a.f, "%s\n", MESHSET_HEADER);
    for (size_t i = 0; i < n; i++) {
        char line[2048];
        meshset_format_row(&rows[i], line, sizeof line);
        fprintf(a.f, "%s\n", line);
    }
    return fs_atomic_commit(&a, err);
}

int meshset_open(meshset *s, const char *dir, ts_err *err) {
    memset(s, 0, sizeof *s);
    snprintf(s->dir, sizeof s->dir, "%s", dir);
    char path[PATH_MAX];
    if (fs_join(path, sizeof path, dir, "index.tsv")) return ts_fail(err, TS_EINPUT, "%s: path too long", dir);
    if (!fs_is_dir(dir)) return ts_fail(err, TS_EINPUT, "%s: not a meshset folder", dir);
    int rc = tsv_read(&s->t, path, err);
    if (rc) return rc;
    static const char *need[] = {"id", "domain", "file", "vertices", "faces", "source"};
    if ((rc = tsv_require(&s->t, path, need, 6, err))) { tsv_free(&s->t); return rc; }
    s->c_id = tsv_col(&s->t, "id");
    s->c_domain = tsv_col(&s->t, "domain");
    s->c_file = tsv_col(&s->t, "file");
    s->c_split = tsv_col(&s->t, "split");
    s->c_counterpart = tsv_col(&s->t, "counterpart");
    for (size_t i = 0; i < s->t.nrows; i++) {
        const char *f = s->t.rows[i][s->c_file];
        if (!*f || f[0] == '/' || strstr(f, ".."))
            { tsv_free(&s->t); return ts_fail(err, TS_EINPUT, "%s: line %zu: file '%s' must be a path inside the meshset", path, i + 2, f); }
    }
    return TS_OK;
}

void meshset_close(meshset *s) { tsv_free(&s->t); }
size_t meshset_count(const meshset *s) { return s->t.nrows; }
const char *meshset_id(const meshset *s, size_t i) { return s->t.rows[i][s->c_id]; }
int meshset_shard_merge(stage_ctx *S, const char *name, const meshset *s, ts_err *err) {
    const char **ids = ts_malloc((s->t.nrows + 1) * sizeof *ids, err);
    if (!ids) return TS_EINTERNAL;
    for (size_t i = 0; i < s->t.nrows; i++) ids[i] = meshset_id(s, i);
    int rc = shard_merge_run(S, name, ids, s->t.nrows, err);
    free(ids);
    return rc;
}
const char *meshset_loop_id(void *ctx, size_t i) { return meshset_id(*(const meshset **)ctx, i); }
const char *meshset_loop_file(void *ctx, size_t i) {
    const meshset *in = *(const meshset **)ctx;
    return in->t.rows[i][in->c_file];
}
const char *meshset_domain(const meshset *s, size_t i) { return s->t.rows[i][s->c_domain]; }
const char *meshset_split(const meshset *s, size_t i) { return s->c_split < 0 ? "-" : s->t.rows[i][s->c_split]; }

int meshset_load(const meshset *s, size_t i, mesh *m, ts_err *err) {
    char path[PATH_MAX];
    if (fs_join(path, sizeof path, s->dir, s->t.rows[i][s->c_file])) return ts_fail(err, TS_EINPUT, "%s: path too long", s->dir);
    return mesh_read_ply(m, path, err);
}

void meshset_row_parse(char **c, meshset_row *r) {
    memset(r, 0, sizeof *r);
    snprintf(r->id, sizeof r->id, "%s", c[0]);
    snprintf(r->domain, sizeof r->domain, "%s", c[1]);
    snprintf(r->file, sizeof r->file, "%s", c[2]);
    r->vertices = strtoull(c[3], NULL, 10);
    r->faces = strtoull(c[4], NULL, 10);
    snprintf(r->source, sizeof r->source, "%s", c[5]);
    snprintf(r->split, sizeof r->split, "%s", c[6]);
    snprintf(r->counterpart, sizeof r->counterpart, "%s", c[7]);
}

static void done_path(const char *dir, char *p, size_t cap) { snprintf(p, cap, "%s/.done.tsv", dir); }

int meshset_done_append(const char *dir, const meshset_row *r, ts_err *err) {
    char p[PATH_MAX + 16], line[2048];
    done_path(dir, p, sizeof p);
    meshset_format_row(r, line, sizeof line);
    return tsv_log_append(p, MESHSET_HEADER, line, err);
}

int meshset_done_load(const char *dir, tsv_table *t, ts_err *err) {
    char p[PATH_MAX + 16];
    done_path(dir, p, sizeof p);
    int rc = tsv_log_load(p, t, err);
    if (!rc && t->nrows && t->ncols != 8) { tsv_free(t); return ts_fail(err, TS_EINPUT, "%s: not a record of finished items", p); }
    return rc;
}

int meshset_done_get(const tsv_table *t, const char *id, meshset_row *r) {
    char **c = tsv_find(t, id);
    if (!c) return 0;
    meshset_row_parse(c, r);
    return 1;
}

void meshset_done_remove(const char *dir) {
    char p[PATH_MAX + 16];
    done_path(dir, p, sizeof p);
    remove(p);
}

