-- The record of every run (artifacts/provenance.db). The runner applies this
-- file at every start; every statement is idempotent. Times are UTC ISO-8601.
CREATE TABLE IF NOT EXISTS runs (
    id              INTEGER PRIMARY KEY,
    pipeline        TEXT NOT NULL,      -- the pipeline file as given
    pipeline_name   TEXT NOT NULL,      -- its `pipeline:` name
    pipeline_sha256 TEXT NOT NULL,
    argv            TEXT NOT NULL,
    host            TEXT NOT NULL,
    pid             INTEGER NOT NULL,
    git_commit      TEXT,
    started_at      TEXT NOT NULL,
    ended_at        TEXT,
    status          TEXT NOT NULL       -- running | ok | failed | interrupted | killed
);

CREATE TABLE IF NOT EXISTS steps (
    id             INTEGER PRIMARY KEY,
    run_id         INTEGER NOT NULL REFERENCES runs(id),
    name           TEXT NOT NULL,
    stage          TEXT NOT NULL,
    key            TEXT NOT NULL,
    schema_version INTEGER NOT NULL,
    exe_sha256     TEXT NOT NULL,
    status         TEXT NOT NULL,      -- running | cached | ran | resumed | failed | interrupted | killed | skipped
    reason         TEXT,               -- why it ran (new key, rebuilt after corruption, forced) or failed
    started_at     TEXT,
    ended_at       TEXT,
    exit_code      INTEGER,
    wall_s         REAL,
    cpu_s          REAL,
    peak_rss_kb    INTEGER,
    log_path       TEXT,
    store_path     TEXT
);
CREATE INDEX IF NOT EXISTS steps_by_key ON steps(key);
CREATE INDEX IF NOT EXISTS steps_by_run ON steps(run_id);

CREATE TABLE IF NOT EXISTS step_inputs (
    step_id INTEGER NOT NULL REFERENCES steps(id),
    name    TEXT NOT NULL,              -- the stage's input name
    ref     TEXT NOT NULL,              -- STEP.OUTPUT or sources.NAME
    key     TEXT NOT NULL,              -- producing key/output, or source:<digest>
    path    TEXT NOT NULL               -- what the stage was given
);
CREATE INDEX IF NOT EXISTS step_inputs_by_step ON step_inputs(step_id);

CREATE TABLE IF NOT EXISTS step_params (
    step_id INTEGER NOT NULL REFERENCES steps(id),
    name    TEXT NOT NULL,
    value   TEXT NOT NULL               -- canonical, defaults applied
);
CREATE INDEX IF NOT EXISTS step_params_by_step ON step_params(step_id);

CREATE TABLE IF NOT EXISTS step_metrics (
    step_id INTEGER NOT NULL REFERENCES steps(id),
    name    TEXT NOT NULL,
    value   TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS step_metrics_by_step ON step_metrics(step_id);

-- Where each step's process ran: the executor, the cluster's job id (recorded
-- when the job starts, so a runner started after a dead one finds it), the node.
CREATE TABLE IF NOT EXISTS step_jobs (
    step_id  INTEGER NOT NULL REFERENCES steps(id),
    executor TEXT NOT NULL,             -- local | slurm
    job_id   TEXT,                      -- Slurm's job id; NULL for a local process
    node     TEXT                       -- the host or node; NULL until the job ended
);
CREATE INDEX IF NOT EXISTS step_jobs_by_step ON step_jobs(step_id);

-- The threads each step's process was given (--threads: its share of the
-- run's budget, or its resources: {cpus}); one row per start.
CREATE TABLE IF NOT EXISTS step_resources (
    step_id INTEGER NOT NULL REFERENCES steps(id),
    threads INTEGER NOT NULL
);
CREATE INDEX IF NOT EXISTS step_resources_by_step ON step_resources(step_id);
