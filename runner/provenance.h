/* provenance.h — the SQLite record of runs and steps (schemas/provenance.sql),
 * in WAL mode with a busy timeout so that concurrent runners share it. */
#ifndef TS_PROVENANCE_H
#define TS_PROVENANCE_H

#include <sqlite3.h>

#include "core/err.h"
#include "pipeline.h"

typedef struct {
    sqlite3 *db;
    char path[PATH_MAX];
} prov;

int prov_open(prov *p, const char *db_path, const char *schema_sql_path, ts_err *err);
/* For the commands that only read (status, log, report, lineage, gc
 * --dry-run): no schema, no pragmas; on a store this process cannot write
 * (a read-only mount, another user's store) the database is opened
 * immutable, which needs no -wal or -shm file. */
int prov_open_read(prov *p, const char *db_path, ts_err *err);
void prov_close(prov *p);
/* Marks runs whose runner process is gone as killed (and their running steps). */
void prov_reap(prov *p);
/* 1 when the runner of a run recorded on this host (host, pid) no longer
 * exists; a run on another host is never judged from here */
int prov_runner_gone(const char *host, long long pid);
/* the status to show: "killed" for a run still marked running whose runner
 * is gone (a reader does not reap; the next run does) */
const char *prov_run_status(const char *status, const char *host, long long pid);
long long prov_run_begin(prov *p, const pipeline *pl, int argc, char **argv, ts_err *err);
void prov_run_end(prov *p, long long run, const char *status);

typedef struct {
    const char *status, *reason, *log_path, *store_path;
    int exit_code;           /* -1: none */
    double wall_s, cpu_s;
    long peak_rss_kb;
} step_outcome;

long long prov_step_begin(prov *p, long long run, const pipeline *pl, const step_def *st, const char *status, const char *store_root, ts_err *err);
void prov_step_end(prov *p, long long step, const step_outcome *o);
/* The step's job: recorded when it starts (node NULL), completed with the node at the end. */
void prov_step_job(prov *p, long long step, const char *executor, const char *job_id);
/* the --threads the step's process got (its share of the run's budget) */
void prov_step_threads(prov *p, long long step, int threads);
void prov_step_job_end(prov *p, long long step, const char *node);
/* Reads the flat `name: value` lines of a metrics.yaml into step_metrics. */
void prov_step_metrics(prov *p, long long step, const char *metrics_path);
/* UTC now as ISO-8601. */
void prov_now(char out[32]);

/* Why a step is not cached, from the last record of the same step name in
 * this pipeline: which params, inputs or binary changed. */
void explain_stale(prov *pv, const pipeline *pl, const step_def *st, char *out, size_t cap);

#endif
