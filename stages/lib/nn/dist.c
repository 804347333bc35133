#include "nn/dist.h"

#include <errno.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#ifdef TS_WITH_MPI
#include <mpi.h>
#endif

int dist_available(void) {
#ifdef TS_WITH_MPI
    return 1;
#else
    return 0;
#endif
}

int dist_launched(void) { return getenv("OMPI_COMM_WORLD_SIZE") != NULL || getenv("PMI_SIZE") != NULL; }

int dist_init(ts_dist *d, ts_err *err) {
    memset(d, 0, sizeof *d);
    d->size = 1;
    if (!dist_launched()) return TS_OK;
#ifdef TS_WITH_MPI
    int provided = 0;
    if (MPI_Init_thread(NULL, NULL, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS) return ts_fail(err, TS_EINTERNAL, "MPI_Init failed");
    d->mpi = 1;
    MPI_Comm_rank(MPI_COMM_WORLD, &d->rank);
    MPI_Comm_size(MPI_COMM_WORLD, &d->size);
    return TS_OK;
#else
    return ts_fail(err, TS_EINPUT, "started by mpirun, but this build has no MPI (build with MPI=1 and libopenmpi-dev)");
#endif
}

int dist_start(stage_ctx *S, ts_dist *d, ts_err *err) {
    memset(d, 0, sizeof *d);
    d->size = 1;
    if (S->ranks > 1 && !dist_available())
        return ts_fail(err, TS_EINPUT, "--ranks %d: this build has no MPI (build with MPI=1 and Debian's libopenmpi-dev)", S->ranks);
    if (S->ranks > 1 && !dist_launched()) {
        char np[16];
        snprintf(np, sizeof np, "%d", S->ranks);
        char **av = calloc((size_t)S->argc + 16, sizeof *av);
        if (!av) return ts_fail(err, TS_EINTERNAL, "out of memory");
        int k = 0;
        const char *pre[] = {"mpirun", "--allow-run-as-root", "--oversubscribe", "--bind-to", "none", "-np", np};
        for (size_t i = 0; i < sizeof pre / sizeof *pre; i++) av[k++] = (char *)pre[i];
        char self[4096];
        ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
        if (n > 0) self[n] = 0;
        av[k++] = n > 0 ? self : S->argv[0];
        for (int i = 1; i < S->argc; i++) av[k++] = S->argv[i];
        av[k] = NULL;
        sigset_t all;
        sigemptyset(&all);
        sigaddset(&all, SIGINT);
        sigaddset(&all, SIGTERM);
        pthread_sigmask(SIG_UNBLOCK, &all, NULL); /* mpirun must see them, to pass them on to the ranks */
        fflush(NULL);
        execvp("mpirun", av);
        free(av);
        return ts_fail(err, TS_EINTERNAL, "--ranks %d: cannot start mpirun (%s; install Debian's openmpi-bin)", S->ranks, strerror(errno));
    }
    int rc = dist_init(d, err);
    if (rc) return rc;
    if (d->mpi && d->size != S->ranks)
        return ts_fail(err, TS_EINPUT, "started as %d MPI ranks, but --ranks says %d", d->size, S->ranks);
    if (d->rank > 0) {
        S->progress = PROG_NONE;
        S->metrics_path = NULL;
    }
    return TS_OK;
}

void dist_finish(ts_dist *d, int rc) {
#ifdef TS_WITH_MPI
    if (!d->mpi) return;
    if (rc && d->size > 1) MPI_Abort(MPI_COMM_WORLD, rc);
    MPI_Finalize();
    d->mpi = 0;
#else
    (void)d, (void)rc;
#endif
}

int dist_sum(const ts_dist *d, float *buf, size_t n, ts_err *err) {
    if (d->size <= 1) return TS_OK;
#ifdef TS_WITH_MPI
    /* gathered to rank 0 and added there in rank order, then sent back: the
     * same bytes on every rank whatever MPI's reduction algorithm would do */
    const size_t chunk = (size_t)1 << 24;
    float *all = d->rank == 0 ? malloc(chunk * (size_t)d->size * sizeof *all) : NULL;
    if (d->rank == 0 && !all) return ts_fail(err, TS_EINTERNAL, "out of memory for the gradient sum");
    for (size_t off = 0; off < n; off += chunk) {
        int m = (int)(n - off < chunk ? n - off : chunk);
        MPI_Gather(buf + off, m, MPI_FLOAT, all, m, MPI_FLOAT, 0, MPI_COMM_WORLD);
        if (d->rank == 0)
            for (int i = 0; i < m; i++) {
                float s = all[i];
                for (int r = 1; r < d->size; r++) s += all[(size_t)r * m + i];
                buf[off + i] = s;
            }
        MPI_Bcast(buf + off, m, MPI_FLOAT, 0, MPI_COMM_WORLD);
    }
    free(all);
    return TS_OK;
#else
    (void)buf, (void)n;
    return ts_fail(err, TS_EINTERNAL, "no MPI in this build");
#endif
}

int dist_sum_double(const ts_dist *d, double *v, ts_err *err) {
    if (d->size <= 1) return TS_OK;
#ifdef TS_WITH_MPI
    (void)err;
    double *all = d->rank == 0 ? malloc((size_t)d->size * sizeof *all) : NULL;
    MPI_Gather(v, 1, MPI_DOUBLE, all, 1, MPI_DOUBLE, 0, MPI_COMM_WORLD);
    if (d->rank == 0) {
        double s = all[0];
        for (int r = 1; r < d->size; r++) s += all[r];
        *v = s;
    }
    free(all);
    MPI_Bcast(v, 1, MPI_DOUBLE, 0, MPI_COMM_WORLD);
    return TS_OK;
#else
    (void)v;
    return ts_fail(err, TS_EINTERNAL, "no MPI in this build");
#endif
}

int dist_any(const ts_dist *d, int flag) {
    if (d->size <= 1) return flag != 0;
#ifdef TS_WITH_MPI
    int in = flag != 0, out = 0;
    MPI_Allreduce(&in, &out, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
    return out;
#else
    return flag != 0;
#endif
}

void dist_barrier(const ts_dist *d) {
#ifdef TS_WITH_MPI
    if (d->size > 1) MPI_Barrier(MPI_COMM_WORLD);
#else
    (void)d;
#endif
}
