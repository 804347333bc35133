/* stage.h — the stage contract (the stage contract, README) shared by every stage's main():
 *
 *   trishift-<stage> --in NAME=PATH ... --out NAME=PATH ... [--param KEY=VALUE ...]
 *                    [--params FILE.yaml] [--work DIR] [--resume] [--threads N]
 *                    [--metrics FILE.yaml] [--progress auto|bar|lines|none] [--ranks N]
 *                    [--shard head/N | I/N | merge/N] [--shard-head NAME=PATH] [--shard-part NAME=PATH ...]
 *
 * A sharded stage (schema `shards:`) splits one run into N shares: `--shard I/N`
 * does share I of the work (with `shards: head`, after a `--shard head/N` job
 * did what every share needs; its outputs are passed as --shard-head), and
 * `--shard merge/N` joins the N shares' outputs (--shard-part, in share order)
 * into the output the unsharded run writes, byte for byte.
 *
 * Parsing and --help come from the stage's embedded interface schema, so a
 * stage cannot accept what the runner would reject or the other way round.
 * Exit codes: 0 done, 2 bad input or usage, 3 internal error, 75 interrupted. */
#ifndef TS_STAGE_H
#define TS_STAGE_H

#include "core/err.h"
#include "core/metrics.h"
#include "core/progress.h"
#include "core/schema.h"
#include "core/waitpolicy.h"

typedef struct {
    const char *prog;     /* "trishift-synth" */
    stage_schema schema;
    char **in;            /* per schema input: path or NULL (a list input: its first path) */
    char ***in_list;      /* per schema input: every path given, NULL-terminated */
    size_t *in_count;
    char ***in_step;      /* per schema input: --in-step values ("KEY/STEP"), in the order given */
    size_t *in_nstep;
    char **out;           /* per schema output: path or NULL */
    char **param;         /* per schema param: canonical value */
    const char *work;     /* scratch folder or NULL */
    int resume;
    int threads;
    int ranks;            /* --ranks N: processes of a data-parallel stage (1: this one) */
    int shard_role;       /* SHARD_* */
    int shard_i, shard_n; /* --shard I/N (shard_n 0: not sharded) */
    char **shard_head;    /* per schema output: the head job's output, or NULL */
    char ***shard_parts;  /* per schema output: the N shares' outputs, NULL-terminated */
    size_t *shard_nparts;
    int argc;             /* the command line, to start the ranks with */
    char **argv;
    const char *metrics_path;
    prog_mode progress;
    ts_metrics metrics;
    int help_shown;
} stage_ctx;

enum { SHARD_NONE = 0, SHARD_HEAD, SHARD_PART, SHARD_MERGE };

/* Returns TS_OK to go on; with --help, prints it, sets help_shown, returns TS_OK. */
int stage_begin(stage_ctx *s, int argc, char **argv, const char *prog, const char *schema_text, ts_err *err);
/* Writes metrics on success, prints the error otherwise, frees; returns the exit code. */
int stage_finish(stage_ctx *s, int rc, ts_err *err);

const char *stage_in(const stage_ctx *s, const char *name);   /* NULL if not given */
/* Every path of a list input, in the order given (--in NAME=A --in NAME=B); returns how many. */
size_t stage_in_list(const stage_ctx *s, const char *name, char *const **paths);
/* What made the k-th path of input NAME (--in-step, which the runner gives a
 * stage whose schema says `input_steps: true`): its store key and step name;
 * 0 when not given (the stage run by hand). */
int stage_in_step(const stage_ctx *s, const char *name, size_t k, char key[65], char *step, size_t cap);
const char *stage_out(const stage_ctx *s, const char *name);
/* The head job's output NAME (--shard-head), or NULL. */
const char *stage_shard_head(const stage_ctx *s, const char *name);
/* The shares' outputs NAME (--shard-part), in share order; returns how many. */
size_t stage_shard_parts(const stage_ctx *s, const char *name, char *const **paths);
/* Share I of N takes the items k with k % N == I: 1 if item k is this run's
 * (always, unsharded). */
static inline int stage_shard_takes(const stage_ctx *s, size_t k) {
    return s->shard_role != SHARD_PART || (int)(k % (size_t)s->shard_n) == s->shard_i;
}
long long stage_int(const stage_ctx *s, const char *name);
double stage_float(const stage_ctx *s, const char *name);
int stage_bool(const stage_ctx *s, const char *name);
const char *stage_str(const stage_ctx *s, const char *name);
/* The integers of a comma-separated list ("1,2,4"; an int_list param) into
 * out[cap]; returns how many (parsing stops at the first non-number). */
int ts_parse_ints(const char *s, int *out, int cap);
/* The names of a comma-separated list ("armchair, armless_chair") into
 * out[cap][64], spaces around each trimmed; returns how many, or -1 when
 * there are more than cap. */
int ts_split_names(const char *s, char (*out)[64], int cap);
/* A classifier's class list: the names of `param` when it is not empty,
 * else every distinct domain_of(set, i) for i < n in order of first
 * appearance; returns how many, or -1 when there are more than cap. */
int ts_class_names(const char *param, const char *(*domain_of)(const void *set, size_t i), const void *set, size_t n, char (*out)[64], int cap);
static inline int stage_ints(const stage_ctx *s, const char *name, int *out, int cap) { return ts_parse_ints(stage_str(s, name), out, cap); }

/* Signals: SIGINT/SIGTERM set a flag that long loops poll; the stage then
 * checkpoints and returns TS_EINTR (exit 75). */
int stage_interrupted(void);

/* A folder output built in "<out>.partial" and published by rename, so it
 * appears complete or not at all. With resume, an existing partial folder is
 * kept (the stage skips what it already holds); otherwise it is wiped. */
int stage_out_dir_begin(const char *out, int resume, char *partial, size_t cap, int *resumed, ts_err *err);
int stage_out_dir_commit(const char *out, const char *partial, ts_err *err);

/* The schema text the build embeds into every stage executable. */
extern const char ts_stage_schema_text[];

/* main() of a stage: the contract around run(stage_ctx *, ts_err *). */
#define STAGE_MAIN(prog, run)                                                         \
    int main(int argc, char **argv) {                                                 \
        stage_ctx S;                                                                  \
        ts_err err = {0};                                                             \
        int rc = stage_begin(&S, argc, argv, prog, ts_stage_schema_text, &err);       \
        if (rc == TS_OK && !S.help_shown) ts_choose_wait_policy(prog, S.threads, argv); \
        if (rc == TS_OK && !S.help_shown) rc = run(&S, &err);                         \
        return stage_finish(&S, rc, &err);                                            \
    }

#endif
