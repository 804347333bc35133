/* The local executor: fork + exec, output through a pipe into the step's log,
 * wait4() for exit status, CPU time and peak RSS. A job dies with its runner
 * (PR_SET_PDEATHSIG delivers SIGTERM, so a stage can checkpoint and exit 75),
 * and it keeps its key lock open so no other runner takes the key before it
 * has really gone. */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <unistd.h>

#include "core/progress.h"
#include "executor.h"

enum { MAX_JOBS = 256, LINE_MAX_LEN = 8192 };

typedef struct {
    int used;
    pid_t pid;
    int id;
    int out_fd;   /* read end of the job's output pipe, -1 once closed */
    int log_fd;
    double t0;
    char line[LINE_MAX_LEN];
    size_t nline;
} local_job;

typedef struct {
    executor base;
    local_job jobs[MAX_JOBS];
    int n;
} local_exec;

static int local_start(executor *ex, const job_spec *job, ts_err *err) {
    local_exec *L = (local_exec *)ex;
    int slot = -1;
    for (int i = 0; i < MAX_JOBS; i++) if (!L->jobs[i].used) { slot = i; break; }
    if (slot < 0) return ts_fail(err, TS_EINTERNAL, "too many jobs at once");
    int logfd = open(job->log_path, O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0666);
    if (logfd < 0) return ts_fail(err, TS_EINTERNAL, "%s: cannot open log: %s", job->log_path, strerror(errno));
    int pfd[2];
    if (pipe2(pfd, O_CLOEXEC) != 0) { close(logfd); return ts_fail(err, TS_EINTERNAL, "pipe: %s", strerror(errno)); }
    pid_t parent = getpid();
    pid_t pid = fork();
    if (pid < 0) { close(logfd); close(pfd[0]); close(pfd[1]); return ts_fail(err, TS_EINTERNAL, "fork: %s", strerror(errno)); }
    if (pid == 0) {
        prctl(PR_SET_PDEATHSIG, SIGTERM);
        if (getppid() != parent) _exit(75); /* the runner died before we got here */
        setpgid(0, 0);
        dup2(pfd[1], STDOUT_FILENO);
        dup2(pfd[1], STDERR_FILENO);
        int devnull = open("/dev/null", O_RDONLY);
        if (devnull >= 0) dup2(devnull, STDIN_FILENO);
        if (job->inherit_fd >= 0) {
            int fl = fcntl(job->inherit_fd, F_GETFD);
            fcntl(job->inherit_fd, F_SETFD, fl & ~FD_CLOEXEC);
        }
        signal(SIGINT, SIG_DFL);
        signal(SIGTERM, SIG_DFL);
        execv(job->argv[0], job->argv);
        fprintf(stderr, "cannot run %s: %s\n", job->argv[0], strerror(errno));
        _exit(127);
    }
    close(pfd[1]);
    local_job *j = &L->jobs[slot];
    memset(j, 0, sizeof *j);
    j->used = 1;
    j->pid = pid;
    j->id = job->id;
    j->out_fd = pfd[0];
    j->log_fd = logfd;
    j->t0 = ts_now();
    L->n++;
    return TS_OK;
}

static void flush_line(local_job *j, job_line_fn fn, void *ctx) {
    j->line[j->nline] = 0;
    if (fn) fn(ctx, j->id, j->line);
    j->nline = 0;
}

static void drain(local_job *j, job_line_fn fn, void *ctx) {
    char buf[4096];
    ssize_t n = read(j->out_fd, buf, sizeof buf);
    if (n <= 0) {
        if (n < 0 && errno == EINTR) return;
        if (j->nline) flush_line(j, fn, ctx);
        close(j->out_fd);
        j->out_fd = -1;
        return;
    }
    ssize_t w = write(j->log_fd, buf, (size_t)n);
    (void)w;
    for (ssize_t i = 0; i < n; i++) {
        char c = buf[i];
        if (c == '\n' || c == '\r') { if (j->nline) flush_line(j, fn, ctx); continue; }
        if (j->nline + 1 < LINE_MAX_LEN) j->line[j->nline++] = c;
    }
}

static int local_poll(executor *ex, double timeout_s, job_result *res, job_line_fn fn, void *ctx) {
    local_exec *L = (local_exec *)ex;
    double until = ts_now() + timeout_s;
    for (;;) {
        /* a job has ended once it exited and its output is fully read */
        for (int i = 0; i < MAX_JOBS; i++) {
            local_job *j = &L->jobs[i];
            if (!j->used || j->out_fd >= 0) continue;
            int status;
            struct rusage ru;
            pid_t r = wait4(j->pid, &status, 0, &ru);
            if (r != j->pid) continue;
            memset(res, 0, sizeof *res);
            res->id = j->id;
            gethostname(res->node, sizeof res->node - 1);
            res->wall_s = ts_now() - j->t0;
            res->cpu_s = (double)ru.ru_utime.tv_sec + 1e-6 * (double)ru.ru_utime.tv_usec + (double)ru.ru_stime.tv_sec + 1e-6 * (double)ru.ru_stime.tv_usec;
            res->peak_rss_kb = ru.ru_maxrss;
            if (WIFEXITED(status)) res->exit_code = WEXITSTATUS(status);
            else { res->exit_code = -1; res->signal = WIFSIGNALED(status) ? WTERMSIG(status) : 0; }
            close(j->log_fd);
            j->used = 0;
            L->n--;
            return 1;
        }
        struct pollfd fds[MAX_JOBS];
        int map[MAX_JOBS], nf = 0;
        for (int i = 0; i < MAX_JOBS; i++)
            if (L->jobs[i].used && L->jobs[i].out_fd >= 0) {
                fds[nf].fd = L->jobs[i].out_fd;
                fds[nf].events = POLLIN;
                map[nf++] = i;
            }
        double left = until - ts_now();
        if (left <= 0 || nf == 0) return 0;
        int r = poll(fds, (nfds_t)nf, (int)(left * 1000) + 1);
        if (r < 0 && errno != EINTR) return 0;
        for (int k = 0; r > 0 && k < nf; k++)
            if (fds[k].revents) drain(&L->jobs[map[k]], fn, ctx);
    }
}

static int local_running(const executor *ex) { return ((const local_exec *)ex)->n; }

static void local_signal_all(executor *ex, int sig) {
    local_exec *L = (local_exec *)ex;
    for (int i = 0; i < MAX_JOBS; i++)
        if (L->jobs[i].used) kill(L->jobs[i].pid, sig);
}

static void local_destroy(executor *ex) { free(ex); }

executor *executor_local_new(void) {
    local_exec *L = calloc(1, sizeof *L);
    if (!L) return NULL;
    L->base.name = "local";
    L->base.start = local_start;
    L->base.poll = local_poll;
    L->base.running = local_running;
    L->base.signal_all = local_signal_all;
    L->base.destroy = local_destroy;
    return &L->base;
}

executor *executor_by_name(const char *name, const slurm_options *so, ts_err *err) {
    if (!strcmp(name, "local")) {
        executor *e = executor_local_new();
        if (!e) ts_fail(err, TS_EINTERNAL, "out of memory");
        return e;
    }
    if (!strcmp(name, "slurm")) return executor_slurm_new(so, err);
    return ts_fail(err, TS_EINPUT, "--executor: unknown executor '%s' (local, slurm)", name), NULL;
}
