/* shardmerge.h — the merge of a set stage run in shares (`shards: items`):
 * the shares' outputs joined into the output the unsharded run writes.
 *
 * A set stage's output is a folder of per-item files (meshes/<id>.ply,
 * <id>.vdb) and tables with one row per item keyed by id in the first
 * column (index.tsv, report.tsv, rejects.tsv). Share I holds the items at
 * input positions k = I mod N. The merge links every item file into place
 * (two shares writing one file is an error) and writes each table with its
 * rows in input order, so the tables equal the unsharded run's whatever
 * the shares' order; a row whose id is not in the input is an error. */
#ifndef TS_SHARDMERGE_H
#define TS_SHARDMERGE_H

#include <stddef.h>

#include "core/err.h"
#include "core/stage.h"

typedef struct {
    size_t kept;      /* rows of index.tsv */
    size_t rejected;  /* rows of rejects.tsv */
} shard_merge_counts;

/* Merges the shares of output `name` (--shard-part name=...) into its
 * --out path, published atomically; `order` lists the input's ids. Fails
 * like the unsharded run when no item was kept. */
int shard_merge_set(const stage_ctx *S, const char *name, const char *const *order, size_t n, shard_merge_counts *counts, ts_err *err);

/* The merge as a stage's whole run: shard_merge_set, then the metrics
 * (shapes, rejected, shares) and the summary line. */
int shard_merge_run(stage_ctx *S, const char *name, const char *const *order, size_t n, ts_err *err);

#endif
