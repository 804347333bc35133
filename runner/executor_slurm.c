/* The Slurm executor: each step the scheduler starts becomes one batch job
 * running the same stage command line the local executor runs; its output
 * goes to the step's log on the shared store, which this side tails for
 * progress lines. States come from squeue, the finished job's exit code,
 * run time and node from `scontrol show job` (the controller keeps them for
 * MinJobAge; no accounting database is needed). A job is named after its
 * step's key, so a runner started after one that died finds the job again
 * (adopt) instead of running the step twice. Every Slurm command runs under
 * a timeout. */
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/progress.h"
#include "executor.h"

enum { MAX_JOBS = 256, LINE_MAX_LEN = 8192, CMD_TIMEOUT_S = 30 };

typedef struct {
    int used, id;
    char job[32], log[4096];
    long long off;        /* how much of the log was read */
    char line[LINE_MAX_LEN];
    size_t nline;
    double t0;
} slurm_job;

typedef struct {
    executor base;
    slurm_options o;
    slurm_job jobs[MAX_JOBS];
    int n;
    double last_query;
} slurm_exec;

/* Runs argv under `timeout`, stdout into out (NUL-terminated); returns the exit status or -1. */
static int run_capture_t(char *const *argv, char *out, size_t cap, int timeout_s) {
    int pfd[2];
    if (pipe(pfd)) return -1;
    pid_t pid = fork();
    if (pid < 0) { close(pfd[0]), close(pfd[1]); return -1; }
    if (pid == 0) {
        dup2(pfd[1], STDOUT_FILENO);
        int devnull = open("/dev/null", O_RDWR);
        if (devnull >= 0) dup2(devnull, STDIN_FILENO);
        close(pfd[0]), close(pfd[1]);
        char *targv[64];
        int k = 0;
        targv[k++] = "timeout";
        char t[16];
        snprintf(t, sizeof t, "%d", timeout_s);
        targv[k++] = t;
        for (int i = 0; argv[i] && k < 63; i++) targv[k++] = argv[i];
        targv[k] = NULL;
        execvp("timeout", targv);
        _exit(127);
    }
    close(pfd[1]);
    size_t n = 0;
    ssize_t r;
    while ((r = read(pfd[0], out + n, cap - 1 - n)) > 0 || (r < 0 && errno == EINTR))
        if (r > 0) n += (size_t)r;
    out[n] = 0;
    close(pfd[0]);
    int st;
    while (waitpid(pid, &st, 0) < 0 && errno == EINTR) {}
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

/* single-quoted for sh */
static int run_capture(char *const *argv, char *out, size_t cap) { return run_capture_t(argv, out, cap, CMD_TIMEOUT_S); }

static void shell_quote(FILE *f, const char *s) {
    fputc('\'', f);
    for (; *s; s++) {
        if (*s == '\'') fputs("'\\''", f);
        else fputc(*s, f);
    }
    fputc('\'', f);
}

static void job_name(const job_spec *job, char *out, size_t cap) {
    if (job->array_name) snprintf(out, cap, "%s", job->array_name);
    else snprintf(out, cap, "ts-%s", job->key ? job->key : "step");
}

static slurm_job *free_slot(slurm_exec *X) {
    for (int i = 0; i < MAX_JOBS; i++)
        if (!X->jobs[i].used) return &X->jobs[i];
    return NULL;
}

static void track(slurm_exec *X, slurm_job *j, const job_spec *job, const char *id) {
    memset(j, 0, sizeof *j);
    j->used = 1;
    j->id = job->id;
    snprintf(j->job, sizeof j->job, "%s", id);
    snprintf(j->log, sizeof j->log, "%s", job->log_path);
    struct stat st;
    j->off = stat(job->log_path, &st) == 0 ? (long long)st.st_size : 0;
    j->t0 = ts_now();
    X->n++;
}

static void script_header(FILE *f, const job_spec *job) {
    char name[200];
    job_name(job, name, sizeof name);
    fprintf(f, "#SBATCH --job-name=%s\n#SBATCH --output=/dev/null\n#SBATCH --ntasks=1\n#SBATCH --cpus-per-task=%d\n", name, job->cpus > 0 ? job->cpus : 1);
    if (job->mem) fprintf(f, "#SBATCH --mem=%s\n", job->mem);
    if (job->time) fprintf(f, "#SBATCH --time=%s\n", job->time);
    if (job->gpus > 0) fprintf(f, "#SBATCH --gpus=%d\n", job->gpus);
}

/* the stage's command line, its output appended to the step's log */
static void exec_line(FILE *f, const job_spec *job) {
    fputs("exec", f);
    for (int i = 0; job->argv[i]; i++) fputc(' ', f), shell_quote(f, job->argv[i]);
    fputs(" >>", f);
    shell_quote(f, job->log_path);
    fputs(" 2>&1 </dev/null\n", f);
}

static int close_script(FILE *f, const char *path, ts_err *err) {
    int bad = ferror(f);
    if (fclose(f) || bad) return ts_fail(err, TS_EINTERNAL, "%s: cannot write the batch script", path);
    return TS_OK;
}

/* The batch script of one step. */
static int write_script(const job_spec *job, char *path, size_t cap, ts_err *err) {
    snprintf(path, cap, "%s.sbatch", job->log_path);
    FILE *f = fopen(path, "w");
    if (!f) return ts_fail(err, TS_EINTERNAL, "%s: cannot write the batch script: %s", path, strerror(errno));
    fprintf(f, "#!/bin/sh\n# step %s, written by trishift\n", job->name ? job->name : "?");
    script_header(f, job);
    exec_line(f, job);
    return close_script(f, path, err);
}

/* The batch script of a job array: task I runs share I's command line. */
static int write_array_script(const job_spec *jobs, int n, char *path, size_t cap, ts_err *err) {
    snprintf(path, cap, "%s.array.sbatch", jobs[0].log_path);
    FILE *f = fopen(path, "w");
    if (!f) return ts_fail(err, TS_EINTERNAL, "%s: cannot write the batch script: %s", path, strerror(errno));
    fprintf(f, "#!/bin/sh\n# %d shares of a sharded step, written by trishift\n", n);
    script_header(f, &jobs[0]);
    fputs("#SBATCH --array=", f);
    for (int k = 0; k < n; k++) fprintf(f, "%s%d", k ? "," : "", jobs[k].array_index);
    fputs("\ncase \"$SLURM_ARRAY_TASK_ID\" in\n", f);
    for (int k = 0; k < n; k++) {
        fprintf(f, "%d) ", jobs[k].array_index);
        exec_line(f, &jobs[k]);
        fputs(";;\n", f);
    }
    fputs("esac\necho \"no share $SLURM_ARRAY_TASK_ID in this array\" >&2\nexit 3\n", f);
    return close_script(f, path, err);
}

/* sbatch SCRIPT; the job's id into id */
static int submit(slurm_exec *X, const char *script, const char *what, char *id, size_t idcap, ts_err *err) {
    char *argv[80], part[300], acct[300];
    int k = 0;
    argv[k++] = "sbatch";
    argv[k++] = "--parsable";
    if (X->o.partition) snprintf(part, sizeof part, "--partition=%s", X->o.partition), argv[k++] = part;
    if (X->o.account) snprintf(acct, sizeof acct, "--account=%s", X->o.account), argv[k++] = acct;
    char opt[32][300];
    for (size_t i = 0; i < X->o.nopts && i < 32; i++) {
        snprintf(opt[i], sizeof opt[i], "--%s", X->o.opts[i]);
        argv[k++] = opt[i];
    }
    argv[k++] = (char *)script;
    argv[k] = NULL;
    char out[512];
    int st = run_capture(argv, out, sizeof out);
    char *semi = strchr(out, ';'); /* "id;cluster" */
    if (semi) *semi = 0;
    char *nl = strchr(out, '\n');
    if (nl) *nl = 0;
    if (st != 0 || !out[0])
        return ts_fail(err, TS_EINTERNAL, "sbatch failed for %s (exit %d%s): is Slurm reachable (sinfo), and the store on a filesystem every node sees?",
                       what, st, st == 124 ? ", timed out" : "");
    snprintf(id, idcap, "%s", out);
    return TS_OK;
}

static int slurm_start(executor *ex, const job_spec *job, ts_err *err) {
    slurm_exec *X = (slurm_exec *)ex;
    slurm_job *j = free_slot(X);
    if (!j) return ts_fail(err, TS_EINTERNAL, "too many jobs at once");
    char script[4200], id[64], what[300];
    int rc = write_script(job, script, sizeof script, err);
    snprintf(what, sizeof what, "step %s", job->name ? job->name : "?");
    if (!rc) rc = submit(X, script, what, id, sizeof id, err);
    if (!rc) track(X, j, job, id);
    return rc;
}

/* one job array; its tasks are tracked as ARRAYID_I, the shares' own ids */
static int slurm_start_array(executor *ex, const job_spec *jobs, int n, ts_err *err) {
    slurm_exec *X = (slurm_exec *)ex;
    int free_slots = 0;
    for (int i = 0; i < MAX_JOBS; i++) free_slots += !X->jobs[i].used;
    if (free_slots < n) return ts_fail(err, TS_EINTERNAL, "too many jobs at once");
    char script[4200], id[64], what[300];
    int rc = write_array_script(jobs, n, script, sizeof script, err);
    snprintf(what, sizeof what, "the %d shares of %s", n, jobs[0].name ? jobs[0].name : "?");
    if (!rc) rc = submit(X, script, what, id, sizeof id, err);
    for (int k = 0; k < n && !rc; k++) {
        char task[80];
        snprintf(task, sizeof task, "%s_%d", id, jobs[k].array_index);
        track(X, free_slot(X), &jobs[k], task);
    }
    return rc;
}

/* state of each tracked job: squeue for live ones; a job squeue no longer lists (or lists as done) is finished */
static void tail_log(slurm_job *j, job_line_fn fn, void *ctx) {
    int fd = open(j->log, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return;
    if (lseek(fd, (off_t)j->off, SEEK_SET) < 0) { close(fd); return; }
    char buf[8192];
    ssize_t n;
    while ((n = read(fd, buf, sizeof buf)) > 0) {
        j->off += n;
        for (ssize_t i = 0; i < n; i++) {
            char c = buf[i];
            if (c == '\n' || c == '\r') {
                if (j->nline) {
                    j->line[j->nline] = 0;
                    if (fn) fn(ctx, j->id, j->line);
                    j->nline = 0;
                }
                continue;
            }
            if (j->nline + 1 < LINE_MAX_LEN) j->line[j->nline++] = c;
        }
    }
    close(fd);
}

static int field(const char *text, const char *key, char *out, size_t cap) {
    const char *p = text;
    size_t L = strlen(key);
    while ((p = strstr(p, key))) {
        if ((p == text || p[-1] == ' ' || p[-1] == '\n') && p[L] == '=') {
            p += L + 1;
            size_t k = 0;
            while (*p && *p != ' ' && *p != '\n' && k + 1 < cap) out[k++] = *p++;
            out[k] = 0;
            return 1;
        }
        p += L;
    }
    out[0] = 0;
    return 0;
}

static double hms(const char *s) { /* [D-]HH:MM:SS */
    int d = 0, h = 0, m = 0, sec = 0;
    if (strchr(s, '-')) sscanf(s, "%d-%d:%d:%d", &d, &h, &m, &sec);
    else sscanf(s, "%d:%d:%d", &h, &m, &sec);
    return ((d * 24.0 + h) * 60 + m) * 60 + sec;
}

/* 1 with res filled when the job has finished */
static int finished(slurm_job *j, job_result *res) {
    char *argv[] = {"scontrol", "-o", "show", "job", j->job, NULL};
    char out[8192];
    int st = run_capture(argv, out, sizeof out);
    char state[64], code[64], runtime[64], node[128];
    if (st != 0 || !field(out, "JobState", state, sizeof state)) return 0; /* unknown now: ask again at the next poll */
    static const char *done[] = {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY", "PREEMPTED", "BOOT_FAIL", "DEADLINE"};
    int is_done = 0;
    for (size_t k = 0; k < sizeof done / sizeof *done; k++) is_done |= !strcmp(state, done[k]);
    if (!is_done) return 0;
    field(out, "ExitCode", code, sizeof code);
    field(out, "RunTime", runtime, sizeof runtime);
    field(out, "NodeList", node, sizeof node);
    memset(res, 0, sizeof *res);
    res->id = j->id;
    int ec = 0, sig = 0;
    sscanf(code, "%d:%d", &ec, &sig);
    res->exit_code = sig ? -1 : ec;
    res->signal = sig;
    if (!strcmp(state, "CANCELLED") && !ec && !sig) res->exit_code = -1, res->signal = SIGTERM;
    if (!strcmp(state, "TIMEOUT") || !strcmp(state, "NODE_FAIL") || !strcmp(state, "OUT_OF_MEMORY")) {
        if (!res->exit_code) res->exit_code = -1, res->signal = SIGKILL;
    }
    res->wall_s = hms(runtime);
    res->cpu_s = -1;
    res->peak_rss_kb = -1;
    snprintf(res->job, sizeof res->job, "%s", j->job);
    snprintf(res->node, sizeof res->node, "%s", node);
    return 1;
}

static int slurm_poll(executor *ex, double timeout_s, job_result *res, job_line_fn fn, void *ctx) {
    slurm_exec *X = (slurm_exec *)ex;
    double until = ts_now() + timeout_s;
    for (;;) {
        for (int i = 0; i < MAX_JOBS; i++)
            if (X->jobs[i].used) tail_log(&X->jobs[i], fn, ctx);
        if (ts_now() - X->last_query >= X->o.poll_s) {
            X->last_query = ts_now();
            for (int i = 0; i < MAX_JOBS; i++) {
                slurm_job *j = &X->jobs[i];
                if (!j->used || !finished(j, res)) continue;
                tail_log(j, fn, ctx); /* what it wrote last */
                if (j->nline && fn) { j->line[j->nline] = 0; fn(ctx, j->id, j->line); }
                j->used = 0;
                X->n--;
                return 1;
            }
        }
        double left = until - ts_now();
        if (left <= 0) return 0;
        struct timespec ts = {0, (long)(1e9 * (left < 0.2 ? left : 0.2))};
        nanosleep(&ts, NULL);
    }
}

static int slurm_running(const executor *ex) { return ((const slurm_exec *)ex)->n; }

/* SIGTERM first to the batch step (the stage checkpoints and exits 75) */
static void slurm_signal_all(executor *ex, int sig) {
    slurm_exec *X = (slurm_exec *)ex;
    char s[16];
    snprintf(s, sizeof s, "--signal=%s", sig == SIGKILL ? "KILL" : sig == SIGINT ? "INT" : "TERM");
    for (int i = 0; i < MAX_JOBS; i++) {
        if (!X->jobs[i].used) continue;
        char *argv[] = {"scancel", "--full", s, X->jobs[i].job, NULL};
        char out[256];
        run_capture(argv, out, sizeof out);
    }
}

static int slurm_adopt(executor *ex, const job_spec *job, char *job_id, size_t cap) {
    slurm_exec *X = (slurm_exec *)ex;
    char name[128], out[4096];
    job_name(job, name, sizeof name);
    /* jobs of this key the controller still knows, finished ones too */
    /* -r: an array's tasks one per line, ARRAYID_I */
    char *argv[] = {"squeue", "-h", "-r", "--states=all", "-n", name, "-o", "%i %T", NULL};
    if (run_capture(argv, out, sizeof out) != 0) return 0;
    char best[32] = "", suffix[32];
    snprintf(suffix, sizeof suffix, "_%d", job->array_index);
    for (char *sv = NULL, *ln = strtok_r(out, "\n", &sv); ln; ln = strtok_r(NULL, "\n", &sv)) {
        char id[32], state[64];
        if (sscanf(ln, "%31s %63s", id, state) != 2) continue;
        size_t L = strlen(id), ls = strlen(suffix);
        if (job->array_name && (L <= ls || strcmp(id + L - ls, suffix))) continue; /* another share's task */
        /* a live job, or one that completed but was never published */
        if (!strcmp(state, "PENDING") || !strcmp(state, "RUNNING") || !strcmp(state, "CONFIGURING") || !strcmp(state, "COMPLETING") ||
            !strcmp(state, "COMPLETED"))
            snprintf(best, sizeof best, "%s", id); /* the newest last */
    }
    if (!best[0]) return 0;
    slurm_job *j = free_slot(X);
    if (!j) return 0;
    track(X, j, job, best);
    j->off = 0; /* read its log from the start of this attempt: lines already shown are shown again */
    snprintf(job_id, cap, "%s", best);
    return 1;
}

static const char *slurm_job_id(executor *ex, int id) {
    slurm_exec *X = (slurm_exec *)ex;
    for (int i = 0; i < MAX_JOBS; i++)
        if (X->jobs[i].used && X->jobs[i].id == id) return X->jobs[i].job;
    return NULL;
}

static void slurm_destroy(executor *ex) { free(ex); }

executor *executor_slurm_new(const slurm_options *o, ts_err *err) {
    char *argv[] = {"sinfo", "-h", "-o", "%P", NULL};
    char out[1024];
    int st = run_capture_t(argv, out, sizeof out, 10); /* sinfo retries an unreachable controller for a minute */
    if (st != 0)
        return ts_fail(err, TS_EINPUT, "--executor slurm: sinfo %s (exit %d): no Slurm controller is reachable from here",
                       st == 127 ? "is not installed" : st == 124 ? "timed out" : "failed", st),
               NULL;
    slurm_exec *X = calloc(1, sizeof *X);
    if (!X) return ts_fail(err, TS_EINTERNAL, "out of memory"), NULL;
    if (o) X->o = *o;
    if (X->o.poll_s <= 0) X->o.poll_s = 1.0;
    X->base.name = "slurm";
    X->base.start = slurm_start;
    X->base.poll = slurm_poll;
    X->base.running = slurm_running;
    X->base.signal_all = slurm_signal_all;
    X->base.destroy = slurm_destroy;
    X->base.adopt = slurm_adopt;
    X->base.start_array = slurm_start_array;
    X->base.job_id = slurm_job_id;
    return &X->base;
}
