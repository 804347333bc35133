#include "run.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/contract.h"
#include "core/fsutil.h"
#include "core/progress.h"
#include "attempt.h"
#include "executor.h"

typedef enum { S_PENDING, S_WAITING, S_RUNNING, S_DONE, S_FAILED, S_SKIPPED } step_state;

typedef struct {
    step_state state;
    double estimate_s;     /* the step's last run time in this pipeline, or -1 */
    double started;        /* when it started here (ts_now), 0 if it did not */
    int merge_checked, merge_stored; /* a merge step: its stored entry verified, and found good */
    int lock_fd;
    long long prov_id;
    int resumed;
    int threads;           /* the --threads it was given: its share of the run's budget */
    char reason[512];
    char last_progress[256];
    double last_print;
    int waiting_said;
} step_run;

typedef struct {
    pipeline *pl;
    registry *reg;
    store *st;
    prov *pv;
    const run_opts *o;
    step_run *sr;
    int tty;
    long long run;
    int ran, cached, resumed, failed, interrupted; /* interrupted: exit 75 or a signal, resumable; not a failure */
    double t0;
} scheduler;

static void say(scheduler *S, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static void fmt_dur(char *out, size_t cap, double s) {
    long t = s > 0 ? lround(s) : 0; /* whole seconds first, so 119.6 s reads 2m00s, not 1m60s */
    if (t < 90) snprintf(out, cap, "%lds", t);
    else if (t < 5400) snprintf(out, cap, "%ldm%02lds", t / 60, t % 60);
    else snprintf(out, cap, "%ldh%02ldm", t / 3600, t / 60 % 60);
}

/* The threads a step gets. On this machine --threads is the budget of every
 * step running at once: its own resources: {cpus} (at most the budget), else
 * an even share of the budget over -j. The share depends on the command line
 * only, never on what else happens to run, so a thread-dependent stage gives
 * the same bytes in every run of the same command. A cluster job gets its own
 * allocation: cpus where given, else --threads. */
static int step_threads(const scheduler *S, const executor *ex, const step_def *st) {
    int budget = S->o->threads > 0 ? S->o->threads : 1;
    if (strcmp(ex->name, "local")) return st->cpus > 0 ? st->cpus : budget;
    if (st->cpus > 0) return st->cpus < budget ? st->cpus : budget;
    int share = budget / (S->o->jobs > 0 ? S->o->jobs : 1);
    return share > 0 ? share : 1;
}

/* threads the running steps hold (each rank of a step its own) */
static int threads_in_use(const scheduler *S) {
    int used = 0;
    for (size_t i = 0; i < S->pl->nsteps; i++)
        if (S->sr[i].state == S_RUNNING) used += S->sr[i].threads * S->pl->steps[i].ranks;
    return used;
}

/* " (1 of 2 threads)" when a step gets less than the budget, so a user sees the split */
static const char *threads_note(const scheduler *S, const executor *ex, int threads) {
    static char note[48];
    note[0] = 0;
    if (!strcmp(ex->name, "local") && threads < S->o->threads) snprintf(note, sizeof note, " (%d of %d threads)", threads, S->o->threads);
    return note;
}

/* each step's last run time (ran or resumed) in this pipeline, for the run's ETA */
static void load_estimates(scheduler *S) {
    sqlite3_stmt *q;
    const char *sql = "SELECT s.wall_s FROM steps s JOIN runs r ON r.id = s.run_id WHERE r.pipeline_name = ? AND s.name = ? "
                      "AND s.status IN ('ran','resumed') AND s.wall_s IS NOT NULL ORDER BY s.id DESC LIMIT 1";
    int ok = sqlite3_prepare_v2(S->pv->db, sql, -1, &q, NULL) == SQLITE_OK;
    for (size_t i = 0; i < S->pl->nsteps; i++) {
        S->sr[i].estimate_s = -1;
        if (!ok) continue;
        sqlite3_reset(q);
        sqlite3_bind_text(q, 1, S->pl->name, -1, SQLITE_TRANSIENT);
        sqlite3_bind_text(q, 2, S->pl->steps[i].name, -1, SQLITE_TRANSIENT);
        if (sqlite3_step(q) == SQLITE_ROW) S->sr[i].estimate_s = sqlite3_column_double(q, 0);
    }
    if (ok) sqlite3_finalize(q);
}

/* "run: 5/12 steps, 1m20s elapsed, about 3m of step time left (earlier runs)" */
static void say_progress(scheduler *S) {
    size_t n = 0, done = 0, unknown = 0;
    double left = 0, now = ts_now();
    for (size_t i = 0; i < S->pl->nsteps; i++) {
        step_run *r = &S->sr[i];
        if (r->state == S_SKIPPED) continue;
        n++;
        if (r->state == S_DONE || r->state == S_FAILED) { done++; continue; }
        if (r->estimate_s < 0) { unknown++; continue; }
        double spent = r->state == S_RUNNING && r->started > 0 ? now - r->started : 0;
        left += r->estimate_s > spent ? r->estimate_s - spent : 0;
    }
    char el[32], lf[32], eta[160] = "";
    fmt_dur(el, sizeof el, now - S->t0);
    fmt_dur(lf, sizeof lf, left);
    if (done < n && !unknown) snprintf(eta, sizeof eta, ", about %s of step time left (from earlier runs)", lf);
    else if (done < n) snprintf(eta, sizeof eta, ", %zu step%s never ran before (no ETA)", unknown, unknown == 1 ? "" : "s");
    say(S, "run: %zu/%zu steps done, %s elapsed%s", done, n, el, eta);
}

static volatile sig_atomic_t g_stop = 0;
static void on_stop(int sig) { (void)sig; g_stop = 1; }

/* --force NAME names a step or every instance of a matrix step. */
static int is_forced(const run_opts *o, const pipeline *pl, const step_def *st) {
    if (st->merge >= 0) return is_forced(o, pl, &pl->steps[st->merge]); /* a head or share goes with its merge */
    for (size_t i = 0; i < o->nforce; i++)
        if (!strcmp(o->force[i], st->name) || (st->base && !strcmp(o->force[i], st->base))) return 1;
    return 0;
}

/* Marks the steps --only needs: the step and its ancestors. */
static void mark_needed(const pipeline *pl, size_t i, int *need) {
    if (need[i]) return;
    need[i] = 1;
    for (size_t k = 0; k < pl->steps[i].nin; k++)
        if (pl->steps[i].inputs[k].step >= 0) mark_needed(pl, (size_t)pl->steps[i].inputs[k].step, need);
}

static void say(scheduler *S, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void say(scheduler *S, const char *fmt, ...) {
    if (S->tty) fputs("\r\033[K", stderr);
    va_list ap;
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static void on_line(void *ctx, int id, const char *line) {
    scheduler *S = ctx;
    step_run *r = &S->sr[id];
    const step_def *st = &S->pl->steps[id];
    if (!strncmp(line, "progress ", 9)) {
        /* keep "shape=12/200 eta_s=41" and the rest, drop the stage= field */
        const char *p = strstr(line, "stage=");
        p = p ? strchr(p, ' ') : line + 8;
        snprintf(r->last_progress, sizeof r->last_progress, "%s", p ? p + 1 : "");
        double now = ts_now();
        if (S->tty) {
            fprintf(stderr, "\r\033[K[%s] %s", st->name, r->last_progress);
        } else if (now - r->last_print > 2.0) {
            fprintf(stderr, "[%s] %s\n", st->name, r->last_progress);
            r->last_print = now;
        }
        return;
    }
    /* a stage names its output where it writes it; the user finds it where it is published */
    char work[PATH_MAX], out[PATH_MAX + 8], dir[PATH_MAX];
    store_work(S->st, st->key, work, sizeof work);
    snprintf(out, sizeof out, "%s/out", work);
    const char *at = strstr(line, out);
    if (at) {
        store_path(S->st, st->key, dir, sizeof dir);
        say(S, "[%s] %.*s%s%s", st->name, (int)(at - line), line, dir, at + strlen(out));
        return;
    }
    say(S, "[%s] %s", st->name, line);
}

static void input_path(const scheduler *S, const input_ref *r, char *out, size_t cap) {
    if (r->source >= 0) snprintf(out, cap, "%s", S->pl->sources[r->source].path);
    else snprintf(out, cap, "%s/store/%s/%s", S->st->root, S->pl->steps[r->step].key, r->output);
}

/* Shares made ready in one pass, started together as one job array. */
typedef struct {
    job_spec *jobs;
    int n, cap;
} job_batch;

static void array_name(const scheduler *S, const step_def *st, char *out, size_t cap) {
    snprintf(out, cap, "ts-%s-x%d", S->pl->steps[st->merge].key, st->shard_n);
}

static void batch_free(job_batch *b) {
    for (int k = 0; k < b->n; k++) {
        for (size_t a = 0; b->jobs[k].argv[a]; a++) free(b->jobs[k].argv[a]);
        free((void *)b->jobs[k].argv);
        free((void *)b->jobs[k].log_path);
        free((void *)b->jobs[k].array_name);
    }
    free(b->jobs);
    memset(b, 0, sizeof *b);
}

/* Starts the batch's shares, one job array per sharded step. */
static int batch_start(scheduler *S, executor *ex, job_batch *b, ts_err *err) {
    int rc = TS_OK;
    for (int k = 0; k < b->n && !rc;) {
        int e = k;
        while (e < b->n && !strcmp(b->jobs[e].array_name, b->jobs[k].array_name)) e++;
        rc = ex->start_array(ex, b->jobs + k, e - k, err);
        for (int q = k; q < e && !rc; q++) {
            int id = b->jobs[q].id;
            prov_step_job(S->pv, S->sr[id].prov_id, ex->name, ex->job_id ? ex->job_id(ex, id) : NULL);
            say(S, "[%s] %s %.12s (%s; job array %s)", S->pl->steps[id].name, S->sr[id].resumed ? "resuming" : "running ", S->pl->steps[id].key,
                S->sr[id].reason, b->jobs[q].array_name);
        }
        k = e;
    }
    batch_free(b);
    return rc;
}

/* The stage's command line, every flag through the contract's builder:
 * exe --in ... [--shard ...] --out ... --param ... --work --metrics
 * --progress lines --threads [--resume] [--ranks]. */
static void stage_argv(scheduler *S, const step_def *st, const step_run *r, const char *out, const char *scratch, strvec *argv) {
    strvec_push(argv, st->exe);
    for (size_t k = 0; k < st->nin; k++) {
        char p[PATH_MAX];
        input_path(S, &st->inputs[k], p, sizeof p);
        int kind = st->inputs[k].shard;
        contract_push_kv(argv, kind == INPUT_SHARD_HEAD ? CF_SHARD_HEAD : kind == INPUT_SHARD_PART ? CF_SHARD_PART : CF_IN, st->inputs[k].name, p);
        if (st->schema->input_steps && kind == INPUT_PLAIN) { /* one per --in, so the k-th names the k-th path */
            const input_ref *r = &st->inputs[k];
            char made[512];
            if (r->step >= 0) snprintf(made, sizeof made, "%s/%s", S->pl->steps[r->step].key, S->pl->steps[r->step].name);
            else snprintf(made, sizeof made, "%s/sources.%s", S->pl->sources[r->source].digest, S->pl->sources[r->source].name);
            contract_push_kv(argv, CF_IN_STEP, r->name, made);
        }
    }
    if (st->shard_role != STEP_WHOLE) {
        char sh[64];
        step_shard_value(st, sh, sizeof sh);
        contract_push(argv, CF_SHARD, sh);
    }
    for (size_t k = 0; k < st->schema->nout; k++) {
        char p[PATH_MAX + 128];
        snprintf(p, sizeof p, "%s/%s", out, st->schema->outputs[k].name);
        contract_push_kv(argv, CF_OUT, st->schema->outputs[k].name, p);
    }
    for (size_t k = 0; k < st->schema->nparams; k++) contract_push_kv(argv, CF_PARAM, st->schema->params[k].name, st->params[k]);
    char metrics[PATH_MAX + 32];
    snprintf(metrics, sizeof metrics, "%s/metrics.yaml", out);
    contract_push(argv, CF_WORK, scratch);
    contract_push(argv, CF_METRICS, metrics);
    contract_push(argv, CF_PROGRESS, "lines");
    contract_push_int(argv, CF_THREADS, r->threads);
    if (r->resumed) contract_push_flag(argv, CF_RESUME);
    if (st->ranks > 1) contract_push_int(argv, CF_RANKS, st->ranks);
}

static void release_lock(step_run *r) {
    if (r->lock_fd >= 0) close(r->lock_fd);
    r->lock_fd = -1;
}

/* A head or share whose merged output is stored has nothing left to do; the
 * merge's entry is verified once for all its shares. */
static int merge_already_stored(scheduler *S, const step_def *st) {
    if (st->merge < 0 || is_forced(S->o, S->pl, st)) return 0;
    step_run *mr = &S->sr[st->merge];
    if (!mr->merge_checked) {
        char mdir[PATH_MAX], why[512];
        store_path(S->st, S->pl->steps[st->merge].key, mdir, sizeof mdir);
        mr->merge_checked = 1;
        mr->merge_stored = fs_is_dir(mdir) && store_verify(mdir, why, sizeof why) == TS_OK;
    }
    return mr->merge_stored;
}

/* The key's lock: 1 taken (held in r->lock_fd), 0 another runner holds it, -1 an error. */
static int lock_step(scheduler *S, size_t i, ts_err *err) {
    const step_def *st = &S->pl->steps[i];
    step_run *r = &S->sr[i];
    int fd = store_lock(S->st, st->key, err);
    if (fd == -2) return -1;
    if (fd == -1) {
        if (!r->waiting_said) say(S, "[%s] waiting: another runner is building key %.12s", st->name, st->key);
        r->waiting_said = 1;
        r->state = S_WAITING;
        return 0;
    }
    r->lock_fd = fd;
    return 1;
}

/* The verified stored entry serves the step: recorded as cached. 1, or -1 when the record fails. */
static int use_cached(scheduler *S, size_t i, const char *dir, ts_err *err) {
    const step_def *st = &S->pl->steps[i];
    step_run *r = &S->sr[i];
    r->prov_id = prov_step_begin(S->pv, S->run, S->pl, st, "cached", S->st->root, err);
    release_lock(r);
    if (r->prov_id < 0) return -1; /* the record failed: the run fails with its message */
    step_outcome o = {.status = "cached", .exit_code = -1, .store_path = dir};
    prov_step_end(S->pv, r->prov_id, &o);
    r->state = S_DONE;
    S->cached++;
    say(S, "[%s] cached   %.12s", st->name, st->key);
    return 1;
}

/* An earlier runner's job of this key still running (or finished
 * unpublished) is waited for instead of starting another: 1 adopted, 0 none, -1 an error. */
static int adopt_earlier_job(scheduler *S, executor *ex, size_t i, const char *work, ts_err *err) {
    const step_def *st = &S->pl->steps[i];
    step_run *r = &S->sr[i];
    if (!ex->adopt || !fs_is_dir(work)) return 0;
    char log[PATH_MAX + 16], arr[160], adopted[32];
    snprintf(log, sizeof log, "%s/log.txt", work);
    job_spec probe = {.log_path = log, .inherit_fd = -1, .id = (int)i, .name = st->name, .key = st->key};
    if (st->shard_role == STEP_SHARD_PART && ex->start_array) {
        array_name(S, st, arr, sizeof arr);
        probe.array_name = arr, probe.array_index = st->shard_i;
    }
    if (!ex->adopt(ex, &probe, adopted, sizeof adopted)) return 0;
    snprintf(r->reason, sizeof r->reason, "adopted %s job %s an earlier runner left", ex->name, adopted);
    r->resumed = 0;
    r->prov_id = prov_step_begin(S->pv, S->run, S->pl, st, "running", S->st->root, err);
    if (r->prov_id < 0) { release_lock(r); return -1; }
    prov_step_job(S->pv, r->prov_id, ex->name, adopted);
    say(S, "[%s] adopted  %.12s (%s)", st->name, st->key, r->reason);
    r->state = S_RUNNING;
    return 1;
}

/* Why the step runs (r->reason): forced, a stored entry that failed
 * verification (removed here), or what changed since its last record. */
static void why_it_runs(scheduler *S, const step_def *st, step_run *r, int forced, int exists, const char *dir, const char *why) {
    if (forced) snprintf(r->reason, sizeof r->reason, "forced (--force %s)", st->name);
    else if (exists) {
        snprintf(r->reason, sizeof r->reason, "rebuilding: stored output failed verification: %.400s", why);
        say(S, "[%s] %s", st->name, r->reason);
        ts_err e2 = {0};
        fs_rm_rf(dir, &e2);
    } else explain_stale(S->pv, S->pl, st, r->reason, sizeof r->reason);
}

/* "== TIME start step NAME key KEY" and the command line, appended to the attempt's log */
static void log_attempt(const char *log, const step_def *st, const step_run *r, const strvec *argv) {
    FILE *lf = fopen(log, "a");
    if (!lf) return;
    char now[32];
    prov_now(now);
    fprintf(lf, "== %s %s step %s key %s\n", now, r->resumed ? "resume" : "start", st->name, st->key);
    for (size_t k = 0; k < argv->n; k++) fprintf(lf, "%s%s", k ? " " : "", argv->v[k]);
    fputc('\n', lf);
    fclose(lf);
}

/* A share kept for its job array (batch_start starts it with its siblings); takes argv. */
static int queue_share(scheduler *S, job_batch *batch, const job_spec *job, strvec *argv, ts_err *err) {
    const step_def *st = &S->pl->steps[job->id];
    step_run *r = &S->sr[job->id];
    char arr[160];
    job_spec *g = batch->n == batch->cap ? realloc(batch->jobs, (size_t)(batch->cap = batch->cap ? 2 * batch->cap : 8) * sizeof *g) : batch->jobs;
    if (!g) { strvec_clear(argv); release_lock(r); return ts_fail(err, TS_EINTERNAL, "out of memory"), -1; }
    batch->jobs = g;
    array_name(S, st, arr, sizeof arr);
    job_spec *q = &batch->jobs[batch->n++];
    *q = *job;
    q->argv = argv->v;
    q->log_path = ts_strdup(job->log_path);
    q->array_name = ts_strdup(arr);
    q->array_index = st->shard_i;
    r->state = S_RUNNING;
    r->started = ts_now();
    return 1;
}

/* The prepared attempt started (or queued for its job array): its command
 * line, its log's header and its record. 1, or -1 with err set. */
static int start_job(scheduler *S, executor *ex, size_t i, job_batch *batch, const char *work, ts_err *err) {
    const step_def *st = &S->pl->steps[i];
    step_run *r = &S->sr[i];
    char out[PATH_MAX + 8], scratch[PATH_MAX + 16], log[PATH_MAX + 16];
    snprintf(out, sizeof out, "%s/out", work);
    snprintf(scratch, sizeof scratch, "%s/scratch", work);
    snprintf(log, sizeof log, "%s/log.txt", work);
    strvec argv = {0};
    stage_argv(S, st, r, out, scratch, &argv);
    if (!strvec_ok(&argv)) {
        strvec_clear(&argv);
        release_lock(r);
        return ts_fail(err, TS_EINTERNAL, "out of memory for step %s's command line", st->name), -1;
    }
    log_attempt(log, st, r, &argv);
    r->prov_id = prov_step_begin(S->pv, S->run, S->pl, st, "running", S->st->root, err);
    if (r->prov_id < 0) {
        strvec_clear(&argv);
        release_lock(r);
        return -1;
    }
    prov_step_threads(S->pv, r->prov_id, r->threads);
    job_spec job = {.argv = argv.v, .log_path = log, .inherit_fd = r->lock_fd, .id = (int)i, .name = st->name, .key = st->key,
                    .cpus = r->threads * st->ranks, .mem = st->mem, .time = st->time, .gpus = st->gpus};
    if (batch && st->shard_role == STEP_SHARD_PART && ex->start_array) return queue_share(S, batch, &job, &argv, err);
    int rc = ex->start(ex, &job, err);
    if (!rc) prov_step_job(S->pv, r->prov_id, ex->name, ex->job_id ? ex->job_id(ex, (int)i) : NULL);
    strvec_clear(&argv);
    if (rc) { release_lock(r); return -1; }
    say(S, "[%s] %s %.12s (%s)%s", st->name, r->resumed ? "resuming" : "running ", st->key, r->reason, threads_note(S, ex, r->threads));
    r->state = S_RUNNING;
    r->started = ts_now();
    return 1;
}

/* 1 if the step started or was settled now (cached, adopted, its merge
 * stored), 0 if it must wait for another runner's lock, -1 on an error. A
 * share goes into batch (when the executor takes job arrays) to be started
 * with its siblings. */
static int try_start(scheduler *S, executor *ex, size_t i, job_batch *batch, ts_err *err) {
    step_def *st = &S->pl->steps[i];
    step_run *r = &S->sr[i];
    if (merge_already_stored(S, st)) {
        r->state = S_DONE;
        say(S, "[%s] cached   (its merge %s is stored)", st->name, S->pl->steps[st->merge].name);
        return 1;
    }
    int locked = lock_step(S, i, err);
    if (locked <= 0) return locked;
    char dir[PATH_MAX], work[PATH_MAX], why[512];
    store_path(S->st, st->key, dir, sizeof dir);
    store_work(S->st, st->key, work, sizeof work);
    int forced = is_forced(S->o, S->pl, st), exists = fs_is_dir(dir);
    if (!forced && exists && store_verify(dir, why, sizeof why) == TS_OK) return use_cached(S, i, dir, err);
    int adopted = forced ? 0 : adopt_earlier_job(S, ex, i, work, err);
    if (adopted) return adopted;
    why_it_runs(S, st, r, forced, exists, dir, why);
    /* an interrupted earlier attempt is resumed if the stage can, else started clean */
    r->threads = step_threads(S, ex, st);
    if (attempt_prepare(work, st->stage, st->schema, r->threads, st->ranks, forced, &r->resumed, r->reason, sizeof r->reason, err)) {
        release_lock(r);
        return -1;
    }
    return start_job(S, ex, i, batch, work, err);
}

/* A finished job's outputs checked against their kinds, then published. */
static int publish(scheduler *S, const step_def *st, const char *out, const char *dir, const char *log, ts_err *err) {
    for (size_t k = 0; k < st->schema->nout; k++) {
        char p[PATH_MAX + 128];
        snprintf(p, sizeof p, "%s/%s", out, st->schema->outputs[k].name);
        int rc = registry_kind_check(S->reg, st->schema->outputs[k].kind, p, err);
        if (rc) return rc;
    }
    return store_publish(out, log, dir, err);
}

static void record_done(scheduler *S, size_t i, const job_result *res, step_outcome *o, const char *work, const char *dir) {
    const step_def *st = &S->pl->steps[i];
    step_run *r = &S->sr[i];
    char stored_log[PATH_MAX + 16], mp[PATH_MAX + 16];
    ts_err err = {0};
    fs_rm_rf(work, &err);
    snprintf(stored_log, sizeof stored_log, "%s/log.txt", dir);
    o->log_path = stored_log;
    o->store_path = dir;
    o->status = r->resumed ? "resumed" : "ran";
    o->reason = r->reason;
    prov_step_end(S->pv, r->prov_id, o);
    snprintf(mp, sizeof mp, "%s/metrics.yaml", dir);
    prov_step_metrics(S->pv, r->prov_id, mp);
    r->state = S_DONE;
    if (r->resumed) S->resumed++; else S->ran++;
    say(S, "[%s] %s %.1fs -> %s", st->name, r->resumed ? "resumed, done in" : "done in", res->wall_s, dir);
    release_lock(r);
}

/* exit 75 or a stop signal: resumable, counted as interrupted, not failed */
static int was_interrupted(const job_result *res) {
    return res->exit_code == 75 || res->signal == SIGKILL || res->signal == SIGTERM || res->signal == SIGINT;
}

static void record_interrupted(scheduler *S, size_t i, const job_result *res, step_outcome *o) {
    step_run *r = &S->sr[i];
    char reason[128];
    snprintf(reason, sizeof reason, res->exit_code == 75 ? "interrupted (exit 75), resumable" : "killed by signal %d", res->signal);
    o->status = res->exit_code == 75 ? "interrupted" : "killed";
    o->reason = reason;
    prov_step_end(S->pv, r->prov_id, o);
    say(S, "[%s] %s; log %s", S->pl->steps[i].name, reason, o->log_path);
    r->state = S_FAILED;
    S->interrupted++;
    release_lock(r);
}

/* The work folder is kept for inspection, marked for the next run (attempt.h),
 * and the end of the log shown, where the stage said what went wrong. */
static void record_failed(scheduler *S, size_t i, const job_result *res, step_outcome *o, const char *work, char *reason, size_t cap) {
    const step_def *st = &S->pl->steps[i];
    step_run *r = &S->sr[i];
    attempt_mark_failed(work, st->schema, res->exit_code, reason, cap);
    o->status = "failed";
    o->reason = reason;
    prov_step_end(S->pv, r->prov_id, o);
    say(S, "[%s] FAILED: %s; log %s", st->name, reason, o->log_path);
    char *text;
    ts_err e2 = {0};
    if (fs_read_all(o->log_path, 64 << 20, &text, NULL, &e2) == TS_OK) {
        size_t L = strlen(text), from = L > 1500 ? L - 1500 : 0;
        fprintf(stderr, "---- end of %s ----\n%s%s---------\n", o->log_path, text + from, L && text[L - 1] == '\n' ? "" : "\n");
        free(text);
    }
    r->state = S_FAILED;
    S->failed++;
    release_lock(r);
}

static void finish(scheduler *S, const job_result *res) {
    size_t i = (size_t)res->id;
    step_def *st = &S->pl->steps[i];
    step_run *r = &S->sr[i];
    char dir[PATH_MAX], work[PATH_MAX], out[PATH_MAX + 8], log[PATH_MAX + 16], reason[1024];
    store_path(S->st, st->key, dir, sizeof dir);
    store_work(S->st, st->key, work, sizeof work);
    snprintf(out, sizeof out, "%s/out", work);
    snprintf(log, sizeof log, "%s/log.txt", work);
    step_outcome o = {.exit_code = res->exit_code, .wall_s = res->wall_s, .cpu_s = res->cpu_s, .peak_rss_kb = res->peak_rss_kb, .log_path = log};
    prov_step_job_end(S->pv, r->prov_id, res->node);
    ts_err err = {0};
    if (res->exit_code == 0) {
        if (publish(S, st, out, dir, log, &err) == TS_OK) { record_done(S, i, res, &o, work, dir); return; }
        snprintf(reason, sizeof reason, "exit 0 but its outputs are wrong: %s", err.msg);
    } else if (was_interrupted(res)) {
        record_interrupted(S, i, res, &o);
        return;
    } else if (res->exit_code < 0) {
        snprintf(reason, sizeof reason, "killed by signal %d", res->signal);
    } else {
        snprintf(reason, sizeof reason, "exit %d%s", res->exit_code, res->exit_code == 2 ? " (bad input)" : res->exit_code == 3 ? " (internal error)" : "");
    }
    record_failed(S, i, res, &o, work, reason, sizeof reason);
}

/* The steps this run takes (every one, or --only's and what it needs),
 * after checking that --force and --only name steps. */
static int select_steps(scheduler *S, ts_err *err) {
    const pipeline *pl = S->pl;
    const run_opts *o = S->o;
    for (size_t i = 0; i < o->nforce; i++)
        if (!pipeline_match(pl, o->force[i], NULL, 0)) return ts_fail(err, TS_EINPUT, "--force %s: no such step", o->force[i]);
    int *need = ts_calloc(pl->nsteps + 1, sizeof *need, err);
    if (!need) return TS_EINTERNAL;
    if (o->only) {
        size_t n = pipeline_match(pl, o->only, NULL, 0), *idx = ts_calloc(n + 1, sizeof *idx, err);
        if (!idx) { free(need); return TS_EINTERNAL; }
        if (n == 0) { free(idx); free(need); return ts_fail(err, TS_EINPUT, "--only %s: no such step", o->only); }
        pipeline_match(pl, o->only, idx, n);
        for (size_t k = 0; k < n; k++) mark_needed(pl, idx[k], need);
        free(idx);
    } else {
        for (size_t i = 0; i < pl->nsteps; i++) need[i] = 1;
    }
    for (size_t i = 0; i < pl->nsteps; i++) { S->sr[i].lock_fd = -1; S->sr[i].state = need[i] ? S_PENDING : S_SKIPPED; }
    free(need);
    return TS_OK;
}

/* A pending step can start when its inputs are done, -j has room and, on
 * this machine, the running steps leave it its threads. */
static int ready_to_start(const scheduler *S, const executor *ex, size_t i) {
    const step_def *st = &S->pl->steps[i];
    int used = !strcmp(ex->name, "local") ? threads_in_use(S) : 0;
    if (used > 0 && used + step_threads(S, ex, st) * st->ranks > S->o->threads) return 0;
    for (size_t k = 0; k < st->nin; k++) {
        int up = st->inputs[k].step;
        if (up >= 0 && S->sr[up].state != S_DONE) return 0;
    }
    return 1;
}

/* One pass in topological order over the pending steps: each ready one
 * started (its shares together as job arrays). *progressed: some step moved. */
static int start_ready(scheduler *S, executor *ex, int *progressed, ts_err *err) {
    int rc = TS_OK;
    job_batch batch = {0};
    *progressed = 0;
    for (size_t oi = 0; oi < S->pl->nsteps && rc == TS_OK; oi++) {
        size_t i = S->pl->order[oi];
        if (S->sr[i].state != S_PENDING && S->sr[i].state != S_WAITING) continue;
        if (ex->running(ex) + batch.n >= S->o->jobs) break;
        if (!ready_to_start(S, ex, i)) continue;
        int t = try_start(S, ex, i, &batch, err);
        if (t < 0) { rc = err->code ? err->code : TS_EINTERNAL; break; }
        *progressed |= t;
    }
    if (batch.n && rc == TS_OK && batch_start(S, ex, &batch, err)) rc = err->code ? err->code : TS_EINTERNAL;
    batch_free(&batch);
    return rc;
}

static int count_pending(const scheduler *S) {
    int pending = 0;
    for (size_t i = 0; i < S->pl->nsteps; i++) pending += S->sr[i].state == S_PENDING || S->sr[i].state == S_WAITING;
    return pending;
}

/* Starts what is ready and waits for what runs until nothing is left, a
 * step fails or is interrupted, or a stop signal asks the running ones to
 * checkpoint. *stopping: a stop signal came. */
static int schedule(scheduler *S, executor *ex, int *stopping, ts_err *err) {
    int rc = TS_OK;
    *stopping = 0;
    for (;;) {
        if (g_stop && !*stopping) {
            *stopping = 1;
            say(S, "interrupted: asking running steps to checkpoint (SIGTERM)");
            ex->signal_all(ex, SIGTERM);
        }
        int progressed = 0;
        if (!*stopping && !S->failed && !S->interrupted && rc == TS_OK) rc = start_ready(S, ex, &progressed, err);
        if (ex->running(ex) == 0 && (!count_pending(S) || *stopping || S->failed || S->interrupted || rc)) break;
        if (progressed && ex->running(ex) == 0) continue;
        job_result res;
        if (ex->poll(ex, 0.2, &res, on_line, S)) {
            finish(S, &res);
            say_progress(S);
        }
    }
    return rc;
}

/* each published output, "step.output<TAB>path", on stdout for scripts */
static void print_outputs(const scheduler *S) {
    const pipeline *pl = S->pl;
    for (size_t oi = 0; oi < pl->nsteps; oi++) {
        size_t i = pl->order[oi];
        if (S->sr[i].state != S_DONE) continue;
        char dir[PATH_MAX];
        store_path(S->st, pl->steps[i].key, dir, sizeof dir);
        for (size_t k = 0; k < pl->steps[i].schema->nout; k++)
            printf("%s.%s\t%s/%s\n", pl->steps[i].name, pl->steps[i].schema->outputs[k].name, dir, pl->steps[i].schema->outputs[k].name);
    }
}

int run_pipeline(pipeline *pl, registry *reg, store *st, prov *pv, const run_opts *o, ts_err *err) {
    scheduler S = {.pl = pl, .reg = reg, .st = st, .pv = pv, .o = o, .tty = isatty(STDERR_FILENO)};
    S.sr = ts_calloc(pl->nsteps + 1, sizeof *S.sr, err);
    if (!S.sr) return TS_EINTERNAL;
    int rc = select_steps(&S, err);
    if (rc) { free(S.sr); return rc; }
    executor *ex = executor_by_name(o->executor, &o->slurm, err);
    if (!ex) { free(S.sr); return TS_EINPUT; }
    prov_reap(pv);
    long long run = prov_run_begin(pv, pl, o->argc, o->argv, err);
    if (run < 0) { ex->destroy(ex); free(S.sr); return err->code ? err->code : TS_EFAIL; }
    S.run = run;

    struct sigaction sa = {0}, old_int, old_term;
    sa.sa_handler = on_stop;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &old_int);
    sigaction(SIGTERM, &sa, &old_term);
    g_stop = 0;
    say(&S, "run %lld: pipeline %s, %zu steps, -j %d, store %s", run, pl->name, pl->nsteps, o->jobs, st->root);
    S.t0 = ts_now();
    load_estimates(&S);
    int stopping = 0;
    rc = schedule(&S, ex, &stopping, err);
    sigaction(SIGINT, &old_int, NULL);
    sigaction(SIGTERM, &old_term, NULL);

    const char *status = rc || S.failed ? "failed" : stopping || S.interrupted ? "interrupted" : "ok";
    prov_run_end(pv, run, status);
    if (S.tty) fputs("\r\033[K", stderr);
    fprintf(stderr, "run %lld %s: %d ran, %d resumed, %d cached, %d failed, %d interrupted\n", run, status, S.ran, S.resumed, S.cached, S.failed,
            S.interrupted);
    if (!strcmp(status, "ok")) print_outputs(&S);
    ex->destroy(ex);
    free(S.sr);
    if (rc) return rc;
    if (stopping) return ts_fail(err, TS_EINTR, "interrupted; run again to resume");
    if (S.failed) return ts_fail(err, TS_EFAIL, "%d step%s failed", S.failed, S.failed > 1 ? "s" : "");
    if (S.interrupted) return ts_fail(err, TS_EFAIL, "%d step%s interrupted; run again to resume", S.interrupted, S.interrupted > 1 ? "s" : "");
    return TS_OK;
}
