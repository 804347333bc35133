/* pipeline.h — a pipeline file resolved into a checked graph of steps with
 * their cache keys (the runner, README). Nothing runs here: `check` stops after
 * pipeline_load, `run` and `status` go on from the resolved graph. */
#ifndef TS_PIPELINE_H
#define TS_PIPELINE_H

#include <limits.h>
#include <stddef.h>

#include "core/err.h"
#include "core/schema.h"
#include "core/ytree.h"
#include "registry.h"

typedef struct {
    char *name, *path, *kind;
    int by_stat;
    char digest[65];
} source_def;

typedef struct {
    char *name;          /* the stage's input name */
    char *ref;           /* "step.output" or "sources.name" as written */
    int step;            /* producing step index, or -1 for a source */
    char *output;        /* producing output name */
    int source;          /* source index, or -1 */
    int index;           /* position in a list input, or -1 for a single one */
    char *slot;          /* the name the key and provenance use: "samples[1]" in a list, else name */
    int shard;           /* INPUT_PLAIN, or a sharded step's own: its head's output, a share's output */
} input_ref;

enum { INPUT_PLAIN = 0, INPUT_SHARD_HEAD, INPUT_SHARD_PART };

/* A step with `shards: N` becomes N share steps STEP#0..STEP#N-1 (with
 * `shards: head` stages, after a head step STEP#head) and the merge, which
 * keeps the name STEP and the unsharded key: its output equals the
 * unsharded run's, so sharding on or off shares the cache. */
enum { STEP_WHOLE = 0, STEP_SHARD_HEAD, STEP_SHARD_PART, STEP_SHARD_MERGE };

typedef struct {
    char *name, *stage;
    const stage_schema *schema;
    const char *exe, *exe_sha;
    char **params;       /* canonical value per schema param, defaults applied */
    input_ref *inputs;
    size_t nin;
    char key[65];
    int line, col;
    const ytnode *def;   /* the step's definition (shared by a matrix's instances) */
    char *base;          /* a matrix instance's step name before '@'; NULL otherwise */
    char **mkeys, **mvals; /* the instance's matrix values: ${matrix.KEY} (the first nm), then ${matrix.KEY.FIELD} */
    size_t nm, nmv;
    /* resources for a cluster executor: the step's `resources:`, else the stage schema's hints */
    int cpus, gpus;      /* 0: not given (the runner's --threads, no GPU) */
    int ranks;           /* data-parallel processes (--ranks), 1 by default */
    char *mem, *time;    /* Slurm's spelling ("16G", "2:00:00"), or NULL */
    int shard_role;      /* STEP_* */
    int shard_i, shard_n;
    int merge;           /* a head's or share's merge step (its index), -1 otherwise */
} step_def;

typedef struct {
    char file[PATH_MAX];
    char sha256[65];
    char *name;
    ytdoc doc;
    char **var_names, **var_values;
    size_t nvars;
    source_def *sources;
    size_t nsources;
    step_def *steps;
    size_t nsteps;
    size_t *order;       /* topological order of step indices */
    const step_def *scope; /* while loading: the step whose ${matrix.KEY} substitution sees */
} pipeline;

/* sets: "step.param=value" overrides (or "var=value"). */
int pipeline_load(pipeline *p, registry *reg, const char *file, char **sets, size_t nsets, ts_err *err);
void pipeline_free(pipeline *p);
int pipeline_step(const pipeline *p, const char *name);  /* index or -1 */
/* The step named so, or every instance of the matrix step so named; writes
 * up to cap indices and returns how many there are. */
size_t pipeline_match(const pipeline *p, const char *name, size_t *idx, size_t cap);
/* The canonical text the key is the sha256 of, for display and diffs. */
void pipeline_print(const pipeline *p, const registry *reg);

/* A share's, head's or merge's --shard value ("I/N", "head/N", "merge/N"),
 * as its key and its command line both write it. */
int step_shard_value(const step_def *st, char *out, size_t cap);

/* What an input is, as the cache key, the provenance record and the
 * staleness check all name it: "source:DIGEST" for a source, "KEY/OUTPUT"
 * for a step's output. Returns the length snprintf would write. */
int pipeline_input_key(const pipeline *p, const input_ref *r, char *out, size_t cap);

#endif
