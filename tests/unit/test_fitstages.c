/* fit and normalize as a user runs them: a sphere and a cube fitted to
 * IoU >= 0.97; a fitted synth chair decoded and meshed close to its
 * surface; stage B independent of the thread count; SIGTERM in stage A and
 * SIGKILL in stage B resumed to the same bytes; normalize's inverse, reused
 * statistics, and bad inputs. */
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "core/tsv.h"
#include "geom/bvh.h"
#include "geom/chamfer.h"
#include "geom/meshops.h"
#include "geom/mcubes.h"
#include "geom/meshset.h"
#include "geom/surface.h"
#include "nn/arena.h"
#include "nn/h5.h"
#include "nn/mlp.h"
#include "testhelp.h"
#include "teststage.h"
#include "testshapes.h"

static char D[64] = "/tmp/ts-fitstages-XXXXXX";
static const char *BIN = "bin";




static double fits_iou(const char *dir, const char *id) {
    char p[512];
    snprintf(p, sizeof p, "%s/fits.tsv", dir);
    tsv_table t;
    ts_err e = {0};
    if (tsv_read(&t, p, &e)) return -1;
    double v = -1;
    char **row = tsv_find(&t, id);
    if (row) v = atof(row[tsv_col(&t, "iou")]);
    tsv_free(&t);
    return v;
}

#define FIT_SMALL "--param resolution=16 --param channels=4 --param fourier_features=16 --param hidden=64 --param points_per_step=1024"

/* one stage-B fit on 2 threads with the N+1-th allocation failing: its
 * exit status; *clean when it completed, or ended in exit 3 with a message
 * and nothing published */
static int fit_b_with_failure(long n, const char *fit, int *clean) {
    int rc = sh("TS_FAIL_ALLOC_AFTER=%ld %s/trishift-fit --in samples=%s/cs --in decoder=%s/fc --out triplanes=%s/oom %s --param steps_b=5 --threads 2 "
                "--progress none >%s/oom.log 2>&1",
                n, BIN, D, D, D, fit, D);
    char p[300];
    snprintf(p, sizeof p, "%s/oom", D);
    int published = fs_exists(p);
    *clean = rc == 0 || (rc == 3 && !published && sh("grep -q 'out of memory' %s/oom.log", D) == 0);
    if (!*clean) printf("  TS_FAIL_ALLOC_AFTER=%ld: exit %d, published %d\n", n, rc, published);
    sh("rm -rf %s/oom %s/oom.partial", D, D);
    return rc;
}

/* allocation failures swept over a stage-B fit: the count that completes is
 * found by doubling and bisection; then 16 points below it and each of the
 * last 24 (the threads' decoder buffers, the batches, the outputs) */
static void stage_b_alloc_failures(const char *fit) {
    int clean, bad = 0, failed = 0;
    long total = 1;
    while (total < (1L << 22) && fit_b_with_failure(total, fit, &clean) != 0) bad += !clean, failed++, total *= 2;
    for (long lo = total / 2; total - lo > 1;) {
        long mid = (lo + total) / 2;
        int rc = fit_b_with_failure(mid, fit, &clean);
        bad += !clean, failed += rc == 3;
        if (rc == 0) total = mid;
        else lo = mid;
    }
    long last = total > 24 ? total - 24 : 0, step = last / 16 > 0 ? last / 16 : 1;
    for (long n = 0; n < total; n = n < last ? (n + step < last ? n + step : last) : n + 1) {
        int rc = fit_b_with_failure(n, fit, &clean);
        bad += !clean, failed += rc == 3;
    }
    printf("  stage B allocation failures: the run makes %ld; %d runs with one failing ended in exit 3\n", total, failed);
    CHECK("allocation failures in fit's stage B threads: exit 3 with a message and nothing published each time", bad == 0 && failed > 16, "%d bad, %d failed",
          bad, failed);
}

/* sphere and cube: the analytic shapes of the fit */
static void test_analytic(void) {
    char dir[512];
    snprintf(dir, sizeof dir, "%s/shapes", D);
    mesh m;
    ts_err e = {0};
    meshset_row rows[2] = {{"sphere", "ball", "", "test", "train", "-", 0, 0}, {"cube", "box", "", "test", "train", "-", 0, 0}};
    uv_sphere(&m, 0.4, 64, 32);
    meshset_put_mesh(dir, &rows[0], &m, &e);
    mesh_free(&m);
    mesh_init(&m);
    mesh_box(&m, 0, 0, 0, 0.35, 0.35, 0.35);
    meshset_put_mesh(dir, &rows[1], &m, &e);
    mesh_free(&m);
    meshset_write_index(dir, rows, 2, &e);
    int rc = sh("%s/trishift-sample --in meshes=%s/shapes --out samples=%s/s --param uniform=20000 --param near_surface=20000 --progress none "
                ">/dev/null 2>&1",
                BIN, D, D);
    rc |= sh("%s/trishift-fit --in samples=%s/s --out triplanes=%s/fa " FIT_SMALL " --param subset=2 --param steps_a=500 --param steps_b=0 "
             "--progress none >%s/fa.log 2>&1",
             BIN, D, D, D);
    CHECK("sample + fit of a sphere and a cube run", rc == 0, "rc %d (see %s/fa.log)", rc, D);
    char out[512];
    snprintf(out, sizeof out, "%s/fa", D);
    double is = fits_iou(out, "sphere"), ic = fits_iou(out, "cube");
    CHECK("sphere fits to IoU >= 0.97 on held-out points", is >= 0.97, "IoU %.4f", is);
    CHECK("cube fits to IoU >= 0.97 on held-out points", ic >= 0.97, "IoU %.4f", ic);

    /* the layout of triplanes.h5 */
    char p[600];
    snprintf(p, sizeof p, "%s/fa/triplanes.h5", D);
    h5file f;
    int rank = 0;
    size_t dims[H5T_MAX_RANK] = {0};
    double R = 0;
    char **ids = NULL;
    size_t nid = 0;
    int ok = !h5_open_read(&f, p, &e) && !h5_shape(&f, "planes", &rank, dims, &e) && !h5_get_attr_f64(&f, "R", &R, &e) &&
             !h5_read_strings(&f, "ids", &ids, &nid, &e) && h5_exists(&f, "decoder/fc1.weight") && h5_exists(&f, "domains") &&
             h5_exists(&f, "splits");
    CHECK("triplanes.h5: /planes [2,3,4,16,16], /ids, /domains, /splits, /decoder, attributes",
          ok && rank == 5 && dims[0] == 2 && dims[1] == 3 && dims[2] == 4 && dims[3] == 16 && R == 16 && nid == 2 && !strcmp(ids[0], "sphere"),
          "%s", e.msg);
    h5_free_strings(ids, nid);
    h5_close(&f);

    /* a shape whose samples are missing is rejected with the reason; the others are fitted */
    rc = sh("mkdir -p %s/sb && cp %s/s/index.tsv %s/sb/ && ln -s %s/s/sphere.vdb %s/s/cube.vdb %s/sb/ && "
            "printf 'ghost\\tball\\ttrain\\tghost.vdb\\t10\\t5\\t0.5\\t-\\t0.5\\t0\\tmesh\\n' >> %s/sb/index.tsv && "
            "%s/trishift-fit --in samples=%s/sb --out triplanes=%s/fr " FIT_SMALL " --param subset=2 --param steps_a=20 --param steps_b=0 "
            "--progress none >/dev/null 2>&1",
            D, D, D, D, D, D, D, BIN, D, D);
    char rp[512], *rj = NULL;
    size_t rl = 0;
    snprintf(rp, sizeof rp, "%s/fr/rejects.tsv", D);
    fs_read_all(rp, 1 << 20, &rj, &rl, &e);
    CHECK("missing samples: the shape goes to rejects.tsv with the reason, the rest are fitted",
          rc == 0 && rj && strstr(rj, "ghost\t") && strstr(rj, "ghost.vdb") && fits_iou(out, "sphere") > 0, "rc %d: %s", rc, rj ? rj : "");
    free(rj);
}

/* A synth chair: fitted, decoded on a grid, meshed by marching cubes, and
 * compared with its watertight mesh. Also: stage B against the decoder,
 * thread counts, resume after SIGTERM (stage A) and SIGKILL (stage B). */
static void test_chair_and_resume(void) {
    int rc = sh("%s/trishift-synth --out meshes=%s/syn --out counterparts=%s/syn_cp --param kind=armchair --param count=4 --param test_fraction=0 --progress none >/dev/null 2>&1 && "
                "%s/trishift-watertight --in meshes=%s/syn --out meshes=%s/wt --param voxel=0.0078125 --progress none >/dev/null 2>&1 && "
                "%s/trishift-sample --in meshes=%s/wt --out samples=%s/cs --param uniform=20000 --param near_surface=20000 --progress none >/dev/null 2>&1",
                BIN, D, D, BIN, D, D, BIN, D, D);
    CHECK("synth chairs made watertight and sampled", rc == 0, "rc %d", rc);
    const char *fit = "--param resolution=32 --param channels=4 --param fourier_features=16 --param hidden=64 --param points_per_step=1024 "
                      "--param tv=3 --param checkpoint_every=20";
    rc = sh("%s/trishift-fit --in samples=%s/cs --out triplanes=%s/fc %s --param subset=2 --param steps_a=300 --param steps_b=150 --threads 2 "
            "--progress none >%s/fc.log 2>&1",
            BIN, D, D, fit, D);
    CHECK("fit of four chairs runs (2 in stage A, 2 in stage B)", rc == 0, "rc %d", rc);

    /* decode armchair-0000 on a 64^3 grid and mesh it */
    char p[600];
    snprintf(p, sizeof p, "%s/fc/triplanes.h5", D);
    h5file f;
    ts_err e = {0};
    float *planes = NULL;
    size_t n;
    char **ids = NULL;
    size_t nid = 0;
    decoder dec;
    int ok = !h5_open_read(&f, p, &e) && !h5_read_f32(&f, "planes", &planes, &n, NULL, NULL, &e) && !h5_read_strings(&f, "ids", &ids, &nid, &e);
    h5_close(&f);
    ok = ok && !decoder_build(&dec, 4, 32, 16, 64, 0, &e) && !arena_load(dec.a, p, "decoder", NULL, &e);
    CHECK("the decoder loads from triplanes.h5 by name", ok, "%s", e.msg);
    if (!ok) return;
    size_t G = 64, k0 = 0;
    for (size_t k = 0; k < nid; k++)
        if (!strcmp(ids[k], "armchair-0000")) k0 = k;
    float *pts = malloc(G * G * G * 3 * sizeof *pts), *val = malloc(G * G * G * sizeof *val);
    double h = 1.1 / (double)(G - 1);
    for (size_t z = 0; z < G; z++)
        for (size_t y = 0; y < G; y++)
            for (size_t x = 0; x < G; x++) {
                float *q = pts + 3 * ((z * G + y) * G + x);
                q[0] = (float)(-0.55 + h * x), q[1] = (float)(-0.55 + h * y), q[2] = (float)(-0.55 + h * z);
            }
    float *y = decoder_forward(&dec, planes + k0 * 3 * 4 * 32 * 32, pts, G * G * G);
    memcpy(val, y, G * G * G * sizeof *val);
    mc_grid g = {val, G, G, G, {-0.55, -0.55, -0.55}, {h, h, h}, 0.5, 1};
    mesh out, ref;
    mesh_init(&out);
    mc_extract(&g, &out, &e);
    snprintf(p, sizeof p, "%s/wt/meshes/armchair-0000.ply", D);
    int rr = mesh_read_ply(&ref, p, &e);
    double cd = 1;
    if (!rr && out.nf) {
        size_t ns = 4096;
        float *a = malloc(ns * 3 * sizeof *a), *b = malloc(ns * 3 * sizeof *b);
        ts_rng r;
        rng_seed(&r, 1);
        surface_sample(&ref, ns, &r, a, NULL, &e);
        surface_sample(&out, ns, &r, b, NULL, &e);
        cd = chamfer_one_sided(a, ns, b, ns, &e); /* from the true surface to the decoded one */
        free(a), free(b);
        mesh_free(&ref);
    }
    printf("  decoded chair: %zu faces, one-sided Chamfer %.3g\n", out.nf, cd);
    CHECK("a decoded, meshed synth chair lies within Chamfer 2e-3 (mean squared distance) of its surface", cd < 2e-3, "Chamfer %.3g", cd);
    mesh_free(&out);
    free(pts), free(val), free(planes);
    h5_free_strings(ids, nid);
    decoder_free(&dec);

    /* stage B only, against that decoder: 1 and 2 threads give the same bytes */
    rc = sh("%s/trishift-fit --in samples=%s/cs --in decoder=%s/fc --out triplanes=%s/b1 %s --param steps_b=60 --threads 1 --progress none >/dev/null 2>&1",
            BIN, D, D, D, fit);
    rc |= sh("%s/trishift-fit --in samples=%s/cs --in decoder=%s/fc --out triplanes=%s/b2 %s --param steps_b=60 --threads 2 --progress none >/dev/null 2>&1",
             BIN, D, D, D, fit);
    char a1[512], a2[512];
    snprintf(a1, sizeof a1, "%s/b1/triplanes.h5", D);
    snprintf(a2, sizeof a2, "%s/b2/triplanes.h5", D);
    CHECK("stage B against a decoder: 1 and 2 threads give the same bytes", rc == 0 && same_file(a1, a2), "rc %d", rc);
    stage_b_alloc_failures(fit);

    /* a decoder of another size is refused, naming both */
    rc = sh("%s/trishift-fit --in samples=%s/cs --in decoder=%s/fc --out triplanes=%s/bad --param resolution=16 --progress none >%s/bad.log 2>&1", BIN,
            D, D, D, D);
    char *log = NULL;
    size_t ln = 0;
    snprintf(p, sizeof p, "%s/bad.log", D);
    fs_read_all(p, 1 << 20, &log, &ln, &e);
    snprintf(p, sizeof p, "%s/bad", D);
    CHECK("a decoder for R=32 refused for an R=16 fit: exit 2, both named, no output", rc == 2 && log && strstr(log, "R=32") && strstr(log, "R=16") && !fs_exists(p),
          "rc %d: %s", rc, log ? log : "");
    free(log);

    /* SIGTERM in stage A -> 75 with a checkpoint; resume -> the uninterrupted bytes */
    rc = sh("TS_TERM_AT=fit.stage_a.step:100 %s/trishift-fit --in samples=%s/cs --out triplanes=%s/r1 %s --param subset=2 --param steps_a=300 "
            "--param steps_b=150 --threads 2 --progress lines >%s/r1.log 2>&1",
            BIN, D, D, fit, D);
    char *alog = NULL;
    size_t al = 0;
    snprintf(p, sizeof p, "%s/r1.log", D);
    fs_read_all(p, 1 << 20, &alog, &al, &e);
    CHECK("SIGTERM in stage A after step 100 (TS_TERM_AT): exit 75, interrupted in stage A", rc == 75 && alog && strstr(alog, "interrupted"), "rc %d: %s", rc,
          alog ? alog : "");
    free(alog);
    /* killed right after stage B records its first shape, the other one in flight */
    rc = sh("TS_KILL_AT=fit.stage_b.shape:1 %s/trishift-fit --in samples=%s/cs --out triplanes=%s/r1 %s --param subset=2 --param steps_a=300 "
            "--param steps_b=150 --threads 2 --resume --progress none >%s/r1b.log 2>&1",
            BIN, D, D, fit, D);
    char *donelog = NULL;
    size_t dl = 0;
    snprintf(p, sizeof p, "%s/r1.partial/.done.tsv", D);
    fs_read_all(p, 1 << 20, &donelog, &dl, &e);
    snprintf(p, sizeof p, "%s/r1", D);
    CHECK("resumed, then SIGKILL in stage B after one shape: exit 137, a stage-B shape recorded, no output published",
          rc == 137 && donelog && strstr(donelog, "\tB\t") && !fs_exists(p), "rc %d: %s", rc, donelog ? donelog : "(no record)");
    free(donelog);
    rc = sh("%s/trishift-fit --in samples=%s/cs --out triplanes=%s/r1 %s --param subset=2 --param steps_a=300 --param steps_b=150 --threads 2 --resume "
            "--progress none >>%s/r1c.log 2>&1",
            BIN, D, D, fit, D);
    snprintf(a1, sizeof a1, "%s/r1/triplanes.h5", D);
    snprintf(a2, sizeof a2, "%s/fc/triplanes.h5", D);
    CHECK("resumed twice: triplanes.h5 equals the uninterrupted run's, byte for byte", rc == 0 && same_file(a1, a2), "rc %d", rc);
    snprintf(a1, sizeof a1, "%s/r1/fits.tsv", D);
    snprintf(a2, sizeof a2, "%s/fc/fits.tsv", D);
    CHECK("... and fits.tsv too", same_file(a1, a2), "differ");

    /* damaged files: triplanes.h5 cut short, empty and overwritten; sample files likewise */
    const char *damage[] = {"head -c 4000 %s/fc/triplanes.h5 > %s/bad_%d/triplanes.h5", ": > %s/bad_%d/triplanes.h5",
                            "yes 'not an hdf5 file' | head -c 4000 > %s/bad_%d/triplanes.h5"};
    for (int k = 0; k < 3; k++) {
        char cmd[1024], lp[600];
        if (k == 0) snprintf(cmd, sizeof cmd, damage[0], D, D, k);
        else snprintf(cmd, sizeof cmd, damage[k], D, k);
        int drc = sh("mkdir -p %s/bad_%d && cp %s/fc/fits.tsv %s/fc/rejects.tsv %s/bad_%d/ && %s && %s/trishift-normalize --in triplanes=%s/bad_%d --out planes=%s/badn_%d "
                     "--progress none >%s/badn_%d.log 2>&1",
                     D, k, D, D, D, k, cmd, BIN, D, k, D, k, D, k);
        snprintf(lp, sizeof lp, "%s/badn_%d.log", D, k);
        char *bl = NULL;
        size_t bn = 0;
        fs_read_all(lp, 1 << 20, &bl, &bn, &e);
        snprintf(lp, sizeof lp, "%s/badn_%d", D, k);
        char what[160];
        snprintf(what, sizeof what, "a %s triplanes.h5: exit 2 naming the file as damaged, nothing published", k == 0 ? "cut-short" : k == 1 ? "empty" : "overwritten");
        CHECK(what, drc == 2 && bl && strstr(bl, "triplanes.h5: not a readable HDF5 file (empty, truncated or damaged?)") && !fs_exists(lp), "rc %d: %s", drc,
              bl ? bl : "");
        free(bl);
    }
    int drc = sh("rm -rf %s/csbad && cp -r %s/cs %s/csbad && head -c 3000 %s/cs/armchair-0000.vdb > %s/csbad/armchair-0000.vdb && : > %s/csbad/armchair-0001.vdb && "
                 "yes 'not a vdb file' | head -c 4000 > %s/csbad/armchair-0002.vdb && "
                 "%s/trishift-fit --in samples=%s/csbad --out triplanes=%s/fbad %s --param subset=1 --param steps_a=20 --param steps_b=10 --progress none >/dev/null 2>&1",
                 D, D, D, D, D, D, D, BIN, D, D, fit);
    snprintf(p, sizeof p, "%s/fbad/rejects.tsv", D);
    char *rj = NULL;
    size_t rjn = 0;
    fs_read_all(p, 1 << 20, &rj, &rjn, &e);
    int nbad = 0;
    for (char *q = rj; q && (q = strstr(q, "not a readable VDB samples file (empty, truncated or damaged?)")); q++) nbad++;
    CHECK("three damaged sample files (cut short, empty, overwritten): each rejected by name, the fit goes on with the fourth", drc == 0 && nbad == 3 &&
          strstr(rj, "armchair-0000") && strstr(rj, "armchair-0001") && strstr(rj, "armchair-0002"), "rc %d: %s", drc, rj ? rj : "");
    free(rj);

    /* sharded: a head (stage A), three shares of stage B (one of them empty), a merge */
    const char *tail = "--param subset=2 --param steps_a=300 --param steps_b=150 --progress none";
    rc = sh("%s/trishift-fit --in samples=%s/cs --out triplanes=%s/sh %s %s --shard head/3 --threads 2 >/dev/null 2>&1", BIN, D, D, fit, tail);
    for (int i = 0; i < 3 && !rc; i++)
        rc = sh("%s/trishift-fit --in samples=%s/cs --out triplanes=%s/s%d %s %s --shard %d/3 --shard-head triplanes=%s/sh --threads 1 >/dev/null 2>&1", BIN,
                D, D, i, fit, tail, i, D);
    CHECK("fit sharded 3 ways: the head and the three shares run", rc == 0, "rc %d", rc);
    rc = sh("%s/trishift-fit --in samples=%s/cs --out triplanes=%s/sm %s %s --shard merge/3 --shard-head triplanes=%s/sh --shard-part triplanes=%s/s0 "
            "--shard-part triplanes=%s/s1 >%s/sm.log 2>&1",
            BIN, D, D, fit, tail, D, D, D, D);
    snprintf(p, sizeof p, "%s/sm.log", D);
    char *mlog = NULL;
    size_t mlen = 0;
    fs_read_all(p, 1 << 20, &mlog, &mlen, &e);
    CHECK("a merge given two of its three shares: exit 2, says how many it needs", rc == 2 && mlog && strstr(mlog, "needs 3 --shard-part"), "rc %d: %s", rc,
          mlog ? mlog : "");
    free(mlog);
    rc = sh("%s/trishift-fit --in samples=%s/cs --out triplanes=%s/sm %s %s --shard merge/3 --shard-head triplanes=%s/sh --shard-part triplanes=%s/s0 "
            "--shard-part triplanes=%s/s1 --shard-part triplanes=%s/s2 >/dev/null 2>&1",
            BIN, D, D, fit, tail, D, D, D, D);
    const char *files[] = {"triplanes.h5", "fits.tsv", "rejects.tsv"};
    int same = rc == 0;
    for (int k = 0; k < 3 && same; k++) {
        snprintf(a1, sizeof a1, "%s/sm/%s", D, files[k]);
        snprintf(a2, sizeof a2, "%s/fc/%s", D, files[k]);
        same = same_file(a1, a2);
    }
    CHECK("the merge of the shares equals the unsharded fit byte for byte (triplanes.h5, fits.tsv, rejects.tsv)", same, "rc %d", rc);
    snprintf(p, sizeof p, "%s/sm/shapes.tsv", D);
    CHECK("... and holds nothing the unsharded output does not (no shapes.tsv)", !fs_exists(p), "%s exists", p);
    rc = sh("%s/trishift-normalize --help >/dev/null 2>&1 && %s/trishift-normalize --in triplanes=%s/fc --out planes=%s/nx --shard 0/2 >%s/nx.log 2>&1", BIN,
            BIN, D, D, D);
    snprintf(p, sizeof p, "%s/nx.log", D);
    fs_read_all(p, 1 << 20, &mlog, &mlen, &e);
    CHECK("--shard on a stage that cannot be sharded: exit 2, says so", rc == 2 && mlog && strstr(mlog, "cannot be sharded"), "rc %d: %s", rc, mlog ? mlog : "");
    free(mlog);
}

/* The wait policy (waitpolicy.h) through normalize, an OpenMP stage: beside more
 * runnable processes than cores a 2-thread run restarts itself once with sleeping
 * waits, says so, and writes the bytes of a quiet run; a user's own
 * OMP_WAIT_POLICY, or one thread, is left alone. */
static void test_wait_policy(void) {
    const char *env[4] = {"TS_RUNNABLE_OTHERS=0", "TS_RUNNABLE_OTHERS=3", "OMP_WAIT_POLICY=active TS_RUNNABLE_OTHERS=3", "TS_RUNNABLE_OTHERS=3"};
    int threads[4] = {2, 2, 2, 1}, rc[4], said[4];
    char logp[512], a[512], b[512];
    for (int k = 0; k < 4; k++) {
        snprintf(logp, sizeof logp, "%s/wp%d.log", D, k);
        rc[k] = sh("%s %s/trishift-normalize --in triplanes=%s/fc --out planes=%s/wp%d --threads %d --progress none >/dev/null 2>%s", env[k], BIN, D, D, k,
                   threads[k], logp);
        said[k] = file_has(logp, "OMP_WAIT_POLICY=passive");
    }
    snprintf(logp, sizeof logp, "%s/wp1.log", D);
    snprintf(a, sizeof a, "%s/wp0/planes.h5", D);
    snprintf(b, sizeof b, "%s/wp1/planes.h5", D);
    CHECK("a 2-thread stage beside 3 runnable processes on these cores sleeps while it waits (OMP_WAIT_POLICY=passive), says so, same bytes",
          rc[0] == 0 && rc[1] == 0 && said[1] && file_has(logp, "3 other runnable processes") && same_file(a, b), "exit %d %d", rc[0], rc[1]);
    CHECK("... but not when the user set OMP_WAIT_POLICY, nor with one thread, nor on a quiet machine", rc[2] == 0 && rc[3] == 0 && !said[0] && !said[2] && !said[3],
          "exit %d %d, said %d %d %d", rc[2], rc[3], said[0], said[2], said[3]);
}

static void test_normalize(void) {
    int rc = sh("%s/trishift-normalize --in triplanes=%s/fc --out planes=%s/n1 --param split=all --param smooth=median --progress none >/dev/null 2>&1 && "
                "%s/trishift-normalize --in triplanes=%s/fc --out planes=%s/n0 --param split=all --param smooth=none --progress none >/dev/null 2>&1 && "
                "%s/trishift-normalize --in triplanes=%s/b1 --in stats=%s/n1 --out planes=%s/n2 --progress none --metrics %s/n2.yaml >/dev/null 2>&1",
                BIN, D, D, BIN, D, D, BIN, D, D, D, D);
    CHECK("normalize runs (computed and reused statistics)", rc == 0, "rc %d", rc);
    char p[512];
    ts_err e = {0};
    float *orig = NULL, *y = NULL, *lo = NULL, *hi = NULL, *lo2 = NULL, *sm = NULL;
    size_t n, no, nc, ns;
    h5file f;
    snprintf(p, sizeof p, "%s/fc/triplanes.h5", D);
    int ok = !h5_open_read(&f, p, &e) && !h5_read_f32(&f, "planes", &orig, &no, NULL, NULL, &e);
    h5_close(&f);
    snprintf(p, sizeof p, "%s/n0/planes.h5", D);
    ok = ok && !h5_open_read(&f, p, &e) && !h5_read_f32(&f, "planes", &y, &n, NULL, NULL, &e) && !h5_read_f32(&f, "stats/lo", &lo, &nc, NULL, NULL, &e) &&
         !h5_read_f32(&f, "stats/hi", &hi, &nc, NULL, NULL, &e) && !h5_read_f32(&f, "smoothed", &sm, &ns, NULL, NULL, &e);
    h5_close(&f);
    CHECK("planes.h5 holds the planes, stats/lo and stats/hi per channel, smoothed counts", ok && n == no && nc == 4 && ns == 4, "%s", e.msg);
    if (!ok) return;
    /* invert: x = lo + (y + 1) / 2 (hi - lo) */
    double worst = 0, ymax = 0;
    size_t RR = 32 * 32;
    for (size_t i = 0; i < n; i++) {
        int c = (int)((i / RR) % 4);
        double x = lo[c] + ((double)y[i] + 1) / 2 * ((double)hi[c] - lo[c]);
        worst = fmax(worst, fabs(x - orig[i]) / fmax(1e-3, fabs(orig[i])));
        ymax = fmax(ymax, fabs(y[i]));
    }
    CHECK("normalize then invert gives the planes back (no smoothing)", worst < 1e-5, "relative error %.3g", worst);
    free(y), y = NULL;
    snprintf(p, sizeof p, "%s/n1/planes.h5", D);
    ok = !h5_open_read(&f, p, &e) && !h5_read_f32(&f, "planes", &y, &n, NULL, NULL, &e);
    h5_close(&f);
    double m1 = 0;
    for (size_t i = 0; ok && i < n; i++) m1 = fmax(m1, fabs(y[i]));
    CHECK("with smoothing every value lies in [-threshold, threshold]", ok && m1 <= 1.0, "max %.4f (unsmoothed max %.4f)", m1, ymax);
    /* the replaced values themselves, computed here from the unsmoothed scaling (n0):
     * the median of the 3x3 neighbourhood (centre included, clipped at the border;
     * an even count takes the mean of the middle two), or the mean of the eight
     * neighbours weighted exp(-(di^2 + dj^2) / 2); clamped to +-1; others unchanged */
    rc = sh("%s/trishift-normalize --in triplanes=%s/fc --out planes=%s/n4 --param split=all --param smooth=gaussian --progress none >/dev/null 2>&1",
            BIN, D, D);
    float *y0 = NULL, *yg = NULL;
    size_t n0c = 0, ngc = 0;
    snprintf(p, sizeof p, "%s/n0/planes.h5", D);
    int ok0 = !h5_open_read(&f, p, &e) && !h5_read_f32(&f, "planes", &y0, &n0c, NULL, NULL, &e);
    h5_close(&f);
    snprintf(p, sizeof p, "%s/n4/planes.h5", D);
    ok0 = ok0 && rc == 0 && !h5_open_read(&f, p, &e) && !h5_read_f32(&f, "planes", &yg, &ngc, NULL, NULL, &e);
    h5_close(&f);
    double wmed = 0, wgau = 0;
    long replaced = 0;
    for (size_t pl = 0; ok && ok0 && n0c == n && ngc == n && pl < n / RR; pl++) {
        const float *a = y0 + pl * RR;
        for (int i = 0; i < 32; i++)
            for (int j = 0; j < 32; j++) {
                double want_m = a[i * 32 + j], want_g = want_m;
                if (fabs(a[i * 32 + j]) > 1.0) {
                    double v[9], ws = 0, sg = 0;
                    int k = 0;
                    for (int di = -1; di <= 1; di++)
                        for (int dj = -1; dj <= 1; dj++) {
                            int u = i + di, w = j + dj;
                            if (u < 0 || w < 0 || u >= 32 || w >= 32) continue;
                            v[k++] = a[u * 32 + w];
                            if (di || dj) ws += exp(-0.5 * (di * di + dj * dj)), sg += exp(-0.5 * (di * di + dj * dj)) * a[u * 32 + w];
                        }
                    for (int x = 1; x < k; x++)
                        for (int z = x; z > 0 && v[z - 1] > v[z]; z--) { double t = v[z]; v[z] = v[z - 1]; v[z - 1] = t; }
                    want_m = k % 2 ? v[k / 2] : 0.5 * (v[k / 2 - 1] + v[k / 2]);
                    want_g = sg / ws;
                    want_m = want_m > 1 ? 1 : want_m < -1 ? -1 : want_m;
                    want_g = want_g > 1 ? 1 : want_g < -1 ? -1 : want_g;
                    replaced++;
                }
                wmed = th_fmax(wmed, fabs(y[pl * RR + i * 32 + j] - want_m));
                wgau = th_fmax(wgau, fabs(yg[pl * RR + i * 32 + j] - want_g));
            }
    }
    printf("  smoothing: %ld values replaced; median off by %.3g, gaussian by %.3g at most\n", replaced, wmed, wgau);
    CHECK("median smoothing replaces exactly the extreme values by their clamped 3x3 median (computed here)", ok0 && replaced > 0 && wmed < 1e-6,
          "%ld replaced, error %.3g", replaced, wmed);
    CHECK("gaussian smoothing: the clamped weighted mean of the eight neighbours (computed here)", ok0 && replaced > 0 && wgau < 1e-6, "error %.3g",
          wgau);
    /* the default: each extreme value becomes +-threshold, every other one is kept */
    rc = sh("%s/trishift-normalize --in triplanes=%s/fc --out planes=%s/n5 --param split=all --progress none >/dev/null 2>&1", BIN, D, D);
    float *yc = NULL;
    size_t ncc = 0;
    snprintf(p, sizeof p, "%s/n5/planes.h5", D);
    int okc = ok0 && rc == 0 && !h5_open_read(&f, p, &e) && !h5_read_f32(&f, "planes", &yc, &ncc, NULL, NULL, &e) && ncc == n0c;
    h5_close(&f);
    double wcl = 0;
    long clamped = 0;
    for (size_t i = 0; okc && i < ncc; i++) {
        double want = y0[i] > 1.0 ? 1.0 : y0[i] < -1.0 ? -1.0 : y0[i];
        clamped += fabs(y0[i]) > 1.0;
        wcl = th_fmax(wcl, fabs(yc[i] - want));
    }
    CHECK("clamp (the default) replaces exactly the extreme values by +-1 and keeps the rest", okc && clamped > 0 && wcl == 0, "%ld clamped, error %.3g",
          clamped, wcl);
    free(y0), free(yg), free(yc);
    snprintf(p, sizeof p, "%s/n2/planes.h5", D);
    ok = !h5_open_read(&f, p, &e) && !h5_read_f32(&f, "stats/lo", &lo2, &nc, NULL, NULL, &e);
    h5_close(&f);
    char *met = NULL;
    size_t ml = 0;
    snprintf(p, sizeof p, "%s/n2.yaml", D);
    fs_read_all(p, 1 << 20, &met, &ml, &e);
    free(lo);
    snprintf(p, sizeof p, "%s/n1/planes.h5", D);
    h5_open_read(&f, p, &e);
    h5_read_f32(&f, "stats/lo", &lo, &nc, NULL, NULL, &e);
    h5_close(&f);
    CHECK("statistics given as input are reused, not recomputed", ok && met && strstr(met, "reused") && !memcmp(lo, lo2, 4 * sizeof(float)),
          "%s", met ? met : e.msg);
    free(met), free(orig), free(y), free(lo), free(hi), free(lo2), free(sm);
    rc = sh("%s/trishift-normalize --in triplanes=%s/cs --out planes=%s/n3 --progress none >/dev/null 2>&1", BIN, D, D);
    CHECK("normalize of something that is not a triplanes set: exit 2", rc == 2, "rc %d", rc);
}

/* the share of random points of the frame inside both meshes over those inside either */
static double mesh_iou(const mesh *a, const mesh *b, int n) {
    bvh x, y;
    ts_err e = {0};
    if (bvh_build(&x, a, &e) || bvh_build(&y, b, &e)) return -1;
    ts_rng r;
    rng_seed(&r, 99);
    long both = 0, either = 0;
    for (int i = 0; i < n; i++) {
        float p[3] = {(float)rng_range(&r, -0.55, 0.55), (float)rng_range(&r, -0.55, 0.55), (float)rng_range(&r, -0.55, 0.55)};
        int ia = bvh_inside(&x, p), ib = bvh_inside(&y, p);
        both += ia && ib, either += ia || ib;
    }
    bvh_free(&x), bvh_free(&y);
    return either ? (double)both / (double)either : 0;
}

static double report_num(const char *dir, const char *id, const char *col) {
    char p[512];
    snprintf(p, sizeof p, "%s/report.tsv", dir);
    tsv_table t;
    ts_err e = {0};
    if (tsv_read(&t, p, &e)) return -1;
    char **row = tsv_find(&t, id);
    double v = row && tsv_col(&t, col) >= 0 ? atof(row[tsv_col(&t, col)]) : -1;
    tsv_free(&t);
    return v;
}

/* extract on the fitted sphere: one closed mesh of the sphere's volume;
 * hierarchical and dense decoding agree at 128^3 with far fewer evaluations */
static void test_extract(void) {
    int rc = sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xh --param resolution=128 --param res0=16 --param min_component=0.01 --threads 2 --progress none "
                ">%s/xh.log 2>&1", BIN, D, D, D);
    rc |= sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xd --param resolution=128 --param mode=dense --threads 2 --progress none "
             ">%s/xd.log 2>&1", BIN, D, D, D);
    CHECK("extract (hierarchical and dense) of the fitted sphere and cube runs", rc == 0, "rc %d (see %s/xh.log)", rc, D);
    char dh[300], dd[300];
    snprintf(dh, sizeof dh, "%s/xh", D);
    snprintf(dd, sizeof dd, "%s/xd", D);
    meshset sh_, sd_;
    ts_err e = {0};
    mesh mh, md, ref;
    mesh_init(&mh), mesh_init(&md), mesh_init(&ref);
    int ok = !meshset_open(&sh_, dh, &e) && !meshset_open(&sd_, dd, &e);
    size_t k = 0;
    while (ok && k < meshset_count(&sh_) && strcmp(meshset_id(&sh_, k), "sphere")) k++;
    ok = ok && k < meshset_count(&sh_) && !meshset_load(&sh_, k, &mh, &e) && !meshset_load(&sd_, k, &md, &e);
    CHECK("extract: the sphere's mesh is in the meshset, with its source id", ok && !strcmp(sh_.t.rows[k][tsv_col(&sh_.t, "source")], "sphere"),
          "%s", e.msg);
    mesh_topology t;
    mesh_topology_of(&mh, &t);
    uv_sphere(&ref, 0.4, 64, 32);
    mesh_topology tr;
    mesh_topology_of(&ref, &tr);
    printf("  extracted sphere: %zu faces, %zu components, volume %.5f (the sphere's %.5f)\n", mh.nf, t.components, t.volume, tr.volume);
    CHECK("extract: the fitted sphere is one closed, manifold mesh (floating blobs under 1% of the volume dropped)", ok && t.components == 1 && t.closed && t.manifold && t.oriented, "%zu comps, closed %d",
          t.components, t.closed);
    CHECK("extract: every vertex of the kept mesh is used by a face (dropped blobs take their vertices along)", ok && t.vertices == mh.nv,
          "%zu of %zu used", t.vertices, mh.nv);
    CHECK("extract: ... whose volume is the sphere's within 3%", ok && fabs(t.volume / tr.volume - 1) < 0.03, "%.5f vs %.5f", t.volume, tr.volume);
    double iou = ok ? mesh_iou(&mh, &md, 200000) : -1;
    double eh = report_num(dh, "sphere", "evaluations"), ed = report_num(dd, "sphere", "evaluations");
    printf("  hierarchical vs dense at 128^3: IoU %.4f, %.0f vs %.0f decoder evaluations (%.1fx fewer)\n", iou, eh, ed, ed / eh);
    CHECK("extract: hierarchical and dense occupancy give the same solid at 128^3 (IoU >= 0.99)", iou >= 0.99, "IoU %.4f", iou);
    CHECK("extract: ... with at least 5x fewer decoder evaluations", eh > 0 && ed >= 5 * eh, "%.0f vs %.0f", eh, ed);

    /* in two shares and a merge: the meshes, index and rejects equal the unsharded run's */
    const char *xo = "--param resolution=128 --param res0=16 --param min_component=0.01 --threads 2 --progress none";
    int src = sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xs0 %s --shard 0/2 >/dev/null 2>&1 && "
                 "%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xs1 %s --shard 1/2 >/dev/null 2>&1 && "
                 "%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xsm %s --shard merge/2 --shard-part meshes=%s/xs1 --shard-part meshes=%s/xs0 >/dev/null 2>&1",
                 BIN, D, D, xo, BIN, D, D, xo, BIN, D, D, xo, D, D);
    int xsame = src == 0 && sh("diff -r %s/xsm %s/xh >/dev/null", D, D) == 0;
    CHECK("extract in 2 shares, merged (given in the other order): the unsharded meshes, index and report, byte for byte", xsame, "rc %d", src);
    src = sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xsd %s --shard merge/2 --shard-part meshes=%s/xs0 --shard-part meshes=%s/xs0 >/dev/null 2>%s/xsd.log",
             BIN, D, D, xo, D, D, D);
    char xp[300];
    snprintf(xp, sizeof xp, "%s/xsd", D);
    CHECK("a merge given one share twice: exit 2 (a file written by two shares), nothing published", src == 2 && !fs_exists(xp) &&
          sh("grep -q 'written by two shares' %s/xsd.log", D) == 0, "rc %d", src);
    /* a SIGTERM in the middle of the merge: exit 75, nothing published; the rerun merges to the same files */
    src = sh("TS_TERM_AT=shardmerge.file:2 %s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xst %s --shard merge/2 --shard-part meshes=%s/xs0 "
             "--shard-part meshes=%s/xs1 >/dev/null 2>%s/xst.log",
             BIN, D, D, xo, D, D, D);
    snprintf(xp, sizeof xp, "%s/xst", D);
    int cut = src == 75 && !fs_exists(xp) && sh("grep -q 'interrupted merging share 1 of 2' %s/xst.log", D) == 0;
    src = sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xst %s --shard merge/2 --shard-part meshes=%s/xs0 --shard-part meshes=%s/xs1 "
             ">/dev/null 2>&1 && diff -r %s/xst %s/xsm >/dev/null",
             BIN, D, D, xo, D, D, D, D);
    CHECK("SIGTERM in the middle of a merge: exit 75 and nothing published; the rerun gives the merged files", cut && src == 0, "cut %d, rerun %d", cut, src);
    double dropped = report_num(dh, "sphere", "dropped_components"), comps_dense = report_num(dd, "sphere", "components");
    printf("  floating blobs: %.0f dropped by min_component; dense extraction without it keeps %.0f parts\n", dropped, comps_dense);
    CHECK("extract: min_component dropped the floating blobs the short fit leaves (the report counts them)", dropped >= 1 && comps_dense > 1,
          "dropped %.0f, dense components %.0f", dropped, comps_dense);
    if (ok) meshset_close(&sh_), meshset_close(&sd_);
    mesh_free(&mh), mesh_free(&md), mesh_free(&ref);
    /* resumable per shape: killed after the first mesh, resumed to the same bytes */
    rc = sh("TS_KILL_AT=extract.shape:1 %s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xk --param resolution=64 --progress none >/dev/null 2>&1",
            BIN, D, D);
    int rc2 = sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xk --param resolution=64 --resume --progress none >/dev/null 2>&1", BIN, D, D);
    rc2 |= sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xs --param resolution=64 --progress none >/dev/null 2>&1", BIN, D, D);
    char a[300], b[300];
    snprintf(a, sizeof a, "%s/xk/meshes/cube.ply", D);
    snprintf(b, sizeof b, "%s/xs/meshes/cube.ply", D);
    CHECK("extract: SIGKILL after the first shape, resumed: the meshes equal an uninterrupted run's", rc == 137 && rc2 == 0 && same_file(a, b),
          "rc %d / %d", rc, rc2);
    /* both shapes at once (--threads 2): the same files as one at a time; killed once the first is recorded (the second
     * already meshed, not yet recorded), resumed to them too */
    rc = sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xs2 --param resolution=64 --threads 2 --progress none >/dev/null 2>&1 && "
            "diff -r %s/xs %s/xs2 >/dev/null", BIN, D, D, D, D);
    rc2 = sh("TS_KILL_AT=extract.shape:1 %s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xk2 --param resolution=64 --threads 2 --progress none "
             ">/dev/null 2>&1", BIN, D, D);
    int rc3 = sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xk2 --param resolution=64 --threads 2 --resume --progress none >/dev/null 2>&1 && "
                 "diff -r %s/xs %s/xk2 >/dev/null", BIN, D, D, D, D);
    CHECK("extract, two shapes at once: the files of one at a time; SIGKILL after the first recorded, resumed: the same files", rc == 0 && rc2 == 137 && rc3 == 0,
          "rc %d, killed %d, resumed %d", rc, rc2, rc3);
    /* a stage replaces only what a stage made */
    rc = sh("mkdir -p %s/userdir && echo keep > %s/userdir/notes.txt && %s/trishift-extract --in triplanes=%s/fa --out meshes=%s/userdir "
            "--param resolution=16 --param res0=16 --progress none >%s/ud.log 2>&1", D, D, BIN, D, D, D);
    snprintf(a, sizeof a, "%s/userdir/notes.txt", D);
    CHECK("an existing folder that no stage made as --out: exit 2, its files untouched", rc == 2 && fs_exists(a), "rc %d", rc);
    char absbin[4096] = "";
    if (!realpath(BIN, absbin)) snprintf(absbin, sizeof absbin, "%s", BIN);
    rc = sh("cd %s/userdir && %s/trishift-extract --in triplanes=%s/fa --out meshes=. --param resolution=16 --param res0=16 --progress none "
            ">/dev/null 2>&1", D, absbin, D);
    CHECK("--out meshes=. (the current folder): exit 2, nothing deleted", rc == 2 && fs_exists(a), "rc %d", rc);
    rc = sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xs --param resolution=32 --progress none >/dev/null 2>&1", BIN, D, D);
    CHECK("a stage's own earlier output is replaced", rc == 0, "rc %d", rc);
    rc = sh("%s/trishift-synth --out meshes=%s/same --out counterparts=%s/same --param count=1 --progress none >/dev/null 2>&1", BIN, D, D);
    CHECK("two outputs on one path: exit 2", rc == 2, "rc %d", rc);
    rc = sh("%s/trishift-extract --in triplanes=%s/fa --out meshes=%s/xbad --param resolution=100 --progress none >%s/xbad.log 2>&1", BIN, D, D, D);
    snprintf(a, sizeof a, "%s/xbad", D);
    CHECK("extract: a resolution that is not res0 times a power of two: exit 2, no output", rc == 2 && !fs_exists(a), "rc %d", rc);
}

int main(void) {
    TEST_BEGIN();
    if (!mkdtemp(D)) { printf("FAIL mkdtemp: cannot make %s\n", D); return 1; }
    if (getenv("BIN")) BIN = getenv("BIN");
    test_analytic();
    test_extract();
    test_chair_and_resume();
    test_normalize();
    test_wait_policy();
    char cmd[128];
    snprintf(cmd, sizeof cmd, "rm -rf %s", D);
    if (th_failed == 0 && system(cmd)) return 1;
    return TEST_END();
}
