#include "core/stage.h"

#include <errno.h>
#include <dirent.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/contract.h"
#include "core/fsutil.h"
#include "core/ytree.h"

static volatile sig_atomic_t g_interrupted = 0;

/* SIGINT/SIGTERM are blocked in every thread and taken by this one with
 * sigwait: a signal handler that interrupted a worker of oneDNN, OpenMP or
 * TBB mid-step (EINTR in a wait, a handler on a thread inside the allocator)
 * corrupted fit's heap in about half of the interrupts. Threads that a
 * library started before main (OpenBLAS's pool) keep their mask; for them a
 * handler that only sets the flag stays installed. */
static void on_signal(int sig) {
    (void)sig;
    g_interrupted = 1;
}

static void *signal_waiter(void *arg) {
    const sigset_t *set = arg;
    for (;;) {
        int sig = 0;
        if (sigwait(set, &sig) == 0) g_interrupted = 1;
    }
    return NULL;
}

static pthread_once_t g_waiter_once = PTHREAD_ONCE_INIT;
static sigset_t g_stop_signals;

static void start_signal_waiter(void) {
    ts_kill_point_term_check(stage_interrupted);
    sigemptyset(&g_stop_signals);
    sigaddset(&g_stop_signals, SIGINT);
    sigaddset(&g_stop_signals, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &g_stop_signals, NULL);
    pthread_t waiter;
    if (pthread_create(&waiter, NULL, signal_waiter, &g_stop_signals) == 0) pthread_detach(waiter);
}

int stage_interrupted(void) { return g_interrupted != 0; }

/* A stage replaces only what a stage made: an existing --out that holds
 * anything else (a user's folder, ".") is refused, and so are two outputs
 * on one path. Published outputs carry OUT_MARK. */
#define OUT_MARK ".trishift-output"
static int check_outputs(const stage_ctx *s, ts_err *err) {
    for (size_t i = 0; i < s->schema.nout; i++) {
        const char *o = s->out[i];
        for (size_t j = 0; j < i; j++)
            if (!strcmp(o, s->out[j]))
                return ts_fail(err, TS_EINPUT, "--out %s and --out %s name the same path %s", s->schema.outputs[j].name, s->schema.outputs[i].name, o);
        if (!fs_exists(o)) continue;
        char mark[8192];
        snprintf(mark, sizeof mark, "%s/" OUT_MARK, o);
        int empty = 0;
        if (fs_is_dir(o)) {
            DIR *d = opendir(o);
            struct dirent *e;
            empty = 1;
            while (d && (e = readdir(d)))
                if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) empty = 0;
            if (d) closedir(d);
        }
        if (!empty && !fs_exists(mark))
            return ts_fail(err, TS_EINPUT, "--out %s=%s: exists and is not an output of a trishift stage; refusing to replace it (remove it or choose another path)",
                           s->schema.outputs[i].name, o);
    }
    return TS_OK;
}

static void print_help(const stage_ctx *s) {
    const stage_schema *sc = &s->schema;
    printf("usage: %s --in NAME=PATH ... --out NAME=PATH ... [--param KEY=VALUE ...]\n", s->prog);
    printf("       [--params FILE.yaml] [--work DIR] [--resume] [--threads N]\n");
    printf("       [--metrics FILE.yaml] [--progress auto|bar|lines|none]%s%s\n\n", sc->ranks ? " [--ranks N]" : "",
           sc->shards == SCHEMA_SHARDS_HEAD ? "\n       [--shard head/N | I/N | merge/N] [--shard-head NAME=PATH] [--shard-part NAME=PATH ...]"
           : sc->shards ? "\n       [--shard I/N | merge/N] [--shard-part NAME=PATH ...]" : "");
    if (sc->summary) printf("%s\n\n", sc->summary);
    printf("schema version %d%s%s\n\n", sc->version, sc->resumable ? ", resumable (--resume continues a killed run)" : "",
           sc->shards ? ", shardable (--shard splits its work into N jobs and a merge)" : "");
    printf("inputs:\n");
    if (!sc->nin) printf("  (none)\n");
    for (size_t i = 0; i < sc->nin; i++)
        printf("  %-16s %-12s %s%s%s\n", sc->inputs[i].name, sc->inputs[i].kind, sc->inputs[i].list ? "(list: repeat --in) " : "",
               sc->inputs[i].optional ? "(optional) " : "", sc->inputs[i].doc ? sc->inputs[i].doc : "");
    printf("outputs:\n");
    for (size_t i = 0; i < sc->nout; i++)
        printf("  %-16s %-12s %s\n", sc->outputs[i].name, sc->outputs[i].kind, sc->outputs[i].doc ? sc->outputs[i].doc : "");
    printf("params:\n");
    for (size_t i = 0; i < sc->nparams; i++) {
        const param_spec *p = &sc->params[i];
        char range[128] = "";
        if (p->has_min && p->has_max) snprintf(range, sizeof range, " in [%.10g, %.10g]", p->min, p->max);
        else if (p->has_min) snprintf(range, sizeof range, " at least %.10g", p->min);
        else if (p->has_max) snprintf(range, sizeof range, " at most %.10g", p->max);
        printf("  %-16s %-10s default %s%s\n", p->name, param_type_name(p->type), !p->def ? "(required)" : !p->def[0] ? "(empty)" : p->def, range);
        if (p->nchoices) {
            char names[512];
            schema_names(names, sizeof names, (const char *const *)p->choices, p->nchoices);
            printf("  %-16s one of: %s\n", "", names);
        }
        if (p->doc) printf("  %-16s %s\n", "", p->doc);
    }
    printf("\nexit codes: 0 done, 2 bad input or usage, 3 internal error, 75 interrupted (resumable)\n");
}

static int find_port(const port_spec *ports, size_t n, const char *name) {
    for (size_t i = 0; i < n; i++)
        if (!strcmp(ports[i].name, name)) return (int)i;
    return -1;
}

static int set_param(stage_ctx *s, const char *name, const char *value, const char *where, ts_err *err) {
    const param_spec *p = schema_param(&s->schema, name);
    if (!p) {
        const char *names[256];
        size_t n = 0;
        for (size_t i = 0; i < s->schema.nparams && n < 256; i++) names[n++] = s->schema.params[i].name;
        char list[1024];
        schema_names(list, sizeof list, names, n);
        return ts_fail(err, TS_EINPUT, "%s: unknown param '%s' for stage %s (known: %s)", where, name, s->schema.stage, list);
    }
    char canon[4096], why[256];
    if (param_canon(p, value, canon, sizeof canon, why, sizeof why))
        return ts_fail(err, TS_EINPUT, "%s: param %s: %s", where, name, why);
    size_t idx = (size_t)(p - s->schema.params);
    free(s->param[idx]);
    s->param[idx] = ts_strdup(canon);
    return s->param[idx] ? TS_OK : ts_fail(err, TS_EINTERNAL, "out of memory");
}

static int load_params_file(stage_ctx *s, const char *path, ts_err *err) {
    ytdoc doc;
    int rc = yt_load_file(&doc, path, err);
    if (rc) return rc;
    const ytnode *r = doc.root;
    if (r && r->kind != YT_MAP) rc = ts_fail(err, TS_EINPUT, YT_POS_FMT ": a params file must be a mapping of name: value", YT_POS(r));
    for (size_t i = 0; !rc && r && i < r->n; i++) {
        const ytnode *k = r->keys[i], *v = r->items[i];
        char where[512], joined[4096] = "";
        snprintf(where, sizeof where, YT_POS_FMT, YT_POS(k));
        const char *text = v->kind == YT_SCALAR ? v->str : NULL;
        if (v->kind == YT_SEQ) {
            size_t used = 0;
            for (size_t j = 0; j < v->n && v->items[j]->kind == YT_SCALAR && used < sizeof joined; j++)
                used += (size_t)snprintf(joined + used, sizeof joined - used, "%s%s", j ? "," : "", v->items[j]->str);
            text = joined;
        }
        if (!text) rc = ts_fail(err, TS_EINPUT, "%s: param %s must be a value, not a %s", where, k->str, yt_kind_name(v->kind));
        else rc = set_param(s, k->str, text, where, err);
    }
    yt_free(&doc);
    return rc;
}

static int split_kv(const char *arg, const char *flag, char *key, size_t kcap, const char **val, ts_err *err) {
    const char *eq = strchr(arg, '=');
    if (!eq || eq == arg) return ts_fail(err, TS_EINPUT, "%s expects NAME=VALUE, got '%s'", flag, arg);
    size_t n = (size_t)(eq - arg);
    if (n >= kcap) return ts_fail(err, TS_EINPUT, "%s: name too long in '%s'", flag, arg);
    memcpy(key, arg, n);
    key[n] = 0;
    *val = eq + 1;
    return TS_OK;
}

/* path lists (a list input's --in, a merge's --shard-part): NULL-terminated, count beside */
static int path_list_add(char ***list, size_t *count, const char *path, ts_err *err) {
    char **grown = realloc(*list, (*count + 2) * sizeof *grown);
    if (!grown) return ts_fail(err, TS_EINTERNAL, "out of memory");
    *list = grown;
    grown[(*count)++] = ts_strdup(path);
    grown[*count] = NULL;
    return TS_OK;
}

static void path_lists_free(char ***lists, const size_t *counts, size_t n) {
    if (!lists || !counts) return;
    for (size_t i = 0; i < n; i++) {
        for (size_t k = 0; k < counts[i]; k++) free(lists[i][k]);
        free(lists[i]);
    }
}

/* A list input collects every --in of its name; any other input is given once. */
static int add_input(stage_ctx *s, size_t idx, const char *path, ts_err *err) {
    const port_spec *port = &s->schema.inputs[idx];
    if (s->in_count[idx] && !port->list)
        return ts_fail(err, TS_EINPUT, "--in %s given twice (it takes one %s; only list inputs repeat)", port->name, port->kind);
    int rc = path_list_add(&s->in_list[idx], &s->in_count[idx], path, err);
    if (!rc && !s->in[idx]) s->in[idx] = ts_strdup(path);
    return rc;
}

/* --shard head/N, I/N or merge/N */
static int parse_shard(stage_ctx *s, const char *v, ts_err *err) {
    if (!s->schema.shards) return ts_fail(err, TS_EINPUT, "--shard %s: stage %s cannot be sharded", v, s->schema.stage);
    const char *slash = strchr(v, '/');
    char *end;
    errno = 0;
    long n = slash ? strtol(slash + 1, &end, 10) : 0;
    if (!slash || *end || errno || n < 1 || n > 4096) return ts_fail(err, TS_EINPUT, "--shard %s: expected head/N, I/N or merge/N with N from 1 to 4096", v);
    s->shard_n = (int)n;
    if (!strncmp(v, "head/", 5)) {
        if (s->schema.shards != SCHEMA_SHARDS_HEAD) return ts_fail(err, TS_EINPUT, "--shard %s: stage %s has no head job (shards: items)", v, s->schema.stage);
        s->shard_role = SHARD_HEAD;
    } else if (!strncmp(v, "merge/", 6)) {
        s->shard_role = SHARD_MERGE;
    } else {
        long i = strtol(v, &end, 10);
        if (end != slash || i < 0 || i >= n) return ts_fail(err, TS_EINPUT, "--shard %s: the share I must be from 0 to N-1", v);
        s->shard_role = SHARD_PART, s->shard_i = (int)i;
    }
    return TS_OK;
}

static int add_shard_path(stage_ctx *s, const char *flag, const char *name, const char *path, ts_err *err) {
    int idx = find_port(s->schema.outputs, s->schema.nout, name);
    if (idx < 0) return ts_fail(err, TS_EINPUT, "%s %s=%s: stage %s has no output named '%s'", flag, name, path, s->schema.stage, name);
    if (!*path) return ts_fail(err, TS_EINPUT, "%s %s: empty path", flag, name);
    if (!strcmp(flag, "--shard-head")) {
        if (s->shard_head[idx]) return ts_fail(err, TS_EINPUT, "--shard-head %s given twice", name);
        s->shard_head[idx] = ts_strdup(path);
        return TS_OK;
    }
    return path_list_add(&s->shard_parts[idx], &s->shard_nparts[idx], path, err);
}

/* what each role needs: a share and the merge the head's outputs, the merge every share's */
static int check_shards(const stage_ctx *s, ts_err *err) {
    for (size_t i = 0; i < s->schema.nout; i++) {
        const char *o = s->schema.outputs[i].name;
        int role = s->shard_role;
        if (!role && (s->shard_head[i] || s->shard_nparts[i])) return ts_fail(err, TS_EINPUT, "--shard-head/--shard-part %s without --shard", o);
        int wants_head = s->schema.shards == SCHEMA_SHARDS_HEAD && (role == SHARD_PART || role == SHARD_MERGE);
        if (wants_head && !s->shard_head[i]) return ts_fail(err, TS_EINPUT, "--shard %s/%d needs the head job's output: --shard-head %s=PATH",
                                                            role == SHARD_MERGE ? "merge" : "I", s->shard_n, o);
        if (!wants_head && s->shard_head[i]) return ts_fail(err, TS_EINPUT, "--shard-head %s: only a share or the merge of a stage with a head job takes it", o);
        if (role == SHARD_MERGE && s->shard_nparts[i] != (size_t)s->shard_n)
            return ts_fail(err, TS_EINPUT, "--shard merge/%d needs %d --shard-part %s=PATH (one per share, in order), got %zu", s->shard_n, s->shard_n, o,
                           s->shard_nparts[i]);
        if (role != SHARD_MERGE && s->shard_nparts[i]) return ts_fail(err, TS_EINPUT, "--shard-part %s: only the merge (--shard merge/N) takes it", o);
    }
    return TS_OK;
}

/* one contract flag with its value (NULL for a bare flag) into the context */
static int take_flag(stage_ctx *s, contract_flag f, const char *a, const char *v, ts_err *err) {
    char key[256];
    const char *val;
    int rc;
    switch (f) {
    case CF_IN:
    case CF_OUT: {
        int is_in = f == CF_IN;
        if ((rc = split_kv(v, a, key, sizeof key, &val, err))) return rc;
        const port_spec *ports = is_in ? s->schema.inputs : s->schema.outputs;
        size_t n = is_in ? s->schema.nin : s->schema.nout;
        int idx = find_port(ports, n, key);
        if (idx < 0) {
            const char *names[64];
            size_t k = 0;
            for (size_t j = 0; j < n && k < 64; j++) names[k++] = ports[j].name;
            char list[512];
            schema_names(list, sizeof list, names, k);
            return ts_fail(err, TS_EINPUT, "%s %s: stage %s has no %s named '%s' (it has: %s)", a, v, s->schema.stage, is_in ? "input" : "output", key, list);
        }
        if (!*val) return ts_fail(err, TS_EINPUT, "%s %s: empty path", a, v);
        if (is_in) return add_input(s, (size_t)idx, val, err);
        free(s->out[idx]);
        s->out[idx] = ts_strdup(val);
        return TS_OK;
    }
    case CF_IN_STEP: {
        if ((rc = split_kv(v, a, key, sizeof key, &val, err))) return rc;
        int idx = find_port(s->schema.inputs, s->schema.nin, key);
        if (idx < 0) return ts_fail(err, TS_EINPUT, "%s %s: stage %s has no input named '%s'", a, v, s->schema.stage, key);
        if (strlen(val) < 66 || val[64] != '/') return ts_fail(err, TS_EINPUT, "%s %s: expected NAME=KEY/STEP with a 64-digit key", a, v);
        return path_list_add(&s->in_step[idx], &s->in_nstep[idx], val, err);
    }
    case CF_PARAM: {
        if ((rc = split_kv(v, a, key, sizeof key, &val, err))) return rc;
        char where[300];
        snprintf(where, sizeof where, "--param %s", v);
        return set_param(s, key, val, where, err);
    }
    case CF_PARAMS: return TS_OK; /* read first, above */
    case CF_WORK: s->work = v; return TS_OK;
    case CF_RESUME: s->resume = 1; return TS_OK;
    case CF_THREADS:
    case CF_RANKS: {
        char *end;
        errno = 0;
        long t = strtol(v, &end, 10);
        if (*end || errno || t < 1 || t > 1024) return ts_fail(err, TS_EINPUT, "%s: expected 1..1024, got '%s'", a, v);
        if (f == CF_THREADS) { s->threads = (int)t; return TS_OK; }
        if (t > 1 && !s->schema.ranks)
            return ts_fail(err, TS_EINPUT, "--ranks %ld: stage %s runs as one process (data-parallel stages: train, classify, pointnet)", t, s->schema.stage);
        s->ranks = (int)t;
        return TS_OK;
    }
    case CF_SHARD: return parse_shard(s, v, err);
    case CF_SHARD_HEAD:
    case CF_SHARD_PART:
        if ((rc = split_kv(v, a, key, sizeof key, &val, err))) return rc;
        return add_shard_path(s, a, key, val, err);
    case CF_METRICS: s->metrics_path = v; return TS_OK;
    case CF_PROGRESS:
        if (progress_parse_mode(v, &s->progress)) return ts_fail(err, TS_EINPUT, "--progress: expected auto, bar, lines or none, got '%s'", v);
        return TS_OK;
    case CF_HELP:
    case CF_COUNT: break;
    }
    return TS_OK;
}

int stage_begin(stage_ctx *s, int argc, char **argv, const char *prog, const char *schema_text, ts_err *err) {
    memset(s, 0, sizeof *s);
    s->prog = prog;
    s->threads = 1;
    s->ranks = 1;
    s->argc = argc;
    s->argv = argv;
    s->progress = PROG_AUTO;
    metrics_init(&s->metrics);
    ts_alloc_fault_init();
    int rc = schema_load_string(&s->schema, prog, schema_text, err);
    if (rc) return ts_wrap(err, "embedded schema"), TS_EINTERNAL;
    s->in = ts_calloc(s->schema.nin + 1, sizeof *s->in, err);
    s->in_list = ts_calloc(s->schema.nin + 1, sizeof *s->in_list, err);
    s->in_count = ts_calloc(s->schema.nin + 1, sizeof *s->in_count, err);
    s->in_step = ts_calloc(s->schema.nin + 1, sizeof *s->in_step, err);
    s->in_nstep = ts_calloc(s->schema.nin + 1, sizeof *s->in_nstep, err);
    if (!s->in_list || !s->in_count || !s->in_step || !s->in_nstep) return TS_EINTERNAL;
    s->out = ts_calloc(s->schema.nout + 1, sizeof *s->out, err);
    s->shard_head = ts_calloc(s->schema.nout + 1, sizeof *s->shard_head, err);
    s->shard_parts = ts_calloc(s->schema.nout + 1, sizeof *s->shard_parts, err);
    s->shard_nparts = ts_calloc(s->schema.nout + 1, sizeof *s->shard_nparts, err);
    if (!s->shard_head || !s->shard_parts || !s->shard_nparts) return TS_EINTERNAL;
    s->param = ts_calloc(s->schema.nparams + 1, sizeof *s->param, err);
    if (!s->in || !s->out || !s->param) return TS_EINTERNAL;
    for (size_t i = 0; i < s->schema.nparams; i++)
        if (s->schema.params[i].def) s->param[i] = ts_strdup(s->schema.params[i].def);

    /* --params files first, so --param on the command line overrides them. */
    for (int i = 1; i < argc; i++)
        if (!strcmp(argv[i], contract_name(CF_PARAMS))) {
            if (i + 1 >= argc) return ts_fail(err, TS_EINPUT, "--params needs a file");
            if ((rc = load_params_file(s, argv[++i], err))) return rc;
        }
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const contract_opt *o = contract_find(a);
        if (!o) return ts_fail(err, TS_EINPUT, "unknown argument '%s' (see %s --help)", a, prog);
        if (o->takes_value && i + 1 >= argc) return ts_fail(err, TS_EINPUT, "%s needs a value (see %s --help)", a, prog);
        const char *v = o->takes_value ? argv[++i] : NULL;
        if (o->flag == CF_HELP) {
            print_help(s);
            s->help_shown = 1;
            return TS_OK;
        }
        if ((rc = take_flag(s, o->flag, a, v, err))) return rc;
    }
    for (size_t i = 0; i < s->schema.nparams; i++)
        if (!s->param[i]) return ts_fail(err, TS_EINPUT, "param %s is required (--param %s=VALUE)", s->schema.params[i].name, s->schema.params[i].name);
    for (size_t i = 0; i < s->schema.nin; i++)
        if (!s->in[i] && !s->schema.inputs[i].optional)
            return ts_fail(err, TS_EINPUT, "input %s (%s) is required: --in %s=PATH", s->schema.inputs[i].name, s->schema.inputs[i].kind, s->schema.inputs[i].name);
    for (size_t i = 0; i < s->schema.nout; i++)
        if (!s->out[i]) return ts_fail(err, TS_EINPUT, "output %s is required: --out %s=PATH", s->schema.outputs[i].name, s->schema.outputs[i].name);
    if ((rc = check_shards(s, err))) return rc;
    if ((rc = check_outputs(s, err))) return rc;
    if (s->work && (rc = fs_mkdir_p(s->work, err))) return rc;

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sa.sa_flags = SA_RESTART;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    /* before any worker thread exists, so every later thread inherits the mask;
     * one waiter per process, however often a test calls stage_begin */
    pthread_once(&g_waiter_once, start_signal_waiter);
    /* a dead runner's pipe must not kill a stage before it checkpoints: a
     * progress write then fails with EPIPE and the stage goes on */
    signal(SIGPIPE, SIG_IGN);
    return TS_OK;
}

int stage_finish(stage_ctx *s, int rc, ts_err *err) {
    if (rc == TS_OK && !s->help_shown && s->metrics_path) rc = metrics_write(&s->metrics, s->metrics_path, err);
    if (rc != TS_OK) {
        if (rc == TS_EINTR && !err->msg[0]) snprintf(err->msg, sizeof err->msg, "interrupted; run again with --resume to continue");
        fprintf(stderr, "%s: %s: %s\n", s->prog, rc == TS_EINTR ? "interrupted" : "error", err->msg[0] ? err->msg : "failed");
    }
    if (s->in) for (size_t i = 0; i < s->schema.nin; i++) free(s->in[i]);
    path_lists_free(s->in_list, s->in_count, s->schema.nin);
    free(s->in_list);
    free(s->in_count);
    if (s->in_step) path_lists_free(s->in_step, s->in_nstep, s->schema.nin);
    free(s->in_step);
    free(s->in_nstep);
    if (s->out) for (size_t i = 0; i < s->schema.nout; i++) free(s->out[i]);
    if (s->shard_head) for (size_t i = 0; i < s->schema.nout; i++) free(s->shard_head[i]);
    path_lists_free(s->shard_parts, s->shard_nparts, s->schema.nout);
    free(s->shard_head);
    free(s->shard_parts);
    free(s->shard_nparts);
    if (s->param) for (size_t i = 0; i < s->schema.nparams; i++) free(s->param[i]);
    free(s->in);
    free(s->out);
    free(s->param);
    metrics_free(&s->metrics);
    schema_free(&s->schema);
    if (rc == TS_EFAIL) rc = TS_EINTERNAL;
    return rc;
}

const char *stage_in(const stage_ctx *s, const char *name) {
    int i = find_port(s->schema.inputs, s->schema.nin, name);
    return i < 0 ? NULL : s->in[i];
}

size_t stage_in_list(const stage_ctx *s, const char *name, char *const **paths) {
    int i = find_port(s->schema.inputs, s->schema.nin, name);
    static char *const none[] = {NULL};
    if (i < 0 || !s->in_count[i]) { *paths = none; return 0; }
    *paths = s->in_list[i];
    return s->in_count[i];
}

int stage_in_step(const stage_ctx *s, const char *name, size_t k, char key[65], char *step, size_t cap) {
    int i = find_port(s->schema.inputs, s->schema.nin, name);
    if (i < 0 || k >= s->in_nstep[i]) return 0;
    const char *v = s->in_step[i][k];
    snprintf(key, 65, "%.64s", v);
    snprintf(step, cap, "%s", v + 65);
    return 1;
}

const char *stage_out(const stage_ctx *s, const char *name) {
    int i = find_port(s->schema.outputs, s->schema.nout, name);
    return i < 0 ? NULL : s->out[i];
}

const char *stage_shard_head(const stage_ctx *s, const char *name) {
    int i = find_port(s->schema.outputs, s->schema.nout, name);
    return i < 0 ? NULL : s->shard_head[i];
}

size_t stage_shard_parts(const stage_ctx *s, const char *name, char *const **paths) {
    int i = find_port(s->schema.outputs, s->schema.nout, name);
    static char *const none[] = {NULL};
    if (i < 0 || !s->shard_nparts[i]) { *paths = none; return 0; }
    *paths = s->shard_parts[i];
    return s->shard_nparts[i];
}

static const char *pval(const stage_ctx *s, const char *name) {
    const param_spec *p = schema_param(&s->schema, name);
    if (!p) {
        fprintf(stderr, "%s: internal error: no param '%s' in the schema\n", s->prog, name);
        abort(); /* a programming error, caught by the first test that runs the stage */
    }
    return s->param[p - s->schema.params];
}

long long stage_int(const stage_ctx *s, const char *name) { return strtoll(pval(s, name), NULL, 10); }
double stage_float(const stage_ctx *s, const char *name) { return strtod(pval(s, name), NULL); }
int stage_bool(const stage_ctx *s, const char *name) { return !strcmp(pval(s, name), "true"); }
const char *stage_str(const stage_ctx *s, const char *name) { return pval(s, name); }

int ts_split_names(const char *s, char (*out)[64], int cap) {
    int n = 0;
    for (const char *p = s; *p;) {
        while (*p == ' ' || *p == ',') p++;
        if (!*p) break;
        const char *e = p;
        while (*e && *e != ',') e++;
        const char *end = e;
        while (end > p && end[-1] == ' ') end--;
        if (n == cap) return -1;
        snprintf(out[n++], 64, "%.*s", (int)(end - p), p);
        p = e;
    }
    return n;
}

int ts_class_names(const char *param, const char *(*domain_of)(const void *set, size_t i), const void *set, size_t n, char (*out)[64], int cap) {
    if (param[0]) return ts_split_names(param, out, cap);
    int k = 0;
    for (size_t i = 0; i < n; i++) {
        const char *d = domain_of(set, i);
        int seen = 0;
        for (int j = 0; j < k && !seen; j++) seen = !strcmp(out[j], d);
        if (seen) continue;
        if (k == cap) return -1;
        snprintf(out[k++], 64, "%s", d);
    }
    return k;
}

int ts_parse_ints(const char *s, int *out, int cap) {
    int n = 0;
    while (*s && n < cap) {
        char *end;
        long v = strtol(s, &end, 10);
        if (end == s) break;
        out[n++] = (int)v;
        s = *end == ',' ? end + 1 : end;
    }
    return n;
}

int stage_out_dir_begin(const char *out, int resume, char *partial, size_t cap, int *resumed, ts_err *err) {
    if (snprintf(partial, cap, "%s.partial", out) >= (int)cap) return ts_fail(err, TS_EINPUT, "%s: path too long", out);
    *resumed = 0;
    int rc;
    if (resume && fs_is_dir(partial)) {
        /* temp files of atomic writes cut short by a kill are not results */
        fs_list l;
        if ((rc = fs_walk(partial, &l, err))) return rc;
        for (size_t i = 0; i < l.n; i++)
            if (strstr(l.paths[i], ".tmp.")) {
                char p[8192];
                snprintf(p, sizeof p, "%s/%s", partial, l.paths[i]);
                remove(p);
            }
        fs_list_free(&l);
        *resumed = 1;
        return TS_OK;
    }
    if ((rc = fs_rm_rf(partial, err))) return rc;
    return fs_mkdir_p(partial, err);
}

int stage_out_dir_commit(const char *out, const char *partial, ts_err *err) {
    int rc;
    char mark[8192];
    snprintf(mark, sizeof mark, "%s/" OUT_MARK, partial);
    if ((rc = fs_write_atomic(mark, "", 0, err))) return rc;
    if (fs_exists(out) && (rc = fs_rm_rf(out, err))) return rc;
    return fs_rename_durable(partial, out, err);
}
