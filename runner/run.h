/* run.h — `trishift run`: schedules a resolved pipeline's steps over an
 * executor, reusing verified store entries, resuming interrupted ones,
 * publishing new ones by rename, and recording everything. */
#ifndef TS_RUN_H
#define TS_RUN_H

#include "executor.h"
#include "pipeline.h"
#include "provenance.h"
#include "store.h"

typedef struct {
    int jobs;              /* -j N */
    int threads;           /* --threads for every stage */
    const char *only;      /* --only STEP: that step and what it needs */
    char **force;          /* --force STEP (repeatable) */
    size_t nforce;
    const char *executor;
    slurm_options slurm;   /* --partition, --account, --slurm-opt */
    int argc;
    char **argv;
} run_opts;

int run_pipeline(pipeline *pl, registry *reg, store *st, prov *pv, const run_opts *o, ts_err *err);


#endif
