/* trishift-watertight — closed, oriented, manifold meshes through OpenVDB.
 *
 * Each output is verified before it is kept: closed, edge-manifold,
 * consistently oriented, positive volume; and no part of the input lost:
 * every input surface sample lies inside the output solid or within
 * offset + 2 voxels of its surface. The one-sided Chamfer distance is the
 * mean squared distance from the input samples to the output surface, over
 * the samples of the visible surface (internal faces deep inside the solid
 * left out); for an offset of r it is about r². Resumable. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/rejects.h"
#include "core/setloop.h"
#include "core/fsutil.h"
#include "core/progress.h"
#include "core/rng.h"
#include "core/stage.h"
#include "core/tsv.h"
#include "geom/bvh.h"
#include "geom/meshops.h"
#include "geom/meshset.h"
#include "geom/surface.h"
#include "io/vdb.h"


/* shapes closed at once, at most */
#define MAX_SLOTS 8
#define REPORT_HEADER "id\tfaces_in\tfaces_out\tcomponents_in\tcomponents_out\tgenus\tvolume\tchamfer_in_out\tmax_distance\tlost_fraction"

typedef struct {
    size_t faces_in, faces_out, comp_in, comp_out;
    long genus;
    double volume, chamfer, max_dist, lost, seconds;
} report;

/* the params, bound once (bind_params) */
typedef struct {
    double voxel, offset_voxels, adaptivity;
    size_t check_points;
    long long seed, max_rejects;
} watertight_params;

static void bind_params(watertight_params *P, const stage_ctx *ctx) {
    P->voxel = stage_float(ctx, "voxel"), P->offset_voxels = stage_float(ctx, "offset"), P->adaptivity = stage_float(ctx, "adaptivity");
    P->check_points = (size_t)stage_int(ctx, "check_points");
    P->seed = stage_int(ctx, "seed"), P->max_rejects = stage_int(ctx, "max_rejects");
}

/* Measures how well `out` covers `in`; fills r. */
static int measure(const mesh *in, const mesh *out, const watertight_params *P, uint64_t stream, double reach, report *r, ts_err *err) {
    size_t n = P->check_points;
    float *p = ts_malloc(n * 3 * sizeof *p, err);
    if (!p) return TS_EINTERNAL;
    ts_rng rng;
    rng_stream(&rng, (uint64_t)P->seed, stream);
    int rc = surface_sample(in, n, &rng, p, NULL, err);
    bvh b;
    if (!rc) rc = bvh_build(&b, out, err);
    if (rc) { free(p); return rc; }
    double sum = 0, maxd = 0;
    size_t outside = 0, lost = 0;
    for (size_t i = 0; i < n; i++) {
        double d2 = bvh_distance2(&b, p + 3 * i, NULL), d = sqrt(d2);
        int inside = bvh_inside(&b, p + 3 * i);
        if (inside && d > reach) continue; /* internal faces, deep inside the solid */
        outside++;
        sum += d2;
        if (d > maxd) maxd = d;
        if (!inside && d > reach) lost++;
    }
    bvh_free(&b);
    free(p);
    r->chamfer = outside ? sum / (double)outside : 0;
    r->max_dist = maxd;
    r->lost = (double)lost / (double)n;
    return TS_OK;
}

/* Returns TS_OK with why[0] set when the shape is rejected. */
static int process(const meshset *in, size_t i, const watertight_params *P, const char *part, meshset_row *row, report *rep, char *why, size_t wcap,
                   ts_err *err) {
    mesh m;
    ts_err e = {0};
    double t0 = ts_now();
    int rc = meshset_load(in, i, &m, &e);
    if (rc) { snprintf(why, wcap, "%s", e.msg); return rc == TS_EINTERNAL ? ts_fail(err, rc, "%s", e.msg) : TS_OK; }
    double voxel = P->voxel, offset = P->offset_voxels * voxel;
    vdb_mesh vm;
    char msg[512];
    if (vdb_watertight(m.v, m.nv, m.f, m.nf, voxel, offset, P->adaptivity, &vm, msg, sizeof msg)) {
        snprintf(why, wcap, "OpenVDB: %s", msg);
        mesh_free(&m);
        return TS_OK;
    }
    mesh w;
    mesh_init(&w);
    w.v = vm.v; w.f = vm.f; w.nv = w.capv = vm.nv; w.nf = w.capf = vm.nf;
    /* only collapsed faces: dropping a flat one of three distinct vertices would open the surface */
    mesh_drop_collapsed(&w);
    mesh_topology t;
    mesh_topology_of(&w, &t);
    memset(rep, 0, sizeof *rep);
    rep->faces_in = m.nf;
    rep->faces_out = w.nf;
    rep->comp_in = mesh_components(&m, NULL);
    rep->comp_out = t.components;
    rep->genus = t.genus;
    rep->volume = t.volume;
    if (!t.closed) snprintf(why, wcap, "output not closed (%zu boundary edges)", t.boundary_edges);
    else if (!t.manifold) snprintf(why, wcap, "output not manifold (%zu edges with more than two faces)", t.nonmanifold_edges);
    else if (!t.oriented) snprintf(why, wcap, "output not consistently oriented (%zu edges)", t.misoriented_edges);
    else if (!(t.volume > 0)) snprintf(why, wcap, "output has non-positive volume %g", t.volume);
    if (!why[0]) {
        rc = measure(&m, &w, P, (uint64_t)i, offset + 2 * voxel, rep, err);
        if (!rc && rep->lost > 0)
            snprintf(why, wcap, "%.2f%% of the input surface is farther than %.3g from the output (a part was lost)", 100 * rep->lost, offset + 2 * voxel);
    }
    rep->seconds = ts_now() - t0;
    if (!rc && !why[0]) {
        memset(row, 0, sizeof *row);
        tsv_table *tt = (tsv_table *)&in->t;
        char **cells = tt->rows[i];
        snprintf(row->id, sizeof row->id, "%s", cells[in->c_id]);
        snprintf(row->domain, sizeof row->domain, "%s", cells[in->c_domain]);
        snprintf(row->split, sizeof row->split, "%s", meshset_split(in, i));
        snprintf(row->counterpart, sizeof row->counterpart, "%s", in->c_counterpart >= 0 ? cells[in->c_counterpart] : "-");
        snprintf(row->source, sizeof row->source, "watertight:%s", cells[in->c_file]);
        rc = meshset_put_mesh(part, row, &w, err);
    }
    mesh_free(&w);
    mesh_free(&m);
    return rc;
}

/* the loop's view of one run (set_loop callbacks): rows by input position,
 * so they come out in input order whatever the loop's order; the meshset
 * first, for meshset_loop_id */
typedef struct {
    const meshset *in;
    const watertight_params *P;
    const char *part, *rep_path;
    meshset_row *rows;     /* [n] */
    unsigned char *have;   /* [n]: 1 where rows[i] holds the shape's row */
    meshset_row *slot_row; /* [slots]: each slot's shape until it is recorded */
    report *slot_rep;
    tsv_table *done;
    double cham_sum, sec_sum, cham_max;
} wt_run;

static int wt_earlier(void *ctx, size_t i) {
    wt_run *W = ctx;
    if (!meshset_done_get(W->done, meshset_id(W->in, i), &W->rows[i])) return 0;
    W->have[i] = 1;
    return 1;
}
static int wt_work(void *ctx, size_t i, int slot, char *why, size_t cap, ts_err *err) {
    wt_run *W = ctx;
    return process(W->in, i, W->P, W->part, &W->slot_row[slot], &W->slot_rep[slot], why, cap, err);
}
static int wt_record(void *ctx, size_t i, int slot, ts_err *err) {
    wt_run *W = ctx;
    const meshset_row *row = &W->slot_row[slot];
    const report *r = &W->slot_rep[slot];
    char line[1024];
    snprintf(line, sizeof line, "%s\t%zu\t%zu\t%zu\t%zu\t%ld\t%.6g\t%.6g\t%.6g\t%.6g", row->id, r->faces_in, r->faces_out, r->comp_in, r->comp_out, r->genus,
             r->volume, r->chamfer, r->max_dist, r->lost);
    int rc;
    if ((rc = tsv_log_append(W->rep_path, REPORT_HEADER, line, err)) || (rc = meshset_done_append(W->part, row, err))) return rc;
    W->rows[i] = *row;
    W->have[i] = 1;
    W->cham_sum += r->chamfer;
    W->sec_sum += r->seconds;
    if (r->chamfer > W->cham_max) W->cham_max = r->chamfer;
    return TS_OK;
}

static int run(stage_ctx *S, ts_err *err) {
    meshset in;
    int rc = meshset_open(&in, stage_in(S, "meshes"), err);
    if (rc) return rc;
    watertight_params P;
    bind_params(&P, S);
    size_t n = meshset_count(&in);
    if (S->shard_role == SHARD_MERGE) {
        rc = meshset_shard_merge(S, "meshes", &in, err);
        meshset_close(&in);
        return rc;
    }
    const char *out = stage_out(S, "meshes");
    char part[PATH_MAX], rep_path[PATH_MAX + 16];
    int resumed = 0;
    if ((rc = stage_out_dir_begin(out, S->resume, part, sizeof part, &resumed, err))) { meshset_close(&in); return rc; }
    snprintf(rep_path, sizeof rep_path, "%s/report.tsv", part);
    tsv_table done = {0};
    rejects rej;
    if ((rc = rejects_begin(&rej, "trishift-watertight", part, resumed, P.max_rejects, err)) ||
        (resumed && (rc = meshset_done_load(part, &done, err)))) { rejects_free(&rej); meshset_close(&in); return rc; }
    if (resumed) fprintf(stderr, "trishift-watertight: resuming: %zu of %zu shapes already done\n", done.nrows + rej.n, n);
    /* a shape's level set is OpenVDB's (threaded), the rest of it serial, so
     * shapes run at once, one a thread; at most MAX_SLOTS, each holds its grids */
    int slots = set_loop_slots(S->threads, MAX_SLOTS, n);
    meshset_row *rows = ts_calloc(n + 1, sizeof *rows, err), *slot_row = ts_calloc((size_t)slots, sizeof *slot_row, err);
    unsigned char *have = ts_calloc(n + 1, 1, err);
    report *slot_rep = ts_calloc((size_t)slots, sizeof *slot_rep, err);
    if (!rows || !slot_row || !have || !slot_rep) rc = TS_EINTERNAL;
    wt_run W = {&in, &P, part, rep_path, rows, have, slot_row, slot_rep, &done, 0, 0, 0};
    set_loop L = {S, "watertight", "shape", n, &rej, &W, meshset_loop_id, meshset_loop_file, wt_earlier, NULL, NULL, 0, 0, slots, wt_work, wt_record};
    if (!rc) rc = set_loop_run(&L, err);
    size_t nrows = 0;
    for (size_t i = 0; have && i < n; i++)
        if (have[i]) rows[nrows++] = rows[i]; /* in input order */
    double cham_sum = W.cham_sum, sec_sum = W.sec_sum, cham_max = W.cham_max;
    if (!rc && !fs_exists(rep_path)) rc = fs_write_atomic(rep_path, REPORT_HEADER "\n", strlen(REPORT_HEADER) + 1, err);
    if (!rc) rc = meshset_write_index(part, rows, nrows, err);
    if (!rc) {
        meshset_done_remove(part);
        rc = stage_out_dir_commit(out, part, err);
    }
    if (!rc) {
        size_t fresh = L.fresh;
        metrics_int(&S->metrics, "shapes", (long long)nrows);
        metrics_int(&S->metrics, "rejected", (long long)rej.n);
        metrics_num(&S->metrics, "voxel", P.voxel);
        metrics_num(&S->metrics, "chamfer_in_out_mean", fresh ? cham_sum / (double)fresh : 0);
        metrics_num(&S->metrics, "chamfer_in_out_max", cham_max);
        metrics_num(&S->metrics, "seconds_per_shape", fresh ? sec_sum / (double)fresh : 0);
        printf("watertight: %zu shapes closed (%zu rejected) in %s\n", nrows, rej.n, out);
    }
    free(rows);
    free(have);
    free(slot_row);
    free(slot_rep);
    tsv_free(&done);
    rejects_free(&rej);
    meshset_close(&in);
    return rc;
}

STAGE_MAIN("trishift-watertight", run)
