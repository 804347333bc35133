/* dist.h — the processes of a data-parallel stage (MPI, when the build has
 * it): which rank this is, of how many, and the two collectives training
 * needs, both deterministic: a sum in rank order that gives every rank the
 * same bytes, and "did any rank see this flag". Without MPI, or in a
 * process not started by mpirun, there is one rank and both are no-ops. */
#ifndef TS_NN_DIST_H
#define TS_NN_DIST_H

#include <stddef.h>

#include "core/err.h"
#include "core/stage.h"

typedef struct {
    int rank, size;
    int mpi;          /* MPI_Init was called */
} ts_dist;

/* 1 when the build has MPI (so --ranks > 1 can work) */
int dist_available(void);
/* 1 when this process was started as one rank of an MPI job */
int dist_launched(void);
int dist_init(ts_dist *d, ts_err *err);
/* A data-parallel stage's start: with --ranks N > 1 outside an MPI job,
 * the stage starts itself again as N ranks under mpirun (this call does not
 * return then); inside one, it joins it (the rank count must be N). Ranks
 * other than 0 print no progress and write no metrics. Without MPI in the
 * build, --ranks > 1 is refused with a message. */
int dist_start(stage_ctx *S, ts_dist *d, ts_err *err);
/* main() of a data-parallel stage: body(S, dist, err) between dist_start and dist_finish. */
#define DIST_STAGE_MAIN(prog, body)                                   \
    static int dist_stage_run_(stage_ctx *S, ts_err *err) {           \
        ts_dist d_;                                                   \
        int rc_ = dist_start(S, &d_, err);                            \
        if (!rc_) rc_ = body(S, &d_, err);                            \
        dist_finish(&d_, rc_);                                        \
        return rc_;                                                   \
    }                                                                 \
    STAGE_MAIN(prog, dist_stage_run_)

/* MPI_Finalize, or MPI_Abort when rc is not 0 (so the other ranks stop too) */
void dist_finish(ts_dist *d, int rc);
/* buf[n] <- the sum over ranks, added in rank order, the same on every rank */
int dist_sum(const ts_dist *d, float *buf, size_t n, ts_err *err);
int dist_sum_double(const ts_dist *d, double *v, ts_err *err);
/* 1 on every rank if flag is set on any */
int dist_any(const ts_dist *d, int flag);
void dist_barrier(const ts_dist *d);

#endif
