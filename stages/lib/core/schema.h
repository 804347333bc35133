/* schema.h — a stage's interface schema (schemas/stages/<stage>.yaml):
 * inputs and outputs with artifact kinds, typed params with defaults and
 * ranges, whether the stage can resume, and the schema version.
 *
 * The runner reads these files to check pipelines; each stage binary embeds
 * its own to parse its command line and print --help, so both sides agree
 * on what a value means and on its canonical spelling (which feeds the
 * cache key). */
#ifndef TS_SCHEMA_H
#define TS_SCHEMA_H

#include <stddef.h>

#include "core/err.h"
#include "core/ytree.h"

typedef enum { PT_INT, PT_FLOAT, PT_BOOL, PT_STRING, PT_INT_LIST, PT_FLOAT_LIST } param_type;

typedef struct {
    char *name;
    param_type type;
    char *def;          /* canonical default; NULL: the param is required */
    int has_min, has_max;
    double min, max;    /* for lists: bounds of every element */
    char **choices;     /* strings only; NULL: any */
    size_t nchoices;
    char *doc;
} param_spec;

typedef struct {
    char *name;
    char *kind;         /* artifact kind: meshset, samples, planes, folder, ... */
    char *doc;
    int optional;
    int list;           /* an input that takes several artifacts (`list: true`) */
} port_spec;

typedef struct {
    char *stage;
    int version;
    char *summary;
    int resumable;
    port_spec *inputs;
    size_t nin;
    port_spec *outputs;
    size_t nout;
    param_spec *params;
    size_t nparams;
    /* resource hints for cluster executors (`resources:`): 0 / NULL when not given */
    int res_cpus, res_gpus;
    char *res_mem, *res_time;
    int ranks;          /* `ranks: true`: the stage can run as several MPI processes (--ranks N) */
    int thread_dependent; /* `thread_dependent: true`: the output's bytes depend on --threads and --ranks */
    int input_steps;    /* `input_steps: true`: the stage is told what made each input (--in-step), which then is part of its key */
    int shards;         /* `shards:` how the stage splits its work (--shard ROLE/N): SCHEMA_SHARDS_* */
} stage_schema;

/* `shards: items`: every share is independent and a merge joins them;
 * `shards: head`: a head job first does what all shares need (fit's stage A),
 * then the shares, then the merge. */
enum { SCHEMA_SHARDS_NONE = 0, SCHEMA_SHARDS_ITEMS, SCHEMA_SHARDS_HEAD };

int schema_load_file(stage_schema *s, const char *path, ts_err *err);
int schema_load_string(stage_schema *s, const char *name, const char *text, ts_err *err);
void schema_free(stage_schema *s);

const param_spec *schema_param(const stage_schema *s, const char *name);
const port_spec *schema_input(const stage_schema *s, const char *name);
const port_spec *schema_output(const stage_schema *s, const char *name);
const char *param_type_name(param_type t);

/* Checks value against spec and writes its canonical spelling to out.
 * On failure returns TS_EINPUT with `why` holding a phrase such as
 * "expected an integer, got 'abc'" (the caller adds where). */
int param_canon(const param_spec *spec, const char *value, char *out, size_t cap, char *why, size_t whycap);

/* List of allowed names, comma separated, for "expected one of: ..." messages. */
void schema_names(char *out, size_t cap, const char *const *names, size_t n);

#endif
