/* trishift-sample — occupancy samples per shape into OpenVDB files.
 *
 * Point i of shape k comes from the RNG stream (seed, k): the uniform points
 * first, then the near-surface ones, so the set does not depend on the
 * thread count. Occupancy is decided per point against the watertight mesh;
 * points more than two voxels from the surface take the level set's sign,
 * which agrees there, and the rest are decided exactly by ray parity. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/rejects.h"
#include "core/fsutil.h"
#include "core/parallel.h"
#include "core/rng.h"
#include "core/sha256.h"
#include "core/setloop.h"
#include "core/stage.h"
#include "core/tsv.h"
#include "geom/bvh.h"
#include "geom/meshset.h"
#include "geom/surface.h"
#include "io/vdb.h"


#define SAMPLES_HEADER "id\tdomain\tsplit\tfile\tpoints\tuniform\tinside_fraction\tcounterpart\tvolume_fraction\toccupancy_z\tdecided_by"
/* how many of the level set's far-from-surface decisions are checked against the mesh */
#define SIGN_CHECKS 4096
/* an inside fraction this many binomial standard deviations from the mesh's volume rejects the shape */
#define OCCUPANCY_Z_MAX 6.0
#define CUBE 0.55

typedef struct {
    const float *p;
    float *occ;
    const bvh *b;
    const vdb_levelset *ls;
    double near;       /* below this |sdf| the mesh decides */
    _Atomic size_t exact; /* points the mesh decided */
} occ_job;

static void occ_range(void *ctx, size_t begin, size_t end, int thread) {
    occ_job *J = ctx;
    size_t exact = 0;
    for (size_t i = begin; i < end; i++) {
        float s = vdb_levelset_value(J->ls, J->p + 3 * i);
        if (fabsf(s) > J->near) J->occ[i] = s < 0 ? 1.0f : 0.0f;
        else { J->occ[i] = (float)bvh_inside(J->b, J->p + 3 * i); exact++; }
    }
    (void)thread;
    J->exact += exact;
}

/* the params, bound once (bind_params) */
typedef struct {
    size_t uniform, near_surface;
    double sigma, sigma2, voxel;
    long long seed, max_rejects;
    int threads; /* the contract's --threads */
} sample_params;

static void bind_params(sample_params *P, const stage_ctx *ctx) {
    P->uniform = (size_t)stage_int(ctx, "uniform"), P->near_surface = (size_t)stage_int(ctx, "near_surface");
    P->sigma = stage_float(ctx, "sigma"), P->sigma2 = stage_float(ctx, "sigma2"), P->voxel = stage_float(ctx, "voxel");
    P->seed = stage_int(ctx, "seed"), P->max_rejects = stage_int(ctx, "max_rejects");
    P->threads = ctx->threads;
}

/* Samples shape k on `threads` threads into part/<id>.vdb and its index row. */
static int sample_one(const meshset *in, size_t k, const sample_params *P, int threads, const char *part, char *row, size_t rowcap, char *why,
                      size_t wcap, ts_err *err) {
    mesh m;
    ts_err e = {0};
    int rc = meshset_load(in, k, &m, &e);
    if (rc) { snprintf(why, wcap, "%s", e.msg); return rc == TS_EINTERNAL ? ts_fail(err, rc, "%s", e.msg) : TS_OK; }
    size_t nu = P->uniform, ns = P->near_surface, n = nu + ns;
    double sigma = P->sigma, sigma2 = P->sigma2, voxel = P->voxel;
    float *p = ts_malloc((n + 1) * 3 * sizeof *p, err), *occ = ts_malloc((n + 1) * sizeof *occ, err);
    if (!p || !occ) { free(p); free(occ); mesh_free(&m); return TS_EINTERNAL; }
    ts_rng r;
    rng_stream(&r, (uint64_t)P->seed, hash64_str(meshset_id(in, k)));
    for (size_t i = 0; i < 3 * nu; i++) p[i] = (float)rng_range(&r, -CUBE, CUBE);
    if (ns && (rc = surface_sample(&m, ns, &r, p + 3 * nu, NULL, err))) goto out;
    for (size_t i = nu; i < n; i++) {
        double s = (sigma2 > 0 && (i - nu) % 2) ? sigma2 : sigma;
        for (int d = 0; d < 3; d++) {
            double v = p[3 * i + d] + s * rng_normal(&r);
            p[3 * i + d] = (float)(v < -CUBE ? -CUBE : v > CUBE ? CUBE : v);
        }
    }
    char msg[512];
    vdb_levelset *ls = vdb_levelset_new(m.v, m.nv, m.f, m.nf, voxel, 3.0, msg, sizeof msg);
    if (!ls) { snprintf(why, wcap, "OpenVDB level set: %s", msg); goto out; }
    bvh b;
    if ((rc = bvh_build(&b, &m, err))) { vdb_levelset_free(ls); goto out; }
    occ_job J = {p, occ, &b, ls, 2 * voxel, 0};
    ts_parallel_for(n, threads, occ_range, &J);
    /* The level set's sign is wrong inside nested or thin parts (an enclosed
     * void reads as solid): check a spread of its far decisions against the
     * mesh's parity test, and let the mesh decide every point if one differs. */
    const char *decided = "levelset+mesh";
    size_t far = n - J.exact, checked = 0, wrong = 0;
    size_t stride = far > SIGN_CHECKS ? far / SIGN_CHECKS : 1;
    for (size_t i = 0, f = 0; i < n && !wrong; i++) {
        if (!(fabsf(vdb_levelset_value(ls, p + 3 * i)) > J.near) || f++ % stride) continue;
        checked++;
        wrong += (occ[i] > 0.5f) != bvh_inside(&b, p + 3 * i);
    }
    if (wrong) {
        J.near = HUGE_VAL;
        ts_parallel_for(n, threads, occ_range, &J);
        decided = "mesh";
        fprintf(stderr,
                "trishift-sample: %s: the level set's sign differs from the mesh's at far point %zu of the up to %d checked (the check stops at the "
                "first that differs): every point decided by the mesh\n",
                meshset_id(in, k), checked, SIGN_CHECKS);
    }
    size_t inside = 0;
    for (size_t i = 0; i < nu; i++) inside += occ[i] > 0.5f;
    /* the uniform points' inside fraction against the mesh's volume share of the cube */
    double cube = 8.0 * CUBE * CUBE * CUBE, vf = mesh_signed_volume(&m) / cube, frac = nu ? (double)inside / (double)nu : 0;
    double sd = nu ? sqrt((vf > 0 && vf < 1 ? vf * (1 - vf) : 0.25) / (double)nu) : 1, z = fabs(frac - vf) / sd;
    if (nu >= 1000 && z > OCCUPANCY_Z_MAX) {
        snprintf(why, wcap, "inside fraction %.4f of the uniform points disagrees with the mesh's volume share %.4f (%.1f standard deviations)", frac, vf, z);
        bvh_free(&b);
        vdb_levelset_free(ls);
        goto out;
    }
    const char *id = meshset_id(in, k);
    char file[300], path[PATH_MAX], tmp[PATH_MAX + 32], su[32], sn[32], sg[32];
    snprintf(file, sizeof file, "%s.vdb", id);
    snprintf(path, sizeof path, "%s/%s", part, file);
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid());
    snprintf(su, sizeof su, "%zu", nu);
    snprintf(sn, sizeof sn, "%zu", ns);
    snprintf(sg, sizeof sg, "%g", sigma);
    const char *meta[] = {"id", id, "domain", meshset_domain(in, k), "split", meshset_split(in, k), "uniform", su, "near_surface", sn, "sigma", sg,
                          "frame", "canonical: centred, longest side 1, +Y up, front +Z; points in [-0.55, 0.55]^3"};
    /* a UUID that is a function of the shape and the params, not random */
    char uuid[40], hex[65], key[512];
    snprintf(key, sizeof key, "%s|%zu|%zu|%.17g|%.17g|%.17g|%lld", id, nu, ns, sigma, sigma2, voxel, P->seed);
    sha256_hex(key, strlen(key), hex);
    snprintf(uuid, sizeof uuid, "%.8s-%.4s-%.4s-%.4s-%.12s", hex, hex + 8, hex + 12, hex + 16, hex + 20);
    if (vdb_write_samples(tmp, ls, p, occ, n, meta, 7, uuid, msg, sizeof msg)) {
        unlink(tmp);
        rc = ts_fail(err, TS_EINTERNAL, "%s: writing samples: %s", path, msg);
    } else {
        fs_fsync_path(tmp);
        rc = fs_rename_durable(tmp, path, err);
    }
    bvh_free(&b);
    vdb_levelset_free(ls);
    if (!rc) {
        const char *cp = in->c_counterpart >= 0 ? in->t.rows[k][in->c_counterpart] : "-";
        snprintf(row, rowcap, "%s\t%s\t%s\t%s\t%zu\t%zu\t%.6f\t%s\t%.6f\t%.2f\t%s", id, meshset_domain(in, k), meshset_split(in, k), file, n, nu, frac, cp,
                 vf, z, decided);
    }
out:
    free(p);
    free(occ);
    mesh_free(&m);
    return rc;
}

/* the loop's view of one run (set_loop callbacks): index rows by input
 * position, so they come out in input order whatever the loop's order; the
 * meshset first, for meshset_loop_id */
typedef struct {
    const meshset *in;
    const sample_params *P;
    const char *part, *done_path;
    char **lines;                 /* [n]: NULL where the shape has no row */
    char (*slot_row)[2048];       /* [slots]: each slot's row until it is recorded */
    int slots;
    const tsv_table *done;
} sample_run;

static int sm_earlier(void *ctx, size_t i) {
    sample_run *R = ctx;
    char **d = tsv_find(R->done, meshset_id(R->in, i));
    if (!d) return 0;
    char row[2048];
    size_t used = 0;
    for (size_t c = 0; c < R->done->ncols && used < sizeof row; c++) used += (size_t)snprintf(row + used, sizeof row - used, "%s%s", c ? "\t" : "", d[c]);
    R->lines[i] = ts_strdup(row);
    return 1;
}
/* the shapes at once share the threads; a shape's own points get the rest */
static int sm_work(void *ctx, size_t i, int slot, char *why, size_t cap, ts_err *err) {
    sample_run *R = ctx;
    return sample_one(R->in, i, R->P, set_loop_slot_threads(R->P->threads, R->slots), R->part, R->slot_row[slot], sizeof R->slot_row[slot], why, cap, err);
}
static int sm_record(void *ctx, size_t i, int slot, ts_err *err) {
    sample_run *R = ctx;
    int rc = tsv_log_append(R->done_path, SAMPLES_HEADER, R->slot_row[slot], err);
    if (!rc) R->lines[i] = ts_strdup(R->slot_row[slot]);
    return rc;
}

static int run(stage_ctx *S, ts_err *err) {
    meshset in;
    int rc = meshset_open(&in, stage_in(S, "meshes"), err);
    if (rc) return rc;
    sample_params P;
    bind_params(&P, S);
    if (P.uniform + P.near_surface == 0) { meshset_close(&in); return ts_fail(err, TS_EINPUT, "uniform and near_surface are both 0"); }
    size_t n = meshset_count(&in);
    if (S->shard_role == SHARD_MERGE) {
        rc = meshset_shard_merge(S, "samples", &in, err);
        meshset_close(&in);
        return rc;
    }
    const char *out = stage_out(S, "samples");
    char part[PATH_MAX], done_path[PATH_MAX + 16];
    int resumed = 0;
    if ((rc = stage_out_dir_begin(out, S->resume, part, sizeof part, &resumed, err))) { meshset_close(&in); return rc; }
    snprintf(done_path, sizeof done_path, "%s/.done.tsv", part);
    tsv_table done = {0};
    rejects rej;
    if ((rc = rejects_begin(&rej, "trishift-sample", part, resumed, P.max_rejects, err)) ||
        (resumed && (rc = tsv_log_load(done_path, &done, err)))) { rejects_free(&rej); meshset_close(&in); return rc; }
    if (resumed) fprintf(stderr, "trishift-sample: resuming: %zu of %zu shapes already done\n", done.nrows + rej.n, n);
    fs_atomic idx;
    char idx_path[PATH_MAX + 16];
    snprintf(idx_path, sizeof idx_path, "%s/index.tsv", part);
    int slots = set_loop_slots(P.threads, 0, n);
    char **lines = ts_calloc(n + 1, sizeof *lines, err);
    char (*slot_row)[2048] = ts_calloc((size_t)slots, sizeof *slot_row, err);
    if (!lines || !slot_row) rc = TS_EINTERNAL;
    sample_run R = {&in, &P, part, done_path, lines, slot_row, slots, &done};
    set_loop L = {S, "sample", "shape", n, &rej, &R, meshset_loop_id, meshset_loop_file, sm_earlier, NULL, NULL, 0, 0, slots, sm_work, sm_record};
    if (!rc) rc = set_loop_run(&L, err);
    size_t nrows = 0;
    for (size_t i = 0; lines && i < n; i++) nrows += lines[i] != NULL;
    if (!rc && !(rc = fs_atomic_open(&idx, idx_path, err))) {
        fprintf(idx.f, "%s\n", SAMPLES_HEADER);
        for (size_t i = 0; i < n; i++)
            if (lines[i]) fprintf(idx.f, "%s\n", lines[i]);
        rc = fs_atomic_commit(&idx, err);
    }
    if (!rc) {
        remove(done_path);
        rc = stage_out_dir_commit(out, part, err);
    }
    if (!rc) {
        metrics_int(&S->metrics, "shapes", (long long)nrows);
        metrics_int(&S->metrics, "rejected", (long long)rej.n);
        metrics_int(&S->metrics, "points_per_shape", (long long)(P.uniform + P.near_surface));
        printf("sample: %zu shapes sampled (%zu rejected) in %s\n", nrows, rej.n, out);
    }
    for (size_t i = 0; lines && i < n; i++) free(lines[i]);
    free(lines);
    free(slot_row);
    tsv_free(&done);
    rejects_free(&rej);
    meshset_close(&in);
    return rc;
}

STAGE_MAIN("trishift-sample", run)
