/* trishift-extract — triplanes + decoder -> meshes: hierarchical occupancy
 * decoding (geom/hiergrid.h) and the sparse marching cubes. A shape whose
 * surface is empty (no cell straddles the level) is rejected with that
 * reason; the others keep their source id and get their triplane's domain. */
#include <limits.h>
#include <math.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/parallel.h"
#include "core/rejects.h"
#include "core/setloop.h"
#include "core/shardmerge.h"
#include "core/stage.h"
#include "core/tsv.h"
#include "geom/hiergrid.h"
#include "geom/mcubes.h"
#include "geom/meshops.h"
#include "geom/meshset.h"
#include "nn/gemm.h"
#include "nn/h5.h"
#include "nn/mlp.h"
#include "nn/planeset.h"
#include "nn/triplane.h"

#define REPORT_HEADER "id\tsource\tevaluations\tdense_evaluations\tfaces\tcomponents\tdropped_components\tclosed\tvolume"
#define BRICK 8
/* shapes meshed at once, at most */
#define MAX_SLOTS 4

typedef struct {
    decoder *views;   /* one per thread */
    int threads;
    double bound, outside; /* samples on the grid's border read as `outside`, so every surface closes inside the grid */
    const float *planes;
    const float *pts;
    float *out;
    atomic_int out_of_memory; /* a thread whose decoder could not grow its buffers */
} field_ctx;

static void field_range(void *vc, size_t b, size_t e, int thread) {
    field_ctx *c = vc;
    if (b >= e) return;
    nn_set_threads(1); /* per thread: a new thread's GEMMs would start one OpenMP thread per core */
    float *y = decoder_forward(&c->views[thread], c->planes, c->pts + 3 * b, e - b);
    if (!y) {
        atomic_store(&c->out_of_memory, 1);
        return;
    }
    memcpy(c->out + b, y, (e - b) * sizeof *y);
}

static int field(void *vc, const float *pts, size_t n, float *out, ts_err *err) {
    field_ctx *c = vc;
    c->pts = pts, c->out = out;
    ts_parallel_for(n, c->threads, field_range, c);
    if (atomic_load(&c->out_of_memory)) return nn_out_of_memory(err, "the decoder");
    float edge = (float)c->bound * (1 - 1e-6f);
    for (size_t i = 0; i < n; i++)
        if (fabsf(pts[3 * i]) >= edge || fabsf(pts[3 * i + 1]) >= edge || fabsf(pts[3 * i + 2]) >= edge) out[i] = (float)c->outside;
    return TS_OK;
}

/* drops the connected parts below min_frac of the volume; returns how many */
static size_t drop_small(mesh *m, double min_frac, ts_err *err) {
    int32_t *lab = ts_malloc((m->nf + 1) * sizeof *lab, err);
    if (!lab) return 0;
    double *vol = NULL, total = 0;
    size_t nc = mesh_component_volumes(m, lab, &vol);
    if (!vol) { free(lab); return 0; }
    for (size_t k = 0; k < nc; k++) total += vol[k];
    size_t kept = 0, dropped = 0;
    for (size_t k = 0; k < nc; k++) dropped += vol[k] < min_frac * total;
    for (size_t f = 0; f < m->nf; f++)
        if (!(vol[lab[f]] < min_frac * total)) memmove(m->f + 3 * kept++, m->f + 3 * f, 3 * sizeof *m->f);
    m->nf = kept;
    free(lab), free(vol);
    return dropped;
}

typedef struct {
    size_t evals, faces, comps, dropped;
    int closed;
    double volume, seconds;
} shape_report;

/* the params, bound once (bind_params) */
typedef struct {
    int resolution, res0, dense, threads;
    size_t batch_points;
    double iso, min_component; /* iso < 0: the planes' loss decides (0 for bce logits, else 0.5) */
    const char *split;
    long long max_rejects;
} extract_params;

static void bind_params(extract_params *P, const stage_ctx *ctx) {
    P->resolution = (int)stage_int(ctx, "resolution"), P->res0 = (int)stage_int(ctx, "res0");
    P->dense = !strcmp(stage_str(ctx, "mode"), "dense");
    P->batch_points = (size_t)stage_int(ctx, "batch_points");
    P->iso = stage_float(ctx, "iso"), P->min_component = stage_float(ctx, "min_component");
    P->split = stage_str(ctx, "split");
    P->max_rejects = stage_int(ctx, "max_rejects");
    P->threads = ctx->threads > 0 ? ctx->threads : 1;
}

/* one shape's mesh, its points decoded on `threads` threads (one decoder view
 * each); why[0] set when it has none */
static int extract_one(const extract_params *P, const planeset *ps, decoder *views, int threads, const float *planes, double iso, mesh *m,
                       shape_report *r, char *why, size_t wcap, ts_err *err) {
    double t0 = ts_now();
    field_ctx fc = {.views = views, .threads = threads, .planes = planes, .bound = ps->bound, .outside = iso - 1};
    hg_config hc = {.res = P->resolution, .res0 = P->res0, .lo = -ps->bound, .hi = ps->bound, .iso = iso,
                    .dense = P->dense, .batch = P->batch_points, .field = field, .ctx = &fc};
    hg_grid g;
    int rc = hg_sample(&hc, &g, err);
    if (rc) return rc;
    double step = (hc.hi - hc.lo) / hc.res;
    int32_t *coords = NULL;
    float *bv = NULL;
    size_t nb = 0;
    rc = hg_bricks(&hc, &g, BRICK, &coords, &bv, &nb, err);
    if (!rc && nb) {
        mc_sparse sp = {.brick = BRICK, .nbricks = nb, .coords = coords, .values = bv, .origin = {hc.lo, hc.lo, hc.lo}, .spacing = {step, step, step},
                        .iso = iso, .inside_above = 1};
        rc = mc_extract_sparse(&sp, m, err);
    }
    free(coords), free(bv);
    memset(r, 0, sizeof *r);
    r->evals = g.evaluations;
    hg_free(&g);
    if (rc) return rc;
    if (!m->nf) {
        snprintf(why, wcap, "empty surface: no occupancy crosses %g on the %d^3 grid", iso, hc.res);
        return TS_OK;
    }
    double minc = P->min_component;
    if (minc > 0 && (r->dropped = drop_small(m, minc, err))) mesh_drop_unused(m);
    mesh_topology t;
    mesh_topology_of(m, &t);
    r->faces = m->nf, r->comps = t.components, r->closed = t.closed && t.manifold, r->volume = t.volume;
    r->seconds = ts_now() - t0;
    return TS_OK;
}

static int load_source_ids(const char *path, const planeset *ps, char ***src, ts_err *err) {
    h5file f;
    *src = NULL;
    int rc = h5_open_read(&f, path, err);
    if (rc) return rc;
    if (h5_exists(&f, "source_ids")) {
        size_t n = 0;
        rc = h5_read_strings(&f, "source_ids", src, &n, err);
        if (!rc && n != ps->N) rc = ts_fail(err, TS_EINPUT, "%s: %zu source ids for %zu shapes", path, n, ps->N);
    }
    h5_close(&f);
    return rc;
}

/* the loop's view of one run (set_loop callbacks): rows by input position,
 * so they come out in input order whatever the loop's order */
typedef struct {
    const extract_params *P;
    const planeset *ps;
    decoder *views; /* [P->threads]: a slot's shape decodes on its share of them */
    int slots;
    double iso;
    size_t per, n1;
    const char *part, *rep_path, *in_path, *split;
    char **src;
    meshset_row *rows;   /* [N] */
    unsigned char *have; /* [N]: 1 where rows[i] holds the shape's row */
    meshset_row *slot_row;
    shape_report *slot_rep;
    tsv_table *done;
    size_t evals, dense_evals, closed;
    double secs;
} extract_run;

static const char *ex_id(void *ctx, size_t i) { return ((extract_run *)ctx)->ps->ids[i]; }
static const char *ex_source(void *ctx, size_t i) { (void)i; return ((extract_run *)ctx)->in_path; }
static int ex_excluded(void *ctx, size_t i) {
    extract_run *X = ctx;
    return strcmp(X->split, "all") && strcmp(X->ps->splits[i], X->split);
}
static int ex_earlier(void *ctx, size_t i) {
    extract_run *X = ctx;
    if (!meshset_done_get(X->done, X->ps->ids[i], &X->rows[i])) return 0;
    X->have[i] = 1;
    return 1;
}
/* meshes shape i into its file and the slot's row and report */
static int ex_work(void *ctx, size_t i, int slot, char *why, size_t cap, ts_err *err) {
    extract_run *X = ctx;
    const planeset *ps = X->ps;
    const char *id = ps->ids[i];
    if (!meshset_valid_id(id)) { snprintf(why, cap, "id '%s' is not a safe file name", id); return TS_OK; }
    int threads = set_loop_slot_threads(X->P->threads, X->slots);
    mesh m;
    mesh_init(&m);
    int rc = extract_one(X->P, ps, X->views + slot * threads, threads, ps->planes + i * X->per, X->iso, &m, &X->slot_rep[slot], why, cap, err);
    if (rc || why[0]) { mesh_free(&m); return rc; }
    meshset_row *row = &X->slot_row[slot];
    memset(row, 0, sizeof *row);
    snprintf(row->id, sizeof row->id, "%s", id);
    snprintf(row->domain, sizeof row->domain, "%s", ps->domains[i]);
    snprintf(row->split, sizeof row->split, "%s", ps->splits[i]);
    snprintf(row->counterpart, sizeof row->counterpart, "-");
    snprintf(row->source, sizeof row->source, "%s", X->src ? X->src[i] : id);
    rc = meshset_put_mesh(X->part, row, &m, err);
    mesh_free(&m);
    return rc;
}
static int ex_record(void *ctx, size_t i, int slot, ts_err *err) {
    extract_run *X = ctx;
    const meshset_row *row = &X->slot_row[slot];
    const shape_report *r = &X->slot_rep[slot];
    char line[1024];
    size_t dense = X->n1 * X->n1 * X->n1;
    snprintf(line, sizeof line, "%s\t%s\t%zu\t%zu\t%zu\t%zu\t%zu\t%d\t%.6g", row->id, row->source, r->evals, dense, r->faces, r->comps, r->dropped,
             r->closed, r->volume);
    int rc = tsv_log_append(X->rep_path, REPORT_HEADER, line, err);
    if (!rc) rc = meshset_done_append(X->part, row, err);
    if (rc) return rc;
    X->rows[i] = *row;
    X->have[i] = 1;
    X->evals += r->evals, X->dense_evals += dense, X->closed += (size_t)r->closed, X->secs += r->seconds;
    ts_kill_point("extract.shape");
    return TS_OK;
}

/* --shard merge/N: the shares' meshes in the order of the planes (of the split) */
static int merge(stage_ctx *S, const char *split, planeset *ps, ts_err *err) {
    const char **ids = calloc(ps->N + 1, sizeof *ids);
    size_t n = 0;
    for (size_t i = 0; ids && i < ps->N; i++)
        if (!strcmp(split, "all") || !strcmp(ps->splits[i], split)) ids[n++] = ps->ids[i];
    int rc = ids ? shard_merge_run(S, "meshes", ids, n, err) : ts_fail(err, TS_EINTERNAL, "out of memory");
    free(ids);
    planeset_free(ps);
    return rc;
}

/* the one plane file given: triplanes.h5, planes.h5 or a model's samples.h5 */
static int input_file(const stage_ctx *S, char *path, size_t cap, ts_err *err) {
    const char *tp = stage_in(S, "triplanes"), *pp = stage_in(S, "planes"), *mp = stage_in(S, "model");
    if ((tp != NULL) + (pp != NULL) + (mp != NULL) != 1)
        return ts_fail(err, TS_EINPUT, "give exactly one of the inputs triplanes, planes and model (%d given)", (tp != NULL) + (pp != NULL) + (mp != NULL));
    snprintf(path, cap, "%s/%s", tp ? tp : pp ? pp : mp, tp ? "triplanes.h5" : pp ? "planes.h5" : "samples.h5");
    if (mp && !fs_exists(path)) return ts_fail(err, TS_EINPUT, "%s: the model holds no samples.h5: train it with samples > 0", mp);
    return TS_OK;
}

static int run(stage_ctx *S, ts_err *err) {
    char in_path[PATH_MAX + 32];
    int rc = input_file(S, in_path, sizeof in_path, err);
    if (rc) return rc;
    planeset ps;
    rc = planeset_read(in_path, &ps, err);
    if (rc) return rc;
    int normalized = 0;
    rc = planeset_denormalize_file(in_path, &ps, &normalized, err);
    if (rc) { planeset_free(&ps); return rc; }
    if (normalized) fprintf(stderr, "trishift-extract: %s holds normalized planes: decoded through the inverse of its /stats\n", in_path);
    extract_params P;
    bind_params(&P, S);
    if (S->shard_role == SHARD_MERGE) return merge(S, P.split, &ps, err);
    int res = P.resolution;
    if (res % BRICK) rc = ts_fail(err, TS_EINPUT, "param resolution: %d is not a multiple of %d", res, BRICK);
    double iso = P.iso;
    if (iso < 0) iso = ps.loss && !strcmp(ps.loss, "bce") ? 0.0 : 0.5;
    char **src = NULL;
    if (!rc) rc = load_source_ids(in_path, &ps, &src, err);
    nn_arena da;
    arena_init(&da);
    decoder dec;
    memset(&dec, 0, sizeof dec);
    decoder_register(&dec, &da, ps.C, ps.R, (int)ps.M, (int)ps.H);
    if (!rc) rc = arena_alloc(&da, err);
    if (!rc) rc = arena_load(&da, in_path, "decoder", NULL, err);
    int threads = P.threads;
    nn_set_threads(1); /* the points are split between threads instead */
    decoder *views = calloc((size_t)threads, sizeof *views);
    if (!rc && !views) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    for (int t = 0; !rc && t < threads; t++) decoder_view(&views[t], &dec);
    const char *out = stage_out(S, "meshes"), *split = P.split;
    char part[PATH_MAX], rep_path[PATH_MAX + 16];
    int resumed = 0;
    if (!rc) rc = stage_out_dir_begin(out, S->resume, part, sizeof part, &resumed, err);
    snprintf(rep_path, sizeof rep_path, "%s/report.tsv", part);
    tsv_table done = {0};
    rejects rej = {0};
    if (!rc) rc = rejects_begin(&rej, "trishift-extract", part, resumed, P.max_rejects, err);
    if (!rc && resumed) rc = meshset_done_load(part, &done, err);
    /* shapes at once, one thread each (a shape's marching and topology are
     * serial); at most MAX_SLOTS, since each holds its grid and mesh */
    int slots = set_loop_slots(threads, MAX_SLOTS, ps.N);
    meshset_row *rows = rc ? NULL : ts_calloc(ps.N + 1, sizeof *rows, err), *slot_row = rc ? NULL : ts_calloc((size_t)slots, sizeof *slot_row, err);
    unsigned char *have = rc ? NULL : ts_calloc(ps.N + 1, 1, err);
    shape_report *slot_rep = rc ? NULL : ts_calloc((size_t)slots, sizeof *slot_rep, err);
    if (!rc && (!rows || !slot_row || !have || !slot_rep)) rc = TS_EINTERNAL;
    size_t per = 3 * (size_t)ps.C * ps.R * ps.R, n1 = (size_t)res + 1;
    extract_run X = {&P, &ps, views, slots, iso, per, n1, part, rep_path, in_path, split, src, rows, have, slot_row, slot_rep, &done, 0, 0, 0, 0};
    set_loop L = {S, "extract", "shape", ps.N, &rej, &X, ex_id, ex_source, ex_earlier, NULL, ex_excluded, 0, 0, slots, ex_work, ex_record};
    if (!rc) rc = set_loop_run(&L, err);
    size_t nrows = 0;
    for (size_t i = 0; have && i < ps.N; i++)
        if (have[i]) rows[nrows++] = rows[i]; /* in input order */
    size_t evals = X.evals, dense_evals = X.dense_evals, fresh = L.fresh, closed = X.closed;
    double secs = X.secs;
    if (!rc && !fs_exists(rep_path)) rc = fs_write_atomic(rep_path, REPORT_HEADER "\n", strlen(REPORT_HEADER) + 1, err);
    if (!rc) rc = meshset_write_index(part, rows, nrows, err);
    if (!rc) {
        meshset_done_remove(part);
        rc = stage_out_dir_commit(out, part, err);
    }
    if (!rc) {
        metrics_int(&S->metrics, "shapes", (long long)nrows);
        metrics_int(&S->metrics, "rejected", (long long)rej.n);
        metrics_num(&S->metrics, "evaluations_per_shape", fresh ? (double)evals / (double)fresh : 0);
        metrics_num(&S->metrics, "evaluation_ratio_dense", evals ? (double)dense_evals / (double)evals : 0);
        metrics_num(&S->metrics, "closed_fraction", fresh ? (double)closed / (double)fresh : 0);
        metrics_num(&S->metrics, "seconds_per_shape", fresh ? secs / (double)fresh : 0);
        printf("extract: %zu meshes (%zu rejected) at %d^3, %.1fx fewer decoder evaluations than dense, in %s\n", nrows, rej.n, res,
               evals ? (double)dense_evals / (double)evals : 0, out);
    }
    for (int t = 0; views && t < threads; t++) decoder_free(&views[t]);
    free(views), free(rows), free(have), free(slot_row), free(slot_rep);
    decoder_free(&dec);
    arena_free(&da);
    if (src) h5_free_strings(src, ps.N);
    tsv_free(&done);
    rejects_free(&rej);
    planeset_free(&ps);
    return rc;
}

STAGE_MAIN("trishift-extract", run)
