/* trishift — the pipeline runner (the runner, README).
 *
 *   trishift check PIPELINE.yaml [--set K=V ...]
 *   trishift run PIPELINE.yaml [--set step.param=value] [--only STEP] [--force STEP] [-j N]
 *                              [--threads N] [--executor local|slurm]
 *   trishift status PIPELINE.yaml [--set K=V ...]
 *   trishift log [RUN|last]
 *   trishift lineage PATH
 *   trishift gc [--dry-run] [PIPELINE.yaml ...]
 *   trishift report RUN|last
 * Global: --store DIR (default $TRISHIFT_STORE or ./artifacts).
 * Exit: 0 ok, 1 a step failed, 2 bad pipeline or usage, 3 internal, 75 interrupted. */
#include <dirent.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "attempt.h"
#include "pipeline.h"
#include "provenance.h"
#include "run.h"
#include "store.h"

static void usage(FILE *f) {
    fprintf(f,
            "usage: trishift [--store DIR] COMMAND ...\n"
            "  check PIPELINE.yaml [--set K=V]       validate, print the resolved graph, run nothing\n"
            "  run PIPELINE.yaml [--set step.param=value] [--only STEP] [--force STEP] [-j N]\n"
            "                    [--threads N] [--executor local|slurm] [--partition P] [--account A]\n"
            "                    [--slurm-opt K=V ...]     (an sbatch option --K=V for every job)\n"
            "  status PIPELINE.yaml [--set K=V]      per step: cached | stale (why) | partial | missing\n"
            "  log [RUN|last]                        runs, or one run's steps\n"
            "  lineage PATH                          walk an artifact back to its sources\n"
            "  gc [--dry-run] [PIPELINE.yaml ...]    remove store entries no pipeline uses\n"
            "  report RUN|last                       a run's steps and metrics as Markdown\n"
            "--store DIR defaults to $TRISHIFT_STORE, else ./artifacts\n");
}

typedef struct {
    const char *store_dir;
    const char *file;
    char *sets[256];
    size_t nsets;
    run_opts ro;
    char *force[64];
    char *slurm_opts[32];
    int dry_run;
    char *files[64];
    size_t nfiles;
} cli;

static int parse_int_arg(const char *flag, const char *v, int lo, int hi, int *out, ts_err *err) {
    char *end;
    long x = strtol(v, &end, 10);
    if (*end || x < lo || x > hi) return ts_fail(err, TS_EINPUT, "%s: expected %d..%d, got '%s'", flag, lo, hi, v);
    *out = (int)x;
    return TS_OK;
}

static int parse_cli(cli *c, int argc, char **argv, int first, ts_err *err) {
    for (int i = first; i < argc; i++) {
        const char *a = argv[i];
        int has = i + 1 < argc;
        if (!strcmp(a, "--set") && has) {
            if (c->nsets >= 256) return ts_fail(err, TS_EINPUT, "too many --set");
            c->sets[c->nsets++] = argv[++i];
        } else if (!strcmp(a, "--only") && has) c->ro.only = argv[++i];
        else if (!strcmp(a, "--force") && has) {
            if (c->ro.nforce >= 64) return ts_fail(err, TS_EINPUT, "too many --force");
            c->force[c->ro.nforce++] = argv[++i];
        } else if (!strcmp(a, "-j") && has) {
            if (parse_int_arg("-j", argv[++i], 1, 256, &c->ro.jobs, err)) return TS_EINPUT;
        } else if (!strncmp(a, "-j", 2) && a[2]) {
            if (parse_int_arg("-j", a + 2, 1, 256, &c->ro.jobs, err)) return TS_EINPUT;
        } else if (!strcmp(a, "--threads") && has) {
            if (parse_int_arg("--threads", argv[++i], 1, 1024, &c->ro.threads, err)) return TS_EINPUT;
        } else if (!strcmp(a, "--executor") && has) c->ro.executor = argv[++i];
        else if (!strcmp(a, "--partition") && has) c->ro.slurm.partition = argv[++i];
        else if (!strcmp(a, "--account") && has) c->ro.slurm.account = argv[++i];
        else if (!strcmp(a, "--slurm-opt") && has) {
            if (c->ro.slurm.nopts >= 32) return ts_fail(err, TS_EINPUT, "too many --slurm-opt");
            const char *v = argv[++i];
            if (!strchr(v, '=') || v[0] == '=' || v[0] == '-')
                return ts_fail(err, TS_EINPUT, "--slurm-opt %s: expected KEY=VALUE (an sbatch option without its dashes, e.g. qos=long)", v);
            c->slurm_opts[c->ro.slurm.nopts++] = (char *)v;
        }
        else if (!strcmp(a, "--store") && has) c->store_dir = argv[++i]; /* before or after the command */
        else if (!strcmp(a, "--dry-run")) c->dry_run = 1;
        else if (a[0] == '-') return ts_fail(err, TS_EINPUT, "unknown or incomplete option '%s' (see trishift --help)", a);
        else {
            if (c->nfiles >= 64) return ts_fail(err, TS_EINPUT, "too many files");
            c->files[c->nfiles++] = argv[i];
        }
    }
    c->ro.force = c->force;
    c->ro.slurm.opts = c->slurm_opts;
    if (getenv("TRISHIFT_SLURM_POLL_S")) c->ro.slurm.poll_s = atof(getenv("TRISHIFT_SLURM_POLL_S"));
    c->file = c->nfiles ? c->files[0] : NULL;
    return TS_OK;
}

static int open_prov(const store *st, const registry *reg, prov *pv, ts_err *err) {
    char db[PATH_MAX + 32], sql[PATH_MAX + 32];
    store_db(st, db, sizeof db);
    snprintf(sql, sizeof sql, "%s/provenance.sql", reg->schemas);
    return prov_open(pv, db, sql, err);
}

static const char *col(sqlite3_stmt *q, int i) {
    const unsigned char *t = sqlite3_column_text(q, i);
    return t ? (const char *)t : "-";
}

/* ---------------------------------------------------------------- status */

static int cmd_status(pipeline *pl, store *st, prov *pv) {
    printf("pipeline %s: %zu steps\n", pl->name, pl->nsteps);
    for (size_t oi = 0; oi < pl->nsteps; oi++) {
        const step_def *s = &pl->steps[pl->order[oi]];
        char dir[PATH_MAX], work[PATH_MAX], why[1024];
        store_path(st, s->key, dir, sizeof dir);
        store_work(st, s->key, work, sizeof work);
        const char *state;
        if (store_verify(dir, why, sizeof why) == TS_OK) {
            state = "cached";
            snprintf(why, sizeof why, "%s", dir);
        } else if (fs_is_dir(dir)) {
            state = "stale";
            char v[512];
            snprintf(v, sizeof v, "%s", why);
            snprintf(why, sizeof why, "stored output failed verification: %s", v);
        } else if (fs_is_dir(work) && store_is_locked(st, s->key)) {
            state = "running";
            snprintf(why, sizeof why, "a runner is building it now (%s/log.txt)", work);
        } else if (fs_is_dir(work) && s->schema->resumable && !attempt_failed(work)) {
            state = "partial";
            snprintf(why, sizeof why, "interrupted; the next run resumes it (%s)", work);
        } else {
            explain_stale(pv, pl, s, why, sizeof why);
            state = strncmp(why, "new:", 4) ? "stale" : "missing";
            if (attempt_failed(work)) {
                size_t L = strlen(why);
                snprintf(why + L, sizeof why - L, "; last attempt failed (%s/log.txt)", work);
            }
        }
        printf("  %-18s %-8s %.12s  %s\n", s->name, state, s->key, why);
    }
    return TS_OK;
}

/* ---------------------------------------------------------------- log, report */

static long long resolve_run(prov *pv, const char *arg) {
    if (!arg || !strcmp(arg, "last")) {
        sqlite3_stmt *q;
        long long id = -1;
        if (sqlite3_prepare_v2(pv->db, "SELECT max(id) FROM runs", -1, &q, NULL) == SQLITE_OK && sqlite3_step(q) == SQLITE_ROW &&
            sqlite3_column_type(q, 0) != SQLITE_NULL)
            id = sqlite3_column_int64(q, 0);
        sqlite3_finalize(q);
        return id;
    }
    char *end;
    long long id = strtoll(arg, &end, 10);
    return *end ? -1 : id;
}

static int cmd_log(prov *pv, const char *arg, ts_err *err) {
    sqlite3_stmt *q;
    if (!arg) {
        const char *sql = "SELECT r.id, r.pipeline_name, r.started_at, coalesce(r.ended_at,'-'), r.status, "
                          "(SELECT count(*) FROM steps s WHERE s.run_id=r.id AND s.status='ran'), "
                          "(SELECT count(*) FROM steps s WHERE s.run_id=r.id AND s.status='resumed'), "
                          "(SELECT count(*) FROM steps s WHERE s.run_id=r.id AND s.status='cached'), "
                          "(SELECT count(*) FROM steps s WHERE s.run_id=r.id AND s.status='failed'), r.pipeline, "
                          "r.host, r.pid, "
                          "(SELECT count(*) FROM steps s WHERE s.run_id=r.id AND s.status IN ('killed','interrupted')) FROM runs r ORDER BY r.id DESC LIMIT 50";
        if (sqlite3_prepare_v2(pv->db, sql, -1, &q, NULL) != SQLITE_OK) return ts_fail(err, TS_EINTERNAL, "%s", sqlite3_errmsg(pv->db));
        /* the runner's own summary counts: ran, resumed, cached, failed, interrupted */
        printf("%-5s %-20s %-24s %-12s %4s %7s %6s %6s %11s  %s\n", "run", "pipeline", "started (UTC)", "status", "ran", "resumed", "cached", "failed",
               "interrupted", "file");
        while (sqlite3_step(q) == SQLITE_ROW)
            printf("%-5s %-20s %-24s %-12s %4s %7s %6s %6s %11s  %s\n", col(q, 0), col(q, 1), col(q, 2),
                   prov_run_status(col(q, 4), col(q, 10), sqlite3_column_int64(q, 11)), col(q, 5), col(q, 6), col(q, 7), col(q, 8), col(q, 12), col(q, 9));
        sqlite3_finalize(q);
        return TS_OK;
    }
    long long run = resolve_run(pv, arg);
    if (run < 0) return ts_fail(err, TS_EINPUT, "no run '%s'", arg);
    if (sqlite3_prepare_v2(pv->db, "SELECT pipeline, pipeline_name, argv, host, git_commit, started_at, ended_at, status, pid FROM runs WHERE id=?", -1, &q,
                           NULL) != SQLITE_OK)
        return ts_fail(err, TS_EINTERNAL, "%s", sqlite3_errmsg(pv->db));
    sqlite3_bind_int64(q, 1, run);
    if (sqlite3_step(q) != SQLITE_ROW) { sqlite3_finalize(q); return ts_fail(err, TS_EINPUT, "no run %lld", run); }
    const char *shown = prov_run_status(col(q, 7), col(q, 3), sqlite3_column_int64(q, 8));
    int gone = strcmp(shown, col(q, 7)) != 0;
    printf("run %lld: %s (%s) %s%s\n  argv:   %s\n  host:   %s  commit %s\n  time:   %s .. %s\n", run, col(q, 1), col(q, 0), shown,
           gone ? " (its runner is gone; recorded as running)" : "", col(q, 2), col(q, 3), col(q, 4), col(q, 5), col(q, 6));
    sqlite3_finalize(q);
    /* the threads column: a record older than step_resources has none ('-') */
    const char *sql = "SELECT name, stage, status, substr(key,1,12), coalesce(exit_code,'-'), printf('%.2f', coalesce(wall_s,0)), "
                      "printf('%.2f', coalesce(cpu_s,0)), coalesce(peak_rss_kb,0), coalesce(reason,''), coalesce(log_path,'-'), "
                      "coalesce((SELECT max(threads) FROM step_resources WHERE step_id = steps.id), '-') FROM steps WHERE run_id=? ORDER BY id";
    const char *old_sql = "SELECT name, stage, status, substr(key,1,12), coalesce(exit_code,'-'), printf('%.2f', coalesce(wall_s,0)), "
                          "printf('%.2f', coalesce(cpu_s,0)), coalesce(peak_rss_kb,0), coalesce(reason,''), coalesce(log_path,'-'), '-' FROM steps WHERE run_id=? ORDER BY id";
    if (sqlite3_prepare_v2(pv->db, sql, -1, &q, NULL) != SQLITE_OK && sqlite3_prepare_v2(pv->db, old_sql, -1, &q, NULL) != SQLITE_OK)
        return ts_fail(err, TS_EINTERNAL, "%s", sqlite3_errmsg(pv->db));
    sqlite3_bind_int64(q, 1, run);
    printf("  %-18s %-10s %-11s %-12s %4s %8s %8s %9s %7s  %s\n", "step", "stage", "status", "key", "exit", "wall_s", "cpu_s", "rss_kb", "threads", "reason / log");
    while (sqlite3_step(q) == SQLITE_ROW) {
        printf("  %-18s %-10s %-11s %-12s %4s %8s %8s %9s %7s  %s\n", col(q, 0), col(q, 1), col(q, 2), col(q, 3), col(q, 4), col(q, 5), col(q, 6), col(q, 7),
               col(q, 10), col(q, 8));
        if (strcmp(col(q, 2), "cached")) printf("  %-18s log %s\n", "", col(q, 9));
    }
    sqlite3_finalize(q);
    return TS_OK;
}

static int cmd_report(prov *pv, const char *arg, ts_err *err) {
    long long run = resolve_run(pv, arg);
    if (run < 0) return ts_fail(err, TS_EINPUT, "no run '%s'", arg ? arg : "last");
    sqlite3_stmt *q, *m;
    if (sqlite3_prepare_v2(pv->db, "SELECT pipeline_name, started_at, status FROM runs WHERE id=?", -1, &q, NULL) != SQLITE_OK)
        return ts_fail(err, TS_EINTERNAL, "%s", sqlite3_errmsg(pv->db));
    sqlite3_bind_int64(q, 1, run);
    if (sqlite3_step(q) != SQLITE_ROW) { sqlite3_finalize(q); return ts_fail(err, TS_EINPUT, "no run %lld", run); }
    printf("# Run %lld: %s\n\nstarted %s, status **%s**\n\n", run, col(q, 0), col(q, 1), col(q, 2));
    sqlite3_finalize(q);
    printf("| step | stage | status | wall s | metrics |\n|---|---|---|---:|---|\n");
    sqlite3_prepare_v2(pv->db, "SELECT id, name, stage, status, printf('%.2f', coalesce(wall_s,0)), key FROM steps WHERE run_id=? ORDER BY id", -1, &q, NULL);
    sqlite3_prepare_v2(pv->db, "SELECT m.name, m.value FROM step_metrics m JOIN steps s ON s.id=m.step_id WHERE s.key=? AND s.status IN ('ran','resumed') "
                               "AND s.id=(SELECT max(id) FROM steps WHERE key=? AND status IN ('ran','resumed')) ORDER BY m.rowid", -1, &m, NULL);
    sqlite3_bind_int64(q, 1, run);
    while (sqlite3_step(q) == SQLITE_ROW) {
        printf("| %s | %s | %s | %s | ", col(q, 1), col(q, 2), col(q, 3), col(q, 4));
        sqlite3_reset(m);
        sqlite3_bind_text(m, 1, col(q, 5), -1, SQLITE_TRANSIENT);
        sqlite3_bind_text(m, 2, col(q, 5), -1, SQLITE_TRANSIENT);
        int first = 1;
        while (sqlite3_step(m) == SQLITE_ROW) { printf("%s%s=%s", first ? "" : ", ", col(m, 0), col(m, 1)); first = 0; }
        printf(" |\n");
    }
    sqlite3_finalize(m);
    sqlite3_finalize(q);
    return TS_OK;
}

/* ---------------------------------------------------------------- lineage */

static int lineage_key(prov *pv, const char *key, int depth) {
    if (depth > 64) return TS_OK;
    sqlite3_stmt *q;
    sqlite3_prepare_v2(pv->db, "SELECT id, name, stage, run_id, ended_at FROM steps WHERE key=? AND status IN ('ran','resumed') ORDER BY id DESC LIMIT 1", -1, &q, NULL);
    sqlite3_bind_text(q, 1, key, -1, SQLITE_TRANSIENT);
    if (sqlite3_step(q) != SQLITE_ROW) {
        printf("%*s%.12s (no record of how it was built)\n", 2 * depth, "", key);
        sqlite3_finalize(q);
        return TS_OK;
    }
    long long id = sqlite3_column_int64(q, 0);
    printf("%*sstep %s (stage %s) key %.12s, built in run %s at %s\n", 2 * depth, "", col(q, 1), col(q, 2), key, col(q, 3), col(q, 4));
    sqlite3_finalize(q);
    sqlite3_prepare_v2(pv->db, "SELECT name, value FROM step_params WHERE step_id=?", -1, &q, NULL);
    sqlite3_bind_int64(q, 1, id);
    printf("%*s  params:", 2 * depth, "");
    while (sqlite3_step(q) == SQLITE_ROW) printf(" %s=%s", col(q, 0), col(q, 1));
    printf("\n");
    sqlite3_finalize(q);
    sqlite3_prepare_v2(pv->db, "SELECT name, ref, key, path FROM step_inputs WHERE step_id=?", -1, &q, NULL);
    sqlite3_bind_int64(q, 1, id);
    char keys[64][200];
    int n = 0;
    while (sqlite3_step(q) == SQLITE_ROW) {
        const char *k = col(q, 2);
        if (!strncmp(k, "source:", 7)) {
            printf("%*s  <- %s = %s: %s (sha256 %.12s)\n", 2 * depth, "", col(q, 0), col(q, 1), col(q, 3), k + 7);
        } else {
            printf("%*s  <- %s = %s\n", 2 * depth, "", col(q, 0), col(q, 1));
            if (n < 64) snprintf(keys[n++], sizeof keys[0], "%.64s", k);
        }
    }
    sqlite3_finalize(q);
    for (int i = 0; i < n; i++) lineage_key(pv, keys[i], depth + 2);
    return TS_OK;
}

static int cmd_lineage(prov *pv, const store *st, const char *path, ts_err *err) {
    char real[PATH_MAX];
    if (!realpath(path, real)) return ts_fail(err, TS_EINPUT, "lineage: %s does not exist", path);
    char prefix[PATH_MAX + 16], rootreal[PATH_MAX];
    if (!realpath(st->root, rootreal)) return ts_fail(err, TS_EINPUT, "lineage: no store at %s", st->root);
    snprintf(prefix, sizeof prefix, "%s/store/", rootreal);
    if (strncmp(real, prefix, strlen(prefix))) return ts_fail(err, TS_EINPUT, "lineage: %s is not inside the store %s", path, prefix);
    char key[65];
    snprintf(key, sizeof key, "%.64s", real + strlen(prefix));
    printf("%s\n", real);
    return lineage_key(pv, key, 0);
}

/* ---------------------------------------------------------------- gc */

static int keep_has(char (*keep)[65], size_t n, const char *k) {
    for (size_t i = 0; i < n; i++) if (!strncmp(keep[i], k, 64)) return 1;
    return 0;
}

static long long du(const char *dir) {
    fs_list l;
    ts_err e = {0};
    long long total = 0;
    if (fs_walk(dir, &l, &e)) return 0;
    for (size_t i = 0; i < l.n; i++) {
        char f[PATH_MAX];
        struct stat s;
        fs_join(f, sizeof f, dir, l.paths[i]);
        if (stat(f, &s) == 0) total += s.st_size;
    }
    fs_list_free(&l);
    return total;
}

static int cmd_gc(cli *c, registry *reg, store *st, prov *pv, ts_err *err) {
    size_t cap = 4096, n = 0;
    char (*keep)[65] = calloc(cap, sizeof *keep);
    if (!keep) return ts_fail(err, TS_EINTERNAL, "out of memory");
    if (c->nfiles) {
        for (size_t f = 0; f < c->nfiles; f++) {
            pipeline pl;
            int rc = pipeline_load(&pl, reg, c->files[f], NULL, 0, err);
            if (rc) { pipeline_free(&pl); free(keep); return rc; }
            for (size_t i = 0; i < pl.nsteps && n < cap; i++) snprintf(keep[n++], 65, "%s", pl.steps[i].key);
            pipeline_free(&pl);
        }
    } else {
        /* keep, per pipeline, what its latest complete run used (ok, not --only)
         * and everything any later run used: a partial, failed or interrupted run
         * after it must not make the full result look unused */
        sqlite3_stmt *q;
        const char *sql = "SELECT DISTINCT s.key FROM steps s JOIN runs r ON r.id = s.run_id WHERE r.id >= COALESCE("
                          "(SELECT max(c.id) FROM runs c WHERE c.pipeline_name = r.pipeline_name AND c.status = 'ok' AND instr(c.argv, ' --only') = 0), 0)";
        if (sqlite3_prepare_v2(pv->db, sql, -1, &q, NULL) != SQLITE_OK) { free(keep); return ts_fail(err, TS_EINTERNAL, "gc: %s", sqlite3_errmsg(pv->db)); }
        while (sqlite3_step(q) == SQLITE_ROW && n < cap) snprintf(keep[n++], 65, "%s", col(q, 0));
        sqlite3_finalize(q);
    }
    long long freed = 0;
    int removed = 0, failed = 0;
    const char *areas[] = {"store", "work"};
    for (int a = 0; a < 2; a++) {
        char dir[PATH_MAX + 16];
        snprintf(dir, sizeof dir, "%s/%s", st->root, areas[a]);
        DIR *d = opendir(dir);
        if (!d) continue;
        struct dirent *e;
        while ((e = readdir(d))) {
            if (e->d_name[0] == '.' || keep_has(keep, n, e->d_name)) continue;
            char key[65];
            snprintf(key, sizeof key, "%.64s", e->d_name);
            int fd = strlen(e->d_name) == 64 ? store_lock(st, key, err) : -3;
            if (fd == -1) continue; /* in use by a running step */
            char path[PATH_MAX + 96];
            snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
            long long sz = du(path);
            printf("%s %s/%s (%.1f MB)\n", c->dry_run ? "would remove" : "removing", areas[a], e->d_name, (double)sz / 1e6);
            ts_err e2 = {0};
            if (!c->dry_run && fs_rm_rf(path, &e2)) {
                fprintf(stderr, "trishift gc: %s\n", e2.msg);
                failed++;
            } else {
                freed += sz;
                removed++;
            }
            if (fd >= 0) close(fd);
        }
        closedir(d);
    }
    ts_err_clear(err);
    printf("gc: %s %d entr%s, %.1f MB; kept %zu key%s\n", c->dry_run ? "would remove" : "removed", removed, removed == 1 ? "y" : "ies",
           (double)freed / 1e6, n, n == 1 ? "" : "s");
    free(keep);
    if (failed) return ts_fail(err, TS_EINTERNAL, "%d entr%s could not be removed (see above)", failed, failed == 1 ? "y" : "ies");
    return TS_OK;
}

/* ---------------------------------------------------------------- main */

int main(int argc, char **argv) {
    ts_err err = {0};
    cli c;
    memset(&c, 0, sizeof c);
    c.ro.jobs = 0; /* not given: 1 here, or as many as Slurm takes */
    c.ro.threads = 0; /* not given: one thread per step, -j of them */
    c.ro.executor = "local";
    c.store_dir = getenv("TRISHIFT_STORE");
    if (!c.store_dir || !*c.store_dir) c.store_dir = "artifacts";
    int i = 1;
    while (i < argc && argv[i][0] == '-') {
        if (!strcmp(argv[i], "--store") && i + 1 < argc) { c.store_dir = argv[i + 1]; i += 2; }
        else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) { usage(stdout); return 0; }
        else { fprintf(stderr, "trishift: unknown option '%s'\n", argv[i]); usage(stderr); return 2; }
    }
    if (i >= argc) { usage(stderr); return 2; }
    const char *cmd = argv[i];
    if (!strcmp(cmd, "help")) { usage(stdout); return 0; }
    static const char *cmds[] = {"check", "run", "status", "log", "lineage", "gc", "report"};
    int known = 0;
    for (size_t k = 0; k < sizeof cmds / sizeof *cmds; k++) known |= !strcmp(cmd, cmds[k]);
    if (!known) { fprintf(stderr, "trishift: unknown command '%s'\n", cmd); usage(stderr); return 2; }
    int rc = parse_cli(&c, argc, argv, i + 1, &err);
    if (!c.ro.jobs) c.ro.jobs = !strcmp(c.ro.executor, "slurm") ? 256 : 1; /* the cluster's scheduler decides what runs at once */
    if (!c.ro.threads) c.ro.threads = !strcmp(c.ro.executor, "local") ? c.ro.jobs : 1; /* the budget: -j steps at one thread each */
    c.ro.argc = argc;
    c.ro.argv = argv;
    registry reg;
    store st;
    prov pv = {0};
    pipeline pl;
    memset(&pl, 0, sizeof pl);
    int have_reg = 0;
    if (!rc) { rc = registry_init(&reg, &err); have_reg = !rc; }
    int needs_file = !strcmp(cmd, "check") || !strcmp(cmd, "run") || !strcmp(cmd, "status") || !strcmp(cmd, "lineage");
    if (!rc && needs_file && !c.file) rc = ts_fail(&err, TS_EINPUT, "%s needs a %s (see trishift --help)", cmd, strcmp(cmd, "lineage") ? "pipeline file" : "path");
    if (!rc && needs_file && strcmp(cmd, "lineage") && c.nfiles > 1) rc = ts_fail(&err, TS_EINPUT, "%s takes one pipeline file, got %zu", cmd, c.nfiles);
    if (!rc && (!strcmp(cmd, "check") || !strcmp(cmd, "run") || !strcmp(cmd, "status")))
        rc = pipeline_load(&pl, &reg, c.file, c.sets, c.nsets, &err);
    if (!rc && !strcmp(cmd, "check")) {
        pipeline_print(&pl, &reg);
        printf("ok: %s is valid (%zu steps)\n", c.file, pl.nsteps);
    } else if (!rc) {
        /* only run makes a store: the others read one, and a mistyped --store must not create an empty one */
        const char *root = c.store_dir;
        if (strcmp(cmd, "run") && !fs_is_dir(root))
            rc = ts_fail(&err, TS_EINPUT, "no store at %s: nothing has run with it yet (`trishift run` makes it; --store DIR or TRISHIFT_STORE choose another)",
                         root);
        int reads_only = strcmp(cmd, "run") && (strcmp(cmd, "gc") || c.dry_run);
        if (!rc) rc = reads_only ? store_open_read(&st, c.store_dir, &err) : store_open(&st, c.store_dir, &err);
        if (!rc && reads_only) {
            char db[PATH_MAX + 32];
            store_db(&st, db, sizeof db);
            rc = prov_open_read(&pv, db, &err);
        } else if (!rc) {
            rc = open_prov(&st, &reg, &pv, &err);
        }
        if (!rc) {
            if (!strcmp(cmd, "run")) rc = run_pipeline(&pl, &reg, &st, &pv, &c.ro, &err);
            else if (!strcmp(cmd, "status")) rc = cmd_status(&pl, &st, &pv);
            else if (!strcmp(cmd, "log")) rc = cmd_log(&pv, c.file, &err);
            else if (!strcmp(cmd, "report")) rc = cmd_report(&pv, c.file, &err);
            else if (!strcmp(cmd, "lineage")) rc = cmd_lineage(&pv, &st, c.file, &err);
            else if (!strcmp(cmd, "gc")) rc = cmd_gc(&c, &reg, &st, &pv, &err);
        }
    }
    if (rc) fprintf(stderr, "trishift %s: %s\n", cmd, err.msg[0] ? err.msg : "failed");
    prov_close(&pv);
    pipeline_free(&pl);
    if (have_reg) registry_free(&reg);
    return rc == TS_EFAIL ? 1 : rc;
}
