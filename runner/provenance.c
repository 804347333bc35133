#include "provenance.h"

#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "core/fsutil.h"

void prov_now(char out[32]) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    struct tm tm;
    gmtime_r(&ts.tv_sec, &tm);
    char base[24];
    strftime(base, sizeof base, "%Y-%m-%dT%H:%M:%S", &tm);
    snprintf(out, 32, "%s.%03ldZ", base, ts.tv_nsec / 1000000);
}

int prov_open(prov *p, const char *db_path, const char *schema_sql_path, ts_err *err) {
    memset(p, 0, sizeof *p);
    snprintf(p->path, sizeof p->path, "%s", db_path);
    if (sqlite3_open_v2(db_path, &p->db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX, NULL) != SQLITE_OK) {
        ts_fail(err, TS_EINTERNAL, "%s: cannot open: %s", db_path, p->db ? sqlite3_errmsg(p->db) : "?");
        sqlite3_close(p->db);
        p->db = NULL;
        return TS_EINTERNAL;
    }
    /* how long a write waits for another runner's lock (TRISHIFT_DB_BUSY_MS: the tests' short wait) */
    const char *bm = getenv("TRISHIFT_DB_BUSY_MS");
    sqlite3_busy_timeout(p->db, bm && *bm ? atoi(bm) : 30000);
    char *sql, *msg = NULL;
    int rc = fs_read_all(schema_sql_path, 1 << 20, &sql, NULL, err);
    if (rc) { prov_close(p); return rc; }
    if (sqlite3_exec(p->db, "PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;", NULL, NULL, &msg) != SQLITE_OK ||
        sqlite3_exec(p->db, sql, NULL, NULL, &msg) != SQLITE_OK) {
        ts_fail(err, TS_EINTERNAL, "%s: %s", db_path, msg ? msg : "schema failed");
        sqlite3_free(msg);
        free(sql);
        prov_close(p);
        return TS_EINTERNAL;
    }
    free(sql);
    return TS_OK;
}

int prov_open_read(prov *p, const char *db_path, ts_err *err) {
    memset(p, 0, sizeof *p);
    snprintf(p->path, sizeof p->path, "%s", db_path);
    if (!fs_exists(db_path)) return ts_fail(err, TS_EINPUT, "%s: no provenance database (nothing has run with this store)", db_path);
    char dir[PATH_MAX], uri[PATH_MAX * 3 + 64];
    snprintf(dir, sizeof dir, "%s", db_path);
    char *slash = strrchr(dir, '/');
    if (slash) *slash = 0; else snprintf(dir, sizeof dir, ".");
    int writable = access(dir, W_OK) == 0 && access(db_path, W_OK) == 0;
    /* a URI: the path percent-encoded where it must be */
    size_t u = (size_t)snprintf(uri, sizeof uri, "file:");
    for (const char *c = db_path; *c && u + 4 < sizeof uri; c++) {
        if (*c == '%' || *c == '?' || *c == '#') u += (size_t)snprintf(uri + u, sizeof uri - u, "%%%02X", (unsigned char)*c);
        else uri[u++] = *c;
    }
    uri[u] = 0;
    snprintf(uri + u, sizeof uri - u, "%s", writable ? "?mode=ro" : "?mode=ro&immutable=1");
    if (sqlite3_open_v2(uri, &p->db, SQLITE_OPEN_READONLY | SQLITE_OPEN_URI | SQLITE_OPEN_FULLMUTEX, NULL) != SQLITE_OK) {
        ts_fail(err, TS_EINTERNAL, "%s: cannot open for reading: %s", db_path, p->db ? sqlite3_errmsg(p->db) : "?");
        sqlite3_close(p->db);
        p->db = NULL;
        return TS_EINTERNAL;
    }
    const char *bm = getenv("TRISHIFT_DB_BUSY_MS");
    sqlite3_busy_timeout(p->db, bm && *bm ? atoi(bm) : 30000);
    return TS_OK;
}

void prov_close(prov *p) {
    if (p->db) sqlite3_close(p->db);
    p->db = NULL;
}

static void hostname_of(char *out, size_t cap) {
    if (gethostname(out, cap) != 0) snprintf(out, cap, "unknown");
    out[cap - 1] = 0;
}

int prov_runner_gone(const char *host, long long pid) {
    char here[256];
    hostname_of(here, sizeof here);
    return host && !strcmp(host, here) && pid > 0 && kill((pid_t)pid, 0) != 0 && errno == ESRCH;
}

const char *prov_run_status(const char *status, const char *host, long long pid) {
    return status && !strcmp(status, "running") && prov_runner_gone(host, pid) ? "killed" : status;
}

void prov_reap(prov *p) {
    if (!p->db) return;
    char host[256];
    hostname_of(host, sizeof host);
    sqlite3_stmt *q;
    if (sqlite3_prepare_v2(p->db, "SELECT id, pid FROM runs WHERE status='running' AND host=?", -1, &q, NULL) != SQLITE_OK) return;
    sqlite3_bind_text(q, 1, host, -1, SQLITE_TRANSIENT);
    long long dead[256];
    int n = 0;
    while (sqlite3_step(q) == SQLITE_ROW && n < 256) {
        if (prov_runner_gone(host, sqlite3_column_int64(q, 1))) dead[n++] = sqlite3_column_int64(q, 0);
    }
    sqlite3_finalize(q);
    for (int i = 0; i < n; i++) {
        char sql[256];
        snprintf(sql, sizeof sql, "UPDATE runs SET status='killed' WHERE id=%lld; UPDATE steps SET status='killed' WHERE run_id=%lld AND status='running';", dead[i], dead[i]);
        sqlite3_exec(p->db, sql, NULL, NULL, NULL);
    }
}

static void git_commit(char *out, size_t cap) {
    out[0] = 0;
    FILE *f = popen("git rev-parse HEAD 2>/dev/null", "r");
    if (!f) return;
    if (fgets(out, (int)cap, f)) out[strcspn(out, "\n")] = 0;
    pclose(f);
}

long long prov_run_begin(prov *p, const pipeline *pl, int argc, char **argv, ts_err *err) {
    char args[8192] = "", host[256], now[32], commit[64];
    size_t used = 0;
    for (int i = 0; i < argc && used < sizeof args; i++)
        used += (size_t)snprintf(args + used, sizeof args - used, "%s%s", i ? " " : "", argv[i]);
    hostname_of(host, sizeof host);
    prov_now(now);
    git_commit(commit, sizeof commit);
    sqlite3_stmt *q;
    if (sqlite3_prepare_v2(p->db, "INSERT INTO runs(pipeline, pipeline_name, pipeline_sha256, argv, host, pid, git_commit, started_at, status) "
                                  "VALUES(?,?,?,?,?,?,?,?,'running')", -1, &q, NULL) != SQLITE_OK)
        return ts_fail(err, TS_EINTERNAL, "provenance: %s", sqlite3_errmsg(p->db)), -1;
    sqlite3_bind_text(q, 1, pl->file, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 2, pl->name, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 3, pl->sha256, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 4, args, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 5, host, -1, SQLITE_TRANSIENT);
    sqlite3_bind_int64(q, 6, getpid());
    if (commit[0]) sqlite3_bind_text(q, 7, commit, -1, SQLITE_TRANSIENT); else sqlite3_bind_null(q, 7);
    sqlite3_bind_text(q, 8, now, -1, SQLITE_TRANSIENT);
    int rc = sqlite3_step(q);
    sqlite3_finalize(q);
    if (rc != SQLITE_DONE) return ts_fail(err, TS_EFAIL, "provenance: cannot record the run: %s", sqlite3_errmsg(p->db)), -1;
    return sqlite3_last_insert_rowid(p->db);
}

void prov_run_end(prov *p, long long run, const char *status) {
    char now[32];
    prov_now(now);
    sqlite3_stmt *q;
    if (sqlite3_prepare_v2(p->db, "UPDATE runs SET ended_at=?, status=? WHERE id=?", -1, &q, NULL) != SQLITE_OK) return;
    sqlite3_bind_text(q, 1, now, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 2, status, -1, SQLITE_TRANSIENT);
    sqlite3_bind_int64(q, 3, run);
    sqlite3_step(q);
    sqlite3_finalize(q);
}

/* every statement's result is checked: a step row is only ever the one this call inserted */
static int step_rows(prov *p, long long *id, long long run, const pipeline *pl, const step_def *st, const char *status, const char *store_root,
                     const char *now) {
    sqlite3_stmt *q;
    if (sqlite3_prepare_v2(p->db, "INSERT INTO steps(run_id, name, stage, key, schema_version, exe_sha256, status, started_at) VALUES(?,?,?,?,?,?,?,?)",
                           -1, &q, NULL) != SQLITE_OK)
        return -1;
    sqlite3_bind_int64(q, 1, run);
    sqlite3_bind_text(q, 2, st->name, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 3, st->stage, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 4, st->key, -1, SQLITE_TRANSIENT);
    sqlite3_bind_int(q, 5, st->schema->version);
    sqlite3_bind_text(q, 6, st->exe_sha, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 7, status, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 8, now, -1, SQLITE_TRANSIENT);
    int rc = sqlite3_step(q);
    sqlite3_finalize(q);
    if (rc != SQLITE_DONE) return -1;
    *id = sqlite3_last_insert_rowid(p->db);
    if (sqlite3_prepare_v2(p->db, "INSERT INTO step_params(step_id, name, value) VALUES(?,?,?)", -1, &q, NULL) != SQLITE_OK) return -1;
    for (size_t k = 0; k < st->schema->nparams && rc == SQLITE_DONE; k++) {
        sqlite3_reset(q);
        sqlite3_bind_int64(q, 1, *id);
        sqlite3_bind_text(q, 2, st->schema->params[k].name, -1, SQLITE_TRANSIENT);
        sqlite3_bind_text(q, 3, st->params[k], -1, SQLITE_TRANSIENT);
        rc = sqlite3_step(q);
    }
    sqlite3_finalize(q);
    if (rc != SQLITE_DONE) return -1;
    if (sqlite3_prepare_v2(p->db, "INSERT INTO step_inputs(step_id, name, ref, key, path) VALUES(?,?,?,?,?)", -1, &q, NULL) != SQLITE_OK) return -1;
    for (size_t k = 0; k < st->nin && rc == SQLITE_DONE; k++) {
        const input_ref *r = &st->inputs[k];
        char key[200], path[PATH_MAX + 128];
        pipeline_input_key(pl, r, key, sizeof key);
        if (r->source >= 0) snprintf(path, sizeof path, "%s", pl->sources[r->source].path);
        else snprintf(path, sizeof path, "%s/store/%s/%s", store_root, pl->steps[r->step].key, r->output);
        sqlite3_reset(q);
        sqlite3_bind_int64(q, 1, *id);
        sqlite3_bind_text(q, 2, r->slot, -1, SQLITE_TRANSIENT);
        sqlite3_bind_text(q, 3, r->ref, -1, SQLITE_TRANSIENT);
        sqlite3_bind_text(q, 4, key, -1, SQLITE_TRANSIENT);
        sqlite3_bind_text(q, 5, path, -1, SQLITE_TRANSIENT);
        rc = sqlite3_step(q);
    }
    sqlite3_finalize(q);
    return rc == SQLITE_DONE ? 0 : -1;
}

long long prov_step_begin(prov *p, long long run, const pipeline *pl, const step_def *st, const char *status, const char *store_root, ts_err *err) {
    char now[32];
    prov_now(now);
    long long id = -1;
    if (sqlite3_exec(p->db, "BEGIN IMMEDIATE", NULL, NULL, NULL) != SQLITE_OK)
        return ts_fail(err, TS_EFAIL, "provenance: cannot record step %s: %s", st->name, sqlite3_errmsg(p->db)), -1;
    if (step_rows(p, &id, run, pl, st, status, store_root, now) || sqlite3_exec(p->db, "COMMIT", NULL, NULL, NULL) != SQLITE_OK) {
        ts_fail(err, TS_EFAIL, "provenance: cannot record step %s: %s", st->name, sqlite3_errmsg(p->db));
        sqlite3_exec(p->db, "ROLLBACK", NULL, NULL, NULL);
        return -1;
    }
    return id;
}

void prov_step_end(prov *p, long long step, const step_outcome *o) {
    char now[32];
    prov_now(now);
    sqlite3_stmt *q;
    if (sqlite3_prepare_v2(p->db, "UPDATE steps SET status=?, reason=?, ended_at=?, exit_code=?, wall_s=?, cpu_s=?, peak_rss_kb=?, log_path=?, store_path=? WHERE id=?",
                           -1, &q, NULL) != SQLITE_OK)
        return;
    sqlite3_bind_text(q, 1, o->status, -1, SQLITE_TRANSIENT);
    if (o->reason) sqlite3_bind_text(q, 2, o->reason, -1, SQLITE_TRANSIENT); else sqlite3_bind_null(q, 2);
    sqlite3_bind_text(q, 3, now, -1, SQLITE_TRANSIENT);
    if (o->exit_code >= 0) sqlite3_bind_int(q, 4, o->exit_code); else sqlite3_bind_null(q, 4);
    sqlite3_bind_double(q, 5, o->wall_s);
    sqlite3_bind_double(q, 6, o->cpu_s);
    sqlite3_bind_int64(q, 7, o->peak_rss_kb);
    if (o->log_path) sqlite3_bind_text(q, 8, o->log_path, -1, SQLITE_TRANSIENT); else sqlite3_bind_null(q, 8);
    if (o->store_path) sqlite3_bind_text(q, 9, o->store_path, -1, SQLITE_TRANSIENT); else sqlite3_bind_null(q, 9);
    sqlite3_bind_int64(q, 10, step);
    sqlite3_step(q);
    sqlite3_finalize(q);
}

void prov_step_job(prov *p, long long step, const char *executor, const char *job_id) {
    sqlite3_stmt *q;
    if (sqlite3_prepare_v2(p->db, "INSERT INTO step_jobs(step_id, executor, job_id) VALUES(?,?,?)", -1, &q, NULL) != SQLITE_OK) return;
    sqlite3_bind_int64(q, 1, step);
    sqlite3_bind_text(q, 2, executor, -1, SQLITE_TRANSIENT);
    if (job_id && *job_id) sqlite3_bind_text(q, 3, job_id, -1, SQLITE_TRANSIENT);
    else sqlite3_bind_null(q, 3);
    sqlite3_step(q);
    sqlite3_finalize(q);
}

void prov_step_threads(prov *p, long long step, int threads) {
    sqlite3_stmt *q;
    if (sqlite3_prepare_v2(p->db, "INSERT INTO step_resources(step_id, threads) VALUES(?,?)", -1, &q, NULL) != SQLITE_OK) return;
    sqlite3_bind_int64(q, 1, step);
    sqlite3_bind_int(q, 2, threads);
    sqlite3_step(q);
    sqlite3_finalize(q);
}

void prov_step_job_end(prov *p, long long step, const char *node) {
    sqlite3_stmt *q;
    if (sqlite3_prepare_v2(p->db, "UPDATE step_jobs SET node=? WHERE step_id=?", -1, &q, NULL) != SQLITE_OK) return;
    if (node && *node) sqlite3_bind_text(q, 1, node, -1, SQLITE_TRANSIENT);
    else sqlite3_bind_null(q, 1);
    sqlite3_bind_int64(q, 2, step);
    sqlite3_step(q);
    sqlite3_finalize(q);
}

void prov_step_metrics(prov *p, long long step, const char *metrics_path) {
    char *text;
    ts_err err = {0};
    if (fs_read_all(metrics_path, 64 << 20, &text, NULL, &err)) return;
    sqlite3_stmt *q;
    if (sqlite3_prepare_v2(p->db, "INSERT INTO step_metrics(step_id, name, value) VALUES(?,?,?)", -1, &q, NULL) != SQLITE_OK) { free(text); return; }
    sqlite3_exec(p->db, "BEGIN IMMEDIATE", NULL, NULL, NULL);
    char *save = NULL;
    for (char *line = strtok_r(text, "\n", &save); line; line = strtok_r(NULL, "\n", &save)) {
        if (line[0] == ' ' || line[0] == '#' || line[0] == '-') continue;
        char *colon = strstr(line, ": ");
        if (!colon) continue; /* "tables:" and other nested sections */
        *colon = 0;
        char *val = colon + 2;
        size_t L = strlen(val);
        if (L >= 2 && val[0] == '"' && val[L - 1] == '"') { val[L - 1] = 0; val++; }
        sqlite3_reset(q);
        sqlite3_bind_int64(q, 1, step);
        sqlite3_bind_text(q, 2, line, -1, SQLITE_TRANSIENT);
        sqlite3_bind_text(q, 3, val, -1, SQLITE_TRANSIENT);
        sqlite3_step(q);
    }
    sqlite3_exec(p->db, "COMMIT", NULL, NULL, NULL);
    sqlite3_finalize(q);
    free(text);
}

/* ---------------------------------------------------------------- staleness */

void explain_stale(prov *pv, const pipeline *pl, const step_def *st, char *out, size_t cap) {
    sqlite3_stmt *q;
    snprintf(out, cap, "new: never built");
    const char *sql = "SELECT s.id, s.key, s.exe_sha256, s.schema_version, s.stage FROM steps s JOIN runs r ON r.id = s.run_id "
                      "WHERE r.pipeline_name = ? AND s.name = ? AND s.status IN ('ran','resumed','cached') ORDER BY s.id DESC LIMIT 1";
    if (sqlite3_prepare_v2(pv->db, sql, -1, &q, NULL) != SQLITE_OK) return;
    sqlite3_bind_text(q, 1, pl->name, -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(q, 2, st->name, -1, SQLITE_TRANSIENT);
    if (sqlite3_step(q) != SQLITE_ROW) { sqlite3_finalize(q); return; }
    long long id = sqlite3_column_int64(q, 0);
    char key[65], exe[65], stage[128];
    snprintf(key, sizeof key, "%s", (const char *)sqlite3_column_text(q, 1));
    snprintf(exe, sizeof exe, "%s", (const char *)sqlite3_column_text(q, 2));
    int ver = sqlite3_column_int(q, 3);
    snprintf(stage, sizeof stage, "%s", (const char *)sqlite3_column_text(q, 4));
    sqlite3_finalize(q);
    size_t used = 0;
    out[0] = 0;
#define ADD(...) do { if (used < cap) used += (size_t)snprintf(out + used, cap - used, __VA_ARGS__); } while (0)
    if (!strcmp(key, st->key)) { ADD("key unchanged, but the stored output is gone"); return; }
    if (strcmp(stage, st->stage)) ADD("stage changed %s -> %s; ", stage, st->stage);
    if (strcmp(exe, st->exe_sha)) ADD("binary trishift-%s changed; ", st->stage);
    if (ver != st->schema->version) ADD("schema version %d -> %d; ", ver, st->schema->version);
    if (sqlite3_prepare_v2(pv->db, "SELECT name, value FROM step_params WHERE step_id=?", -1, &q, NULL) == SQLITE_OK) {
        sqlite3_bind_int64(q, 1, id);
        while (sqlite3_step(q) == SQLITE_ROW) {
            const char *n = (const char *)sqlite3_column_text(q, 0), *v = (const char *)sqlite3_column_text(q, 1);
            const param_spec *ps = schema_param(st->schema, n);
            if (!ps) { ADD("param %s removed; ", n); continue; }
            const char *now = st->params[ps - st->schema->params];
            if (strcmp(now, v)) ADD("param %s %s -> %s; ", n, v, now);
        }
        sqlite3_finalize(q);
    }
    if (sqlite3_prepare_v2(pv->db, "SELECT name, key FROM step_inputs WHERE step_id=?", -1, &q, NULL) == SQLITE_OK) {
        sqlite3_bind_int64(q, 1, id);
        while (sqlite3_step(q) == SQLITE_ROW) {
            const char *n = (const char *)sqlite3_column_text(q, 0), *k = (const char *)sqlite3_column_text(q, 1);
            for (size_t i = 0; i < st->nin; i++) {
                if (strcmp(st->inputs[i].slot, n)) continue;
                char now[200];
                const input_ref *r = &st->inputs[i];
                pipeline_input_key(pl, r, now, sizeof now);
                if (strcmp(now, k)) ADD("input %s changed (%s); ", n, r->ref);
            }
        }
        sqlite3_finalize(q);
    }
#undef ADD
    if (used >= 2 && out[used - 2] == ';') out[used - 2] = 0;
    if (!out[0]) snprintf(out, cap, "key changed");
}
