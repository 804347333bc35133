/* Benchmarks of the geometry kernels against peers measured in the same
 * run: marching cubes vs scikit-image, Chamfer vs SciPy's cKDTree, MMD with
 * pruning vs every pair through cKDTree (extrapolated from a sample of
 * pairs: the full peer run takes minutes), exact occupancy with the level
 * set as accelerator vs ray parity for every point, and the watertight
 * conversion vs OpenVDB's plain meshToLevelSet at the same voxel.
 *
 * Data: the real furniture meshes of tests/data/real-furniture and an
 * analytic field, so runs are comparable across machines. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/parallel.h"
#include "core/progress.h"
#include "core/rng.h"
#include "geom/bvh.h"
#include "geom/chamfer.h"
#include "geom/mcubes.h"
#include "geom/mesh.h"
#include "geom/meshio.h"
#include "geom/surface.h"
#include "io/vdb.h"

#define PEER "/usr/bin/python3 tests/bench/peer_geom.py"
static const char *MESHES[] = {"armchair-001", "armchair-086", "armless_chair-031", "armless_chair-079", "table-027", "table-134"};
#define NMESH 6

static char TMPDIR_[64];

static const char *tmpfile_path(const char *name) {
    static char buf[8][128];
    static int k;
    k = (k + 1) % 8;
    snprintf(buf[k], sizeof buf[k], "%s/%s", TMPDIR_, name);
    return buf[k];
}

static int write_raw(const char *path, const float *x, size_t n) {
    FILE *f = fopen(path, "wb");
    if (!f) return -1;
    size_t w = fwrite(x, sizeof *x, n, f);
    return fclose(f) || w != n ? -1 : 0;
}

/* Runs a peer command and reads the number it prints; NAN when it fails. */
static double peer_seconds(const char *args) {
    char cmd[1024];
    snprintf(cmd, sizeof cmd, PEER " %s", args);
    FILE *p = popen(cmd, "r");
    if (!p) return NAN;
    double t = NAN;
    if (fscanf(p, "%lf", &t) != 1) t = NAN;
    if (pclose(p) != 0) t = NAN;
    return t;
}

static int wanted(const char *filter, const char *name) { return !filter[0] || !strncmp(filter, name, strlen(filter)); }

/* A torus and a sphere blended by min: a closed surface with a hole and
 * curvature of both signs, sampled on n^3 points in [-0.55, 0.55]^3. */
static float *analytic_field(size_t n) {
    float *v = malloc(n * n * n * sizeof *v);
    double h = 1.1 / (double)(n - 1);
    for (size_t z = 0; z < n; z++)
        for (size_t y = 0; y < n; y++)
            for (size_t x = 0; x < n; x++) {
                double px = -0.55 + h * x, py = -0.55 + h * y, pz = -0.55 + h * z;
                double q = sqrt(px * px + pz * pz) - 0.3, torus = sqrt(q * q + py * py) - 0.1;
                double sphere = sqrt(px * px + (py - 0.2) * (py - 0.2) + pz * pz) - 0.22;
                v[(z * n + y) * n + x] = (float)fmin(torus, sphere);
            }
    return v;
}

static void bench_mc(size_t n) {
    float *v = analytic_field(n);
    char name[32];
    snprintf(name, sizeof name, "mc%zu.f32", n);
    const char *path = tmpfile_path(name);
    write_raw(path, v, n * n * n);
    double h = 1.1 / (double)(n - 1);
    mc_grid g = {v, n, n, n, {-0.55, -0.55, -0.55}, {h, h, h}, 0.0, 0};
    double best = 1e30;
    size_t nf = 0;
    for (int rep = 0; rep < 4; rep++) {
        mesh m;
        mesh_init(&m);
        ts_err e = {0};
        double t0 = ts_now();
        mc_extract(&g, &m, &e);
        double t = ts_now() - t0;
        if (rep && t < best) best = t; /* the first run pays for the case table and page faults */
        nf = m.nf;
        mesh_free(&m);
    }
    char args[256];
    snprintf(args, sizeof args, "mc %s %zu", path, n);
    double tp = peer_seconds(args);
    printf("bench marching_cubes_%zu ours=%.1fms peer=skimage.marching_cubes peer_value=%.1fms speedup=%.2f faces=%zu\n", n, best * 1e3,
           tp * 1e3, tp / best, nf);
    free(v);
}

/* Watertight versions of the furniture, normalised to the canonical frame. */
static int load_closed(mesh *out, int k, double voxel) {
    char path[256];
    snprintf(path, sizeof path, "tests/data/real-furniture/%s.obj", MESHES[k]);
    mesh m;
    ts_err e = {0};
    if (mesh_read(&m, path, &e)) { fprintf(stderr, "bench: %s\n", e.msg); return -1; }
    mesh_normalize(&m, 1.0);
    vdb_mesh w;
    char msg[256];
    int rc = vdb_watertight(m.v, m.nv, m.f, m.nf, voxel, voxel, 0.0, &w, msg, sizeof msg);
    mesh_free(&m);
    if (rc) { fprintf(stderr, "bench: watertight %s: %s\n", path, msg); return -1; }
    mesh_init(out);
    for (size_t i = 0; i < w.nv; i++) mesh_vertex(out, w.v[3 * i], w.v[3 * i + 1], w.v[3 * i + 2]);
    for (size_t i = 0; i < w.nf; i++) mesh_tri(out, w.f[3 * i], w.f[3 * i + 1], w.f[3 * i + 2]);
    vdb_mesh_free(&w);
    return out->oom ? -1 : 0;
}

static void bench_chamfer(const mesh *a, const mesh *b) {
    size_t n = 2048;
    float *pa = malloc(n * 3 * sizeof *pa), *pb = malloc(n * 3 * sizeof *pb);
    ts_rng r;
    ts_err e = {0};
    rng_seed(&r, 7);
    surface_sample(a, n, &r, pa, NULL, &e);
    surface_sample(b, n, &r, pb, NULL, &e);
    const char *fa = tmpfile_path("cha.f32"), *fb = tmpfile_path("chb.f32");
    write_raw(fa, pa, 3 * n);
    write_raw(fb, pb, 3 * n);
    double tb = 1e30, tt = 1e30, cb = 0, ct = 0;
    for (int rep = 0; rep < 20; rep++) {
        double t0 = ts_now();
        cb = chamfer_one_sided_brute(pa, n, pb, n) + chamfer_one_sided_brute(pb, n, pa, n);
        double t1 = ts_now();
        kdtree ka, kb;
        kd_build(&ka, pa, n, &e);
        kd_build(&kb, pb, n, &e);
        ct = chamfer_one_sided_tree(pa, n, &kb) + chamfer_one_sided_tree(pb, n, &ka);
        kd_free(&ka);
        kd_free(&kb);
        double t2 = ts_now();
        if (t1 - t0 < tb) tb = t1 - t0;
        if (t2 - t1 < tt) tt = t2 - t1;
    }
    char args[512];
    snprintf(args, sizeof args, "chamfer %s %s %zu", fa, fb, n);
    double tp = peer_seconds(args);
    /* chamfer() takes the vector loop at this size; the tree line shows why */
    printf("bench chamfer_2048 ours=%.3fms peer=scipy.cKDTree peer_value=%.3fms speedup=%.1f value=%.6g\n", tb * 1e3, tp * 1e3, tp / tb, cb);
    printf("bench chamfer_2048_kdtree ours=%.3fms peer=scipy.cKDTree peer_value=%.3fms speedup=%.1f value=%.6g\n", tt * 1e3, tp * 1e3, tp / tt,
           ct);
    free(pa);
    free(pb);
}

/* 100 outputs against 1,000 references, 2,048 points each: the furniture
 * stretched per axis and shifted, so nearest references are not trivial. */
static void bench_mmd(mesh *closed) {
    size_t nq = 100, nr = 1000, n = 2048;
    float *q = malloc(nq * n * 3 * sizeof *q), *rf = malloc(nr * n * 3 * sizeof *rf);
    ts_rng r;
    ts_err e = {0};
    rng_seed(&r, 11);
    float *base[NMESH];
    for (int k = 0; k < NMESH; k++) {
        base[k] = malloc(n * 3 * sizeof(float));
        surface_sample(&closed[k], n, &r, base[k], NULL, &e);
    }
    for (size_t c = 0; c < nq + nr; c++) {
        float *dst = c < nq ? q + c * n * 3 : rf + (c - nq) * n * 3;
        const float *src = base[rng_int(&r, 0, NMESH - 1)];
        double s[3], t[3];
        for (int d = 0; d < 3; d++) { s[d] = rng_range(&r, 0.8, 1.2); t[d] = rng_range(&r, -0.03, 0.03); }
        for (size_t i = 0; i < n; i++)
            for (int d = 0; d < 3; d++) dst[3 * i + d] = (float)(src[3 * i + d] * s[d] + t[d] + 0.002 * rng_normal(&r));
    }
    const float **qp = malloc(nq * sizeof *qp), **rp = malloc(nr * sizeof *rp);
    for (size_t i = 0; i < nq; i++) qp[i] = q + i * n * 3;
    for (size_t i = 0; i < nr; i++) rp[i] = rf + i * n * 3;
    double mmd = 0, t0 = ts_now();
    mmd_chamfer(qp, nq, rp, nr, n, &mmd, NULL, &e);
    double to = ts_now() - t0;
    /* every pair, by our own brute loop and by cKDTree, timed on a sample */
    size_t sample = 200;
    t0 = ts_now();
    volatile double sink = 0;
    for (size_t k = 0; k < sample; k++) sink += chamfer_one_sided_brute(qp[k % nq], n, rp[k], n) + chamfer_one_sided_brute(rp[k], n, qp[k % nq], n);
    double brute_pair = (ts_now() - t0) / (double)sample;
    (void)sink; /* only there so the loop is not optimised away */
    const char *fq = tmpfile_path("mq.f32"), *fr = tmpfile_path("mr.f32");
    write_raw(fq, q, nq * n * 3);
    write_raw(fr, rf, sample * n * 3);
    char args[512];
    snprintf(args, sizeof args, "mmd_pairs %s %s %zu %zu", fq, fr, n, sample);
    double tp = peer_seconds(args) * (double)(nq * nr);
    printf("bench mmd_100x1000 ours=%.2fs peer=scipy.cKDTree-every-pair peer_value=%.0fs speedup=%.0f mmd=%.6g\n", to, tp, tp / to, mmd);
    printf("bench mmd_100x1000_unpruned ours=%.2fs peer=brute-every-pair peer_value=%.1fs speedup=%.1f\n", to, brute_pair * (double)(nq * nr),
           brute_pair * (double)(nq * nr) / to);
    for (int k = 0; k < NMESH; k++) free(base[k]);
    free(q);
    free(rf);
    free(qp);
    free(rp);
}

typedef struct {
    const float *p;
    float *occ;
    const bvh *b;
    const vdb_levelset *ls;
    double near;
} occ_job;

static void occ_accel(void *ctx, size_t begin, size_t end, int thread) {
    (void)thread;
    occ_job *J = ctx;
    for (size_t i = begin; i < end; i++) {
        float s = vdb_levelset_value(J->ls, J->p + 3 * i);
        J->occ[i] = fabsf(s) > J->near ? (s < 0) : (float)bvh_inside(J->b, J->p + 3 * i);
    }
}

static void occ_exact(void *ctx, size_t begin, size_t end, int thread) {
    (void)thread;
    occ_job *J = ctx;
    for (size_t i = begin; i < end; i++) J->occ[i] = (float)bvh_inside(J->b, J->p + 3 * i);
}

/* Occupancy of the sample stage's point mix (half uniform, half near the
 * surface) on one closed chair, one thread. */
static void bench_occupancy(const mesh *m, double voxel) {
    size_t n = 200000, nu = n / 2;
    float *p = malloc(n * 3 * sizeof *p), *o1 = malloc(n * sizeof *o1), *o2 = malloc(n * sizeof *o2);
    ts_rng r;
    ts_err e = {0};
    rng_seed(&r, 3);
    for (size_t i = 0; i < 3 * nu; i++) p[i] = (float)rng_range(&r, -0.55, 0.55);
    surface_sample(m, n - nu, &r, p + 3 * nu, NULL, &e);
    for (size_t i = 3 * nu; i < 3 * n; i++) p[i] += (float)(0.01 * rng_normal(&r));
    char msg[256];
    double t0 = ts_now();
    vdb_levelset *ls = vdb_levelset_new(m->v, m->nv, m->f, m->nf, voxel, 3.0, msg, sizeof msg);
    bvh b;
    bvh_build(&b, m, &e);
    double tbuild = ts_now() - t0;
    occ_job J = {p, o1, &b, ls, 2 * voxel};
    t0 = ts_now();
    ts_parallel_for(n, 1, occ_accel, &J);
    double ta = ts_now() - t0;
    J.occ = o2;
    t0 = ts_now();
    ts_parallel_for(n, 1, occ_exact, &J);
    double te = ts_now() - t0;
    size_t differ = 0;
    for (size_t i = 0; i < n; i++) differ += o1[i] != o2[i];
    printf("bench occupancy_queries ours=%.2fMq/s peer=bvh-ray-parity-every-point peer_value=%.2fMq/s speedup=%.2f build=%.0fms differ=%zu\n",
           n / ta * 1e-6, n / te * 1e-6, te / ta, tbuild * 1e3, differ);
    vdb_levelset_free(ls);
    bvh_free(&b);
    free(p);
    free(o1);
    free(o2);
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Median seconds per shape over the furniture. */
static void bench_watertight(double voxel, const char *label) {
    double ours[NMESH], peer[NMESH];
    for (int k = 0; k < NMESH; k++) {
        char path[256], msg[256];
        snprintf(path, sizeof path, "tests/data/real-furniture/%s.obj", MESHES[k]);
        mesh m;
        ts_err e = {0};
        if (mesh_read(&m, path, &e)) { fprintf(stderr, "bench: %s\n", e.msg); return; }
        mesh_normalize(&m, 1.0);
        vdb_mesh w;
        double t0 = ts_now();
        if (vdb_watertight(m.v, m.nv, m.f, m.nf, voxel, voxel, 0.0, &w, msg, sizeof msg)) return;
        ours[k] = ts_now() - t0;
        vdb_mesh_free(&w);
        t0 = ts_now();
        vdb_levelset *ls = vdb_levelset_new(m.v, m.nv, m.f, m.nf, voxel, 3.0, msg, sizeof msg);
        peer[k] = ts_now() - t0;
        vdb_levelset_free(ls);
        mesh_free(&m);
    }
    qsort(ours, NMESH, sizeof(double), cmp_double);
    qsort(peer, NMESH, sizeof(double), cmp_double);
    double to = 0.5 * (ours[2] + ours[3]), tp = 0.5 * (peer[2] + peer[3]);
    printf("bench watertight_%s ours=%.3fs/shape peer=openvdb.meshToLevelSet peer_value=%.3fs/shape speedup=%.2f\n", label, to, tp, tp / to);
}

int main(int argc, char **argv) {
    const char *filter = argc > 1 ? argv[1] : "";
    const char *names[] = {"marching_cubes", "chamfer", "mmd", "occupancy", "watertight"};
    int any = 0;
    for (int i = 0; i < 5; i++) any |= wanted(filter, names[i]);
    if (!any) return 0;
    snprintf(TMPDIR_, sizeof TMPDIR_, "/tmp/ts-bench-geom-XXXXXX");
    if (!mkdtemp(TMPDIR_)) return 1;
    if (wanted(filter, "marching_cubes")) { bench_mc(128); bench_mc(256); }
    if (wanted(filter, "watertight")) { bench_watertight(1.0 / 128, "1_128"); bench_watertight(1.0 / 256, "1_256"); }
    if (wanted(filter, "chamfer") || wanted(filter, "mmd") || wanted(filter, "occupancy")) {
        mesh closed[NMESH];
        for (int k = 0; k < NMESH; k++)
            if (load_closed(&closed[k], k, 1.0 / 128)) return 1;
        if (wanted(filter, "chamfer")) bench_chamfer(&closed[0], &closed[2]);
        if (wanted(filter, "occupancy")) bench_occupancy(&closed[0], 1.0 / 256);
        if (wanted(filter, "mmd")) bench_mmd(closed);
        for (int k = 0; k < NMESH; k++) mesh_free(&closed[k]);
    }
    char cmd[128];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", TMPDIR_);
    if (system(cmd)) return 1;
    return 0;
}
