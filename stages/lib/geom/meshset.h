/* meshset.h — the meshset artifact (schemas/artifacts/meshset.yaml):
 * a folder with index.tsv and meshes/<id>.ply (binary little-endian).
 *
 * index.tsv columns: id, domain, file, vertices, faces, source, split,
 * counterpart (the first six as docs/conventions.md §2 fixes them; split and counterpart
 * follow, "-" where not applicable). */
#ifndef TS_MESHSET_H
#define TS_MESHSET_H

#include <stddef.h>

#include "core/err.h"
#include "core/stage.h"
#include "core/tsv.h"
#include "geom/mesh.h"

#define MESHSET_HEADER "id\tdomain\tfile\tvertices\tfaces\tsource\tsplit\tcounterpart"

typedef struct {
    char id[128], domain[64], file[256], source[512], split[32], counterpart[160];
    size_t vertices, faces;
} meshset_row;

/* Formats a row as one index.tsv line without the newline. */
void meshset_format_row(const meshset_row *r, char *out, size_t cap);
/* Writes dir/meshes/<id>.ply and fills r->file, r->vertices, r->faces. */
int meshset_put_mesh(const char *dir, meshset_row *r, const mesh *m, ts_err *err);
int meshset_write_index(const char *dir, const meshset_row *rows, size_t n, ts_err *err);

/* A row from the cells of an index.tsv-shaped line (MESHSET_HEADER order). */
void meshset_row_parse(char **cells, meshset_row *r);

/* Resumable set stages record every finished item as an index row in
 * <partial>/.done.tsv; rejects go to core/rejects.h. */
int meshset_done_append(const char *dir, const meshset_row *r, ts_err *err);
int meshset_done_load(const char *dir, tsv_table *t, ts_err *err);
int meshset_done_get(const tsv_table *t, const char *id, meshset_row *r); /* 1 if found */
void meshset_done_remove(const char *dir);

typedef struct {
    char dir[4096];
    tsv_table t;
    int c_id, c_domain, c_file, c_split, c_counterpart;
} meshset;

int meshset_open(meshset *s, const char *dir, ts_err *err);
void meshset_close(meshset *s);
size_t meshset_count(const meshset *s);
const char *meshset_id(const meshset *s, size_t i);
/* --shard merge/N of a stage whose items are the set's shapes: the shares'
 * output `name` merged with its rows in the set's order (shard_merge_run) */
int meshset_shard_merge(stage_ctx *S, const char *name, const meshset *s, ts_err *err);
/* set_loop's id and source callbacks for a loop over a meshset's rows: ctx
 * points at a struct whose first member is the `const meshset *`. */
const char *meshset_loop_id(void *ctx, size_t i);
const char *meshset_loop_file(void *ctx, size_t i);
const char *meshset_domain(const meshset *s, size_t i);
const char *meshset_split(const meshset *s, size_t i);   /* "-" if the set has no split column */
int meshset_load(const meshset *s, size_t i, mesh *m, ts_err *err);
/* Ids must be safe file names: letters, digits, '-', '_', '.', not leading '.'. */
int meshset_valid_id(const char *id);

#endif
