/* executor.h — how steps are started and awaited. The scheduler in run.c
 * talks only to this interface; `local` forks processes on this machine.
 * A cluster executor (Slurm) implements the same four calls. */
#ifndef TS_EXECUTOR_H
#define TS_EXECUTOR_H

#include "core/err.h"

typedef struct {
    char *const *argv;    /* argv[0] is the executable path */
    const char *log_path; /* stdout and stderr are appended here */
    int inherit_fd;       /* an fd the job keeps open (its key lock), or -1 */
    int id;               /* the caller's handle, returned in results */
    const char *name;     /* the step's name (a cluster job's label) */
    const char *key;      /* the step's cache key: a cluster job is found again by it */
    int cpus;             /* resources: cpus per task */
    const char *mem;      /* "16G", or NULL */
    const char *time;     /* "2:00:00", or NULL */
    int gpus;
    /* a share of a sharded step: the shares of one step go to the cluster as
     * one job array of this name, task `array_index` being this share */
    const char *array_name;
    int array_index;
} job_spec;

typedef struct {
    int id;
    int exit_code;        /* -1 when killed by a signal */
    int signal;
    double wall_s, cpu_s;
    long peak_rss_kb;     /* -1: unknown */
    char job[32];         /* the cluster's job id ("" for local processes) */
    char node[64];        /* where it ran */
} job_result;

/* Called for every complete line a job prints. */
typedef void (*job_line_fn)(void *ctx, int id, const char *line);

typedef struct executor executor;
struct executor {
    const char *name;
    int (*start)(executor *ex, const job_spec *job, ts_err *err);
    /* Waits up to timeout_s for output or an exit; returns 1 with *res filled
     * when a job ended, 0 otherwise. */
    int (*poll)(executor *ex, double timeout_s, job_result *res, job_line_fn on_line, void *ctx);
    int (*running)(const executor *ex);
    void (*signal_all)(executor *ex, int sig);
    void (*destroy)(executor *ex);
    /* Optional: takes over a job an earlier runner left running (or finished)
     * for job->key; returns 1 and fills job_id when there is one, 0 otherwise. */
    int (*adopt)(executor *ex, const job_spec *job, char *job_id, size_t cap);
    /* Optional: starts n jobs as one group (a Slurm job array, task
     * jobs[k].array_index each); without it, each is started alone. */
    int (*start_array)(executor *ex, const job_spec *jobs, int n, ts_err *err);
    /* Optional: the cluster's id of a started job (for provenance). */
    const char *(*job_id)(executor *ex, int id);
};

typedef struct {
    const char *partition, *account;
    char **opts;          /* --slurm-opt K=V: extra sbatch options */
    size_t nopts;
    double poll_s;        /* between squeue calls */
} slurm_options;

executor *executor_local_new(void);
executor *executor_slurm_new(const slurm_options *o, ts_err *err);
executor *executor_by_name(const char *name, const slurm_options *so, ts_err *err);

#endif
