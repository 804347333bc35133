/* trishift-fit — triplanes from occupancy samples, and the decoder that reads them.
 *
 * Stage A: the decoder and the triplanes of a subset drawn round-robin from
 * every input domain are optimised together (Adam; the decoder at `lr`, the
 * planes at `lr_planes`), checkpointed every `checkpoint_every` steps and
 * on SIGINT/SIGTERM. Stage B: every other shape's triplane is fitted to the
 * frozen decoder, shapes in parallel, each with its own RNG stream, so the
 * result does not depend on the thread count; finished shapes are recorded,
 * so a kill loses only the shapes in flight. Every step draws a fresh batch
 * of points per shape; the last `holdout` of the uniform points is never
 * drawn and scores the fit (IoU of the decoded occupancy). */
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"

#include "fit.h"

static void fit_cfg_from(const stage_ctx *S, fit_cfg *c) {
    memset(c, 0, sizeof *c);
    c->R = (int)stage_int(S, "resolution"), c->C = (int)stage_int(S, "channels"), c->M = (int)stage_int(S, "fourier_features");
    c->H = (int)stage_int(S, "hidden"), c->P = (int)stage_int(S, "points_per_step"), c->bce = !strcmp(stage_str(S, "loss"), "bce");
    c->tv = stage_float(S, "tv"), c->l2 = stage_float(S, "l2_planes"), c->lr = stage_float(S, "lr"), c->lr_planes = stage_float(S, "lr_planes");
    c->steps_a = stage_int(S, "steps_a"), c->steps_b = stage_int(S, "steps_b"), c->seed = (uint64_t)stage_int(S, "seed");
    c->checkpoint_every = stage_int(S, "checkpoint_every");
    c->init_std = stage_float(S, "init_std"), c->feature_noise = stage_float(S, "feature_noise");
    c->cosine = !strcmp(stage_str(S, "lr_schedule"), "cosine");
    c->subset = (size_t)stage_int(S, "subset"), c->max_rejects = stage_int(S, "max_rejects"), c->holdout = stage_float(S, "holdout");
    c->plane_len = 3 * (size_t)c->C * c->R * c->R;
}

/* Stage A's subset: round-robin over the domains (in order of first
 * appearance), each domain's shapes in a seeded order; pass p takes the
 * p-th shape of every domain. */

/* ------------------------------------------------------------ run */

/* one run: its output folder, the shapes, the decoder and what is done */
typedef struct {
    fit_cfg c;
    const char *out;
    char part[PATH_MAX], donep[PATH_MAX + 32];
    int resumed;
    rejects rej;
    const char *head;                 /* a share: the head job's output */
    tsv_table order, afits, mine, done;
    shape *sh;
    size_t n;
    nn_arena arena;
    decoder dec;
    size_t dec_total;
} fit_run;

/* the shapes of every samples input (a share: only its own, in the head's order) */
static int load_shapes(stage_ctx *S, fit_run *F, ts_err *err) {
    int rc = TS_OK;
    if (F->head && !(rc = read_head(F->head, &F->order, &F->afits, err))) rc = share_ids(S, &F->order, &F->afits, &F->mine, err);
    size_t cap = 0;
    char *const *sets;
    size_t nsets = stage_in_list(S, "samples", &sets);
    for (size_t k = 0; k < nsets && !rc; k++) rc = load_set(sets[k], F->head ? &F->mine : NULL, &F->sh, &F->n, &cap, &F->rej, err);
    size_t total_rows = F->n + F->rej.n;
    for (size_t k = 0; k < F->n; k++) F->sh[k].nh = (size_t)(F->c.holdout * (double)F->sh[k].nu);
    if (F->head && !rc && F->n != F->mine.nrows)
        rc = ts_fail(err, TS_EINPUT, "share %d/%d: %zu of its %zu shapes are in the samples", S->shard_i, S->shard_n, F->n, F->mine.nrows);
    if (!rc && F->resumed) rc = tsv_log_load(F->donep, &F->done, err);
    if (!rc) rc = rejects_finish(&F->rej, F->n, total_rows, err);
    return rc;
}

/* the decoder: a share takes the head's, the others fit it (stage A); stage A's shapes are recorded after */
static int obtain_decoder(stage_ctx *S, fit_run *F, ts_err *err) {
    int rc;
    if (F->head) {
        rc = load_decoder(F->head, &F->c, &F->dec, &F->arena, err);
        F->dec_total = F->arena.total;
    } else {
        rc = decoder_phase(S, &F->c, F->sh, F->n, F->resumed, F->part, &F->dec, &F->arena, &F->dec_total, err);
    }
    if (!rc) {
        tsv_free(&F->done);
        rc = fs_exists(F->donep) ? tsv_log_load(F->donep, &F->done, err) : TS_OK;
    }
    return rc;
}

/* What each role does after the decoder, then publishes: the head its order, the
 * decoder and stage A's shapes; a share stage B of its shapes; a whole run stage B
 * and the noise probe (a share has too few shapes for its statistics). */
static int fit_by_role(stage_ctx *S, fit_run *F, ts_err *err) {
    size_t keep = F->n;
    int rc = TS_OK;
    switch (S->shard_role) {
    case SHARD_HEAD:
        rc = write_shape_order(F->part, F->sh, F->n, err);
        keep = 0;
        for (size_t k = 0; k < F->n; k++)
            if (tsv_find(&F->done, F->sh[k].id)) { shape t = F->sh[keep]; F->sh[keep++] = F->sh[k]; F->sh[k] = t; }
        break;
    case SHARD_PART: rc = stage_b_phase(S, &F->c, F->sh, F->n, &F->done, &F->dec, F->part, err); break;
    default:
        rc = stage_b_phase(S, &F->c, F->sh, F->n, &F->done, &F->dec, F->part, err);
        if (!rc && F->n) rc = noise_probe(S, &F->c, F->sh, F->n, F->part, &F->dec, err);
    }
    if (!rc) rc = publish(S, &F->c, F->part, F->out, F->sh, keep, &F->dec, F->dec_total, F->rej.n, err);
    return rc;
}

static void fit_run_free(fit_run *F) {
    decoder_free(&F->dec);
    arena_free(&F->arena);
    for (size_t k = 0; k < F->n; k++) free(F->sh[k].pts), free(F->sh[k].occ);
    free(F->sh);
    tsv_free(&F->done);
    free(F->mine.rows);
    tsv_free(&F->order);
    tsv_free(&F->afits);
    rejects_free(&F->rej);
}

static int run(stage_ctx *S, ts_err *err) {
    fit_run F;
    memset(&F, 0, sizeof F);
    fit_cfg_from(S, &F.c);
    F.out = stage_out(S, "triplanes");
    int rc = stage_out_dir_begin(F.out, S->resume, F.part, sizeof F.part, &F.resumed, err);
    if (rc) return rc;
    char dirp[PATH_MAX + 16];
    snprintf(dirp, sizeof dirp, "%s/.planes", F.part);
    snprintf(F.donep, sizeof F.donep, "%s/.done.tsv", F.part);
    if ((rc = fs_mkdir_p(dirp, err))) return rc;
    if (S->shard_role == SHARD_MERGE) return run_merge(S, &F.c, F.out, F.part, err);
    if ((rc = rejects_begin(&F.rej, "trishift-fit", F.part, F.resumed, F.c.max_rejects, err))) return rc;
    F.rej.empty_ok = S->shard_role == SHARD_PART; /* a share may hold no shape */
    arena_init(&F.arena);
    F.head = S->shard_role == SHARD_PART ? stage_shard_head(S, "triplanes") : NULL;
    rc = load_shapes(S, &F, err);
    if (!rc) rc = obtain_decoder(S, &F, err);
    if (!rc) rc = fit_by_role(S, &F, err);
    fit_run_free(&F);
    return rc;
}

STAGE_MAIN("trishift-fit", run)
