/* trishift-import — a folder of meshes into a meshset in the canonical frame.
 *
 * Finds shapes by layout (flat folder, ShapeNetCore v1 or v2), optionally
 * keeps only those named in split lists (which give domain and split), reads
 * each with the geometry readers, welds exact duplicates, drops degenerate
 * faces, turns the data's up axis into +Y and normalises. A shape that
 * cannot be read is recorded in rejects.tsv with its reason. Resumable. */
#include <dirent.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "core/rejects.h"
#include "core/setloop.h"
#include "core/fsutil.h"
#include "core/stage.h"
#include "core/tsv.h"
#include "geom/meshio.h"
#include "geom/meshops.h"
#include "geom/meshset.h"


typedef struct {
    char id[128], path[PATH_MAX], domain[64], split[16];
    char up[4], front[4]; /* its own orientation from the orientations table, "" for the step's */
} shape;

/* the params, bound once (bind_params) */
typedef struct {
    const char *layout, *synset, *domain, *up, *front; /* front "auto": from the layout found */
    double weld;
    long long max_rejects;
} import_params;

static void bind_params(import_params *P, const stage_ctx *ctx) {
    P->layout = stage_str(ctx, "layout"), P->synset = stage_str(ctx, "synset"), P->domain = stage_str(ctx, "domain");
    P->up = stage_str(ctx, "up"), P->front = stage_str(ctx, "front");
    P->weld = stage_float(ctx, "weld");
    P->max_rejects = stage_int(ctx, "max_rejects");
}

typedef struct {
    shape *s;
    size_t n, cap;
} shape_list;

static int push(shape_list *l, const char *id, const char *path, const char *domain, ts_err *err) {
    if (l->n == l->cap) {
        size_t nc = l->cap ? 2 * l->cap : 64;
        shape *ns = ts_realloc(l->s, nc * sizeof *ns, err);
        if (!ns) return TS_EINTERNAL;
        l->s = ns;
        l->cap = nc;
    }
    shape *s = &l->s[l->n++];
    memset(s, 0, sizeof *s);
    snprintf(s->id, sizeof s->id, "%s", id);
    snprintf(s->path, sizeof s->path, "%s", path);
    snprintf(s->domain, sizeof s->domain, "%s", domain);
    snprintf(s->split, sizeof s->split, "-");
    return TS_OK;
}

/* A file name made into a safe id: other characters become '_'. */
static void safe_id(const char *in, char *out, size_t cap) {
    size_t j = 0;
    for (; *in && j + 1 < cap; in++) {
        char c = *in;
        out[j++] = ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-' || c == '_' || c == '.') ? c : '_';
    }
    out[j] = 0;
    if (out[0] == '.') out[0] = '_';
}

static int cmp_shape(const void *a, const void *b) { return strcmp(((const shape *)a)->id, ((const shape *)b)->id); }

static const char *base_name(const char *p) {
    const char *s = strrchr(p, '/');
    return s ? s + 1 : p;
}

static int discover(const char *root, const char *layout, const char *synset, const char *domain, shape_list *out, char *used_layout,
                    ts_err *err) {
    fs_list l;
    int rc = fs_walk(root, &l, err);
    if (rc) return rc;
    int v1 = 0, v2 = 0;
    for (size_t i = 0; i < l.n; i++) {
        size_t L = strlen(l.paths[i]);
        if (L >= 28 && !strcmp(l.paths[i] + L - 28, "/models/model_normalized.obj")) v2++;
        else if (L >= 10 && !strcmp(l.paths[i] + L - 10, "/model.obj")) v1++;
    }
    const char *lay = layout;
    if (!strcmp(layout, "auto")) lay = v2 ? "shapenet_v2" : v1 ? "shapenet_v1" : "flat";
    snprintf(used_layout, 32, "%s", lay);
    for (size_t i = 0; i < l.n && !rc; i++) {
        const char *rel = l.paths[i];
        char full[PATH_MAX], id[128], dom[64];
        fs_join(full, sizeof full, root, rel);
        if (!strcmp(lay, "flat")) {
            if (mesh_format_of(rel) == MESH_FMT_UNKNOWN) continue;
            char stem[256];
            snprintf(stem, sizeof stem, "%s", base_name(rel));
            char *dot = strrchr(stem, '.');
            if (dot) *dot = 0;
            safe_id(stem, id, sizeof id);
            /* the folder a file sits in names its domain unless the param does */
            char folder[256] = "";
            const char *slash = strrchr(rel, '/');
            if (slash) {
                snprintf(folder, sizeof folder, "%.*s", (int)(slash - rel), rel);
                const char *s2 = strrchr(folder, '/');
                if (s2) memmove(folder, s2 + 1, strlen(s2));
            }
            snprintf(dom, sizeof dom, "%s", *domain ? domain : *folder ? folder : base_name(root));
        } else {
            const char *tail = !strcmp(lay, "shapenet_v2") ? "/models/model_normalized.obj" : "/model.obj";
            size_t L = strlen(rel), T = strlen(tail);
            if (L <= T || strcmp(rel + L - T, tail)) continue;
            /* <synset>/<model><tail> */
            char head[PATH_MAX];
            snprintf(head, sizeof head, "%.*s", (int)(L - T), rel);
            char *s = strchr(head, '/');
            if (!s || strchr(s + 1, '/')) continue;
            *s = 0;
            if (*synset && strcmp(head, synset)) continue;
            safe_id(s + 1, id, sizeof id);
            snprintf(dom, sizeof dom, "%s", *domain ? domain : head);
        }
        rc = push(out, id, full, dom, err);
    }
    fs_list_free(&l);
    if (rc) return rc;
    qsort(out->s, out->n, sizeof *out->s, cmp_shape);
    for (size_t i = 1; i < out->n; i++)
        if (!strcmp(out->s[i].id, out->s[i - 1].id))
            return ts_fail(err, TS_EINPUT, "two shapes would both be '%s': %s and %s", out->s[i].id, out->s[i - 1].path, out->s[i].path);
    return TS_OK;
}

/* Split lists: <domain>_<train|test|val>.txt or <domain>.txt, one id per line. */
static int apply_splits(const char *dir, shape_list *l, ts_err *err) {
    fs_list files;
    int rc = fs_walk(dir, &files, err);
    if (rc) return rc;
    unsigned char *keep = calloc(l->n + 1, 1);
    size_t listed = 0, missing = 0;
    for (size_t f = 0; f < files.n && !rc; f++) {
        const char *name = base_name(files.paths[f]);
        size_t L = strlen(name);
        if (L < 5 || strcasecmp(name + L - 4, ".txt")) continue;
        char dom[64], split[16] = "-";
        snprintf(dom, sizeof dom, "%.*s", (int)(L - 4), name);
        char *us = strrchr(dom, '_');
        if (us && (!strcmp(us + 1, "train") || !strcmp(us + 1, "test") || !strcmp(us + 1, "val"))) {
            snprintf(split, sizeof split, "%s", us + 1);
            *us = 0;
        }
        char full[PATH_MAX], *text;
        fs_join(full, sizeof full, dir, files.paths[f]);
        if ((rc = fs_read_all(full, 64 << 20, &text, NULL, err))) break;
        long line = 0;
        char *save = NULL;
        for (char *tok = strtok_r(text, "\n", &save); tok; tok = strtok_r(NULL, "\n", &save)) {
            line++;
            tok[strcspn(tok, "\r \t")] = 0;
            if (!*tok || *tok == '#') continue;
            char id[128];
            safe_id(tok, id, sizeof id);
            shape key;
            snprintf(key.id, sizeof key.id, "%s", id);
            shape *s = bsearch(&key, l->s, l->n, sizeof *l->s, cmp_shape);
            listed++;
            if (!s) { missing++; continue; }
            size_t k = (size_t)(s - l->s);
            if (keep[k]) {
                fprintf(stderr, "trishift-import: %s:%ld: %s is already listed as %s/%s; keeping that\n", full, line, id, s->domain, s->split);
                continue;
            }
            keep[k] = 1;
            snprintf(s->domain, sizeof s->domain, "%s", dom);
            snprintf(s->split, sizeof s->split, "%s", split);
        }
        free(text);
    }
    fs_list_free(&files);
    if (!rc && listed == 0) rc = ts_fail(err, TS_EINPUT, "%s: no split lists (<domain>_<split>.txt) with ids found", dir);
    if (!rc) {
        size_t n = 0;
        for (size_t i = 0; i < l->n; i++) if (keep[i]) l->s[n++] = l->s[i];
        l->n = n;
        if (missing) fprintf(stderr, "trishift-import: %zu listed ids have no mesh in the input\n", missing);
    }
    free(keep);
    return rc;
}

static int one_of(const char *v, const char *const *choices) {
    for (; *choices; choices++)
        if (!strcmp(v, *choices)) return 1;
    return 0;
}

/* The orientations table (orientations.tsv: id, up, front; "-" keeps the
 * step's): each listed shape gets its own up and front, so a collection that
 * mixes conventions is fixed file by file. An id with no mesh, or a value
 * outside the params' choices, is an error naming the line. */
static int apply_orientations(const char *dir, shape_list *l, ts_err *err) {
    static const char *const ups[] = {"y", "z", "x", "-y", "-z", "-x", "-", NULL}, *const fronts[] = {"+z", "-z", "+x", "-x", "-", NULL};
    static const char *const cols[] = {"id", "up", "front"};
    char path[PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/orientations.tsv", dir);
    if (!fs_exists(path)) return ts_fail(err, TS_EINPUT, "input orientations: %s has no orientations.tsv (columns id, up, front)", dir);
    tsv_table t;
    int rc = tsv_read(&t, path, err);
    if (rc) return rc;
    rc = tsv_require(&t, path, cols, 3, err);
    int ci = tsv_col(&t, "id"), cu = tsv_col(&t, "up"), cf = tsv_col(&t, "front");
    for (size_t r = 0; !rc && r < t.nrows; r++) {
        const char *id = t.rows[r][ci], *up = t.rows[r][cu], *front = t.rows[r][cf];
        long line = (long)r + 2; /* after the header */
        shape key;
        snprintf(key.id, sizeof key.id, "%s", id);
        shape *sh = bsearch(&key, l->s, l->n, sizeof *l->s, cmp_shape);
        if (!sh) rc = ts_fail(err, TS_EINPUT, "%s:%ld: no mesh with id '%s' in the input", path, line, id);
        else if (!one_of(up, ups)) rc = ts_fail(err, TS_EINPUT, "%s:%ld: up '%s' is not one of y, z, x, -y, -z, -x, -", path, line, up);
        else if (!one_of(front, fronts)) rc = ts_fail(err, TS_EINPUT, "%s:%ld: front '%s' is not one of +z, -z, +x, -x, -", path, line, front);
        else {
            snprintf(sh->up, sizeof sh->up, "%s", strcmp(up, "-") ? up : "");
            snprintf(sh->front, sizeof sh->front, "%s", strcmp(front, "-") ? front : "");
        }
    }
    tsv_free(&t);
    return rc;
}

/* Rotation taking the data's up axis to +Y (right-handed, no mirroring). */
static void make_up_y(mesh *m, const char *up) {
    for (size_t i = 0; i < m->nv; i++) {
        float *p = m->v + 3 * i, x = p[0], y = p[1], z = p[2];
        if (!strcmp(up, "z")) { p[0] = x; p[1] = z; p[2] = -y; }
        else if (!strcmp(up, "x")) { p[0] = -y; p[1] = x; p[2] = z; }
        else if (!strcmp(up, "-y")) { p[0] = x; p[1] = -y; p[2] = -z; }
        else if (!strcmp(up, "-z")) { p[0] = x; p[1] = -z; p[2] = y; }
        else if (!strcmp(up, "-x")) { p[0] = y; p[1] = -x; p[2] = z; }
    }
}

/* Rotation about +Y taking the data's front (after make_up_y) to +Z. */
static void make_front_z(mesh *m, const char *front) {
    for (size_t i = 0; i < m->nv; i++) {
        float *p = m->v + 3 * i, x = p[0], z = p[2];
        if (!strcmp(front, "-z")) { p[0] = -x; p[2] = -z; }
        else if (!strcmp(front, "+x")) { p[0] = -z; p[2] = x; }
        else if (!strcmp(front, "-x")) { p[0] = z; p[2] = -x; }
    }
}

/* `front: auto`: what each layout's convention says (ShapeNetCore v2 faces -Z) */
static const char *front_of(const char *front, const char *layout) {
    if (strcmp(front, "auto")) return front;
    return !strcmp(layout, "shapenet_v2") ? "-z" : "+z";
}

static int import_one(const shape *s, const import_params *P, const char *front, const char *part, meshset_row *row, size_t *skipped, char *why, size_t whycap,
                      ts_err *err) {
    mesh m;
    ts_err e = {0};
    int rc = mesh_read(&m, s->path, &e);
    if (rc == TS_EINTERNAL) return ts_fail(err, TS_EINTERNAL, "%s", e.msg);
    if (rc) { snprintf(why, whycap, "%s", e.msg); return TS_OK; }
    *skipped = m.skipped_faces;
    if (m.skipped_faces) fprintf(stderr, "trishift-import: %s: skipped %zu two-vertex faces\n", s->path, m.skipped_faces);
    mesh_weld(&m, P->weld);
    mesh_drop_degenerate(&m);
    if (m.oom) { mesh_free(&m); return ts_fail(err, TS_EINTERNAL, "%s: out of memory", s->path); }
    float lo[3], hi[3];
    mesh_bbox(&m, lo, hi);
    double ext = 0;
    for (int k = 0; k < 3; k++) if (hi[k] - lo[k] > ext) ext = hi[k] - lo[k];
    if (m.nf == 0) snprintf(why, whycap, "%s: no faces left after dropping degenerate ones", s->path);
    else if (!(ext > 0)) snprintf(why, whycap, "%s: all vertices at one point", s->path);
    if (why[0]) { mesh_free(&m); return TS_OK; }
    make_up_y(&m, s->up[0] ? s->up : P->up);
    make_front_z(&m, s->front[0] ? s->front : front);
    mesh_normalize(&m, 1.0);
    memset(row, 0, sizeof *row);
    snprintf(row->id, sizeof row->id, "%s", s->id);
    snprintf(row->domain, sizeof row->domain, "%s", s->domain);
    snprintf(row->split, sizeof row->split, "%s", s->split);
    snprintf(row->source, sizeof row->source, "%s", s->path);
    rc = meshset_put_mesh(part, row, &m, err);
    mesh_free(&m);
    return rc;
}

/* the loop's view of one run (set_loop callbacks) */
typedef struct {
    stage_ctx *S;
    const import_params *P;
    const shape_list *l;
    const char *front, *part;
    meshset_row *rows;
    size_t nrows;
    tsv_table *done;
    size_t faces, skipped_total, skipped_shapes;
} import_run;

static const char *im_id(void *ctx, size_t i) { return ((import_run *)ctx)->l->s[i].id; }
static const char *im_source(void *ctx, size_t i) { return ((import_run *)ctx)->l->s[i].path; }
static int im_earlier(void *ctx, size_t i) {
    import_run *I = ctx;
    if (!meshset_done_get(I->done, I->l->s[i].id, &I->rows[I->nrows])) return 0;
    I->faces += I->rows[I->nrows++].faces;
    return 1;
}
static int im_process(void *ctx, size_t i, char *why, size_t cap, ts_err *err) {
    import_run *I = ctx;
    const shape *sh = &I->l->s[i];
    meshset_row *row = &I->rows[I->nrows];
    size_t skipped = 0;
    int rc = import_one(sh, I->P, I->front, I->part, row, &skipped, why, cap, err);
    if (rc || why[0]) return rc;
    if (skipped) {
        char v[32];
        snprintf(v, sizeof v, "%zu", skipped);
        const char *cells[] = {sh->id, v};
        metrics_row(&I->S->metrics, cells, 2);
        I->skipped_total += skipped, I->skipped_shapes++;
    }
    if ((rc = meshset_done_append(I->part, row, err))) return rc;
    I->faces += row->faces;
    I->nrows++;
    return TS_OK;
}

static int run(stage_ctx *S, ts_err *err) {
    const char *in = stage_in(S, "meshes"), *out = stage_out(S, "meshes"), *splits = stage_in(S, "splits"), *orient = stage_in(S, "orientations");
    if (!fs_is_dir(in)) return ts_fail(err, TS_EINPUT, "input meshes: %s is not a folder", in);
    import_params P;
    bind_params(&P, S);
    shape_list l = {0};
    char layout[32];
    int rc = discover(in, P.layout, P.synset, P.domain, &l, layout, err);
    if (!rc && splits) rc = apply_splits(splits, &l, err);
    if (!rc && !l.n) rc = ts_fail(err, TS_EINPUT, "%s: no meshes found (layout %s%s%s)", in, layout, *P.synset ? ", synset " : "", P.synset);
    if (!rc && orient) rc = apply_orientations(orient, &l, err);
    if (rc) { free(l.s); return rc; }
    const char *front = front_of(P.front, layout);
    char part[PATH_MAX];
    int resumed = 0;
    if ((rc = stage_out_dir_begin(out, S->resume, part, sizeof part, &resumed, err))) { free(l.s); return rc; }
    tsv_table done = {0};
    rejects rej;
    if ((rc = rejects_begin(&rej, "trishift-import", part, resumed, P.max_rejects, err)) ||
        (resumed && (rc = meshset_done_load(part, &done, err)))) { free(l.s); rejects_free(&rej); return rc; }
    if (resumed) fprintf(stderr, "trishift-import: resuming: %zu of %zu shapes already done\n", done.nrows + rej.n, l.n);
    meshset_row *rows = ts_calloc(l.n, sizeof *rows, err);
    if (!rows) { free(l.s); tsv_free(&done); rejects_free(&rej); return TS_EINTERNAL; }
    const char *scols[] = {"id", "skipped_faces"};
    metrics_table(&S->metrics, "skipped_faces", scols, 2);
    import_run I = {S, &P, &l, front, part, rows, 0, &done, 0, 0, 0};
    set_loop L = {S, "import", "shape", l.n, &rej, &I, im_id, im_source, im_earlier, im_process, NULL, 0, 0};
    rc = set_loop_run(&L, err);
    size_t nrows = I.nrows, faces = I.faces, skipped_total = I.skipped_total, skipped_shapes = I.skipped_shapes;
    if (!rc) rc = meshset_write_index(part, rows, nrows, err);
    if (!rc) {
        meshset_done_remove(part);
        rc = stage_out_dir_commit(out, part, err);
    }
    if (!rc) {
        metrics_str(&S->metrics, "layout", layout);
        metrics_str(&S->metrics, "front", front);
        metrics_int(&S->metrics, "found", (long long)l.n);
        metrics_int(&S->metrics, "imported", (long long)nrows);
        metrics_int(&S->metrics, "rejected", (long long)rej.n);
        metrics_num(&S->metrics, "faces_mean", nrows ? (double)faces / (double)nrows : 0);
        metrics_int(&S->metrics, "faces_skipped", (long long)skipped_total);
        metrics_int(&S->metrics, "shapes_with_skipped_faces", (long long)skipped_shapes);
        printf("import: %zu shapes (%zu rejected) from %s (%s) into %s\n", nrows, rej.n, in, layout, out);
    }
    free(rows);
    free(l.s);
    tsv_free(&done);
    rejects_free(&rej);
    return rc;
}

STAGE_MAIN("trishift-import", run)
