/* import, watertight and sample as a user runs them: ShapeNet layouts,
 * split lists, rejects, the up axis; watertight on a cube with a face
 * removed, a cube with a small hole, two overlapping boxes, flipped and
 * duplicated faces, a synth chair and the six real furniture meshes; sampled
 * occupancy of a sphere against |p| < r, the inside fraction against the
 * volume, the .vdb contents, determinism across thread counts. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include "core/fsutil.h"
#include "core/sha256.h"
#include "core/tsv.h"
#include "geom/meshio.h"
#include "geom/meshops.h"
#include "geom/meshset.h"
#include "io/vdb.h"
#include "testhelp.h"
#include "teststage.h"
#include "testshapes.h"

static char D[64] = "/tmp/ts-geomstages-XXXXXX";
static const char *BIN = "bin";


static void put(const char *rel, const mesh *m) {
    char p[512], dir[512];
    snprintf(p, sizeof p, "%s/%s", D, rel);
    snprintf(dir, sizeof dir, "%s", p);
    *strrchr(dir, '/') = 0;
    ts_err e = {0};
    fs_mkdir_p(dir, &e);
    if (strstr(rel, ".obj")) mesh_write_obj(m, p, &e);
    else mesh_write_ply(m, p, &e);
}

/* A cube of side 1 whose faces are n x n quads; skip drops quad `skip` of face 0. */
static void grid_cube(mesh *m, int n, int skip) {
    mesh_init(m);
    for (int f = 0; f < 6; f++) {
        int ax = f / 2, s = f % 2 ? 1 : -1, u = (ax + 1) % 3, v = (ax + 2) % 3;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                if (f == 0 && i * n + j == skip) continue;
                int32_t id[4];
                int di[4] = {0, 1, 1, 0}, dj[4] = {0, 0, 1, 1};
                for (int k = 0; k < 4; k++) {
                    double p[3];
                    p[ax] = 0.5 * s;
                    p[u] = -0.5 + (double)(i + di[k]) / n;
                    p[v] = -0.5 + (double)(j + dj[k]) / n;
                    id[k] = mesh_vertex(m, p[0], p[1], p[2]);
                }
                if (s > 0) mesh_quad(m, id[0], id[1], id[2], id[3]);
                else mesh_quad(m, id[0], id[3], id[2], id[1]);
            }
    }
    mesh_weld(m, 0);
}


typedef struct {
    mesh_topology t;
    double chamfer, lost;
    int ok;
} wt_result;

/* the watertight output mesh `id` of run `run` and its report row */
static wt_result wt_of(const char *run, const char *id) {
    wt_result r = {0};
    char p[512];
    snprintf(p, sizeof p, "%s/%s/meshes/%s.ply", D, run, id);
    mesh m;
    ts_err e = {0};
    if (mesh_read(&m, p, &e)) { printf("  %s\n", e.msg); return r; }
    mesh_topology_of(&m, &r.t);
    mesh_free(&m);
    snprintf(p, sizeof p, "%s/%s/report.tsv", D, run);
    tsv_table t;
    if (tsv_read(&t, p, &e)) return r;
    char **row = tsv_find(&t, id);
    if (row) { r.chamfer = atof(row[tsv_col(&t, "chamfer_in_out")]); r.lost = atof(row[tsv_col(&t, "lost_fraction")]); r.ok = 1; }
    tsv_free(&t);
    return r;
}

static int shell_ok(const wt_result *r) { return r->ok && r->t.closed && r->t.manifold && r->t.oriented && r->t.volume > 0 && r->lost == 0; }

static void test_import(void) {
    mesh c;
    grid_cube(&c, 1, -1);
    /* ShapeNet v2 and v1 layouts */
    put("sn2/03001627/m1/models/model_normalized.obj", &c);
    put("sn2/03001627/m2/models/model_normalized.obj", &c);
    put("sn2/04379243/t1/models/model_normalized.obj", &c);
    int rc = sh("%s/trishift-import --in meshes=%s/sn2 --out meshes=%s/i1 --progress none >/dev/null 2>&1", BIN, D, D);
    char p[512];
    snprintf(p, sizeof p, "%s/i1", D);
    meshset s;
    ts_err e = {0};
    int orc = rc || meshset_open(&s, p, &e);
    CHECK("import ShapeNet v2 layout", orc == 0 && meshset_count(&s) == 3 && !strcmp(meshset_id(&s, 0), "m1") && !strcmp(meshset_domain(&s, 0), "03001627") &&
          !strcmp(meshset_domain(&s, 2), "04379243"), "rc %d %s", rc, e.msg);
    if (!orc) meshset_close(&s);
    rc = sh("%s/trishift-import --in meshes=%s/sn2 --out meshes=%s/i2 --param synset=04379243 --param domain=table --progress none >/dev/null 2>&1", BIN, D, D);
    snprintf(p, sizeof p, "%s/i2", D);
    orc = rc || meshset_open(&s, p, &e);
    CHECK("import synset filter and domain param", orc == 0 && meshset_count(&s) == 1 && !strcmp(meshset_domain(&s, 0), "table"), "rc %d", rc);
    if (!orc) meshset_close(&s);
    put("sn1/03001627/a1/model.obj", &c);
    put("sn1/03001627/a2/model.obj", &c);
    put("sn1/03001627/a3/model.obj", &c);
    put("splits/armchair_train.txt.skip", &c);
    snprintf(p, sizeof p, "%s/splits/armchair_train.txt", D);
    fs_write_atomic(p, "a1\na3\n", 6, &e);
    snprintf(p, sizeof p, "%s/splits/armless_test.txt", D);
    fs_write_atomic(p, "a2\nnot-there\n", 13, &e);
    rc = sh("%s/trishift-import --in meshes=%s/sn1 --in splits=%s/splits --out meshes=%s/i3 --progress none >/dev/null 2>&1", BIN, D, D, D);
    snprintf(p, sizeof p, "%s/i3", D);
    orc = rc || meshset_open(&s, p, &e);
    CHECK("import v1 layout with split lists: domains and splits from file names", orc == 0 && meshset_count(&s) == 3 &&
          !strcmp(meshset_domain(&s, 0), "armchair") && !strcmp(meshset_split(&s, 0), "train") && !strcmp(meshset_domain(&s, 1), "armless") &&
          !strcmp(meshset_split(&s, 1), "test"), "rc %d", rc);
    if (!orc) meshset_close(&s);

    /* rejects: a broken file among good ones */
    put("mixed/good.obj", &c);
    snprintf(p, sizeof p, "%s/mixed/broken.obj", D);
    fs_write_atomic(p, "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", 34, &e);
    rc = sh("%s/trishift-import --in meshes=%s/mixed --out meshes=%s/i4 --progress none >/dev/null 2>&1", BIN, D, D);
    snprintf(p, sizeof p, "%s/i4/rejects.tsv", D);
    tsv_table t;
    int trc = tsv_read(&t, p, &e);
    CHECK("import keeps good shapes and records rejects with the reason", rc == 0 && trc == 0 && t.nrows == 1 && !strcmp(t.rows[0][0], "broken") &&
          strstr(t.rows[0][2], "line 2: vertex coordinate is NaN"), "rc %d", rc);
    if (!trc) tsv_free(&t);
    rc = sh("%s/trishift-import --in meshes=%s/mixed --out meshes=%s/i5 --param max_rejects=0 --progress none >/dev/null 2>&1", BIN, D, D);
    snprintf(p, sizeof p, "%s/i5", D);
    CHECK("import over max_rejects: exit 2 and no output", rc == 2 && !fs_exists(p), "rc %d", rc);
    rc = sh("%s/trishift-import --in meshes=%s/nonexistent --out meshes=%s/i6 --progress none >/dev/null 2>&1", BIN, D, D);
    CHECK("import of a missing folder: exit 2", rc == 2, "rc %d", rc);

    /* up axis: a box tall along z becomes tall along y */
    mesh tall;
    mesh_init(&tall);
    mesh_box(&tall, 3, 4, 5, 0.1, 0.2, 2.0);
    put("upz/tall.ply", &tall);
    rc = sh("%s/trishift-import --in meshes=%s/upz --out meshes=%s/i7 --param up=z --progress none >/dev/null 2>&1", BIN, D, D);
    snprintf(p, sizeof p, "%s/i7/meshes/tall.ply", D);
    mesh m;
    float lo[3], hi[3];
    orc = rc || mesh_read(&m, p, &e);
    if (!orc) { mesh_bbox(&m, lo, hi); mesh_free(&m); }
    CHECK("import up=z turns z into +Y, centred, longest side 1", orc == 0 && fabsf(hi[1] - lo[1] - 1) < 1e-6f && fabsf(hi[1] + lo[1]) < 1e-6f &&
          hi[0] - lo[0] < 0.06f, "rc %d", rc);

    /* a collection that mixes conventions: the orientations table turns the one z-up file, the rest keep the step's up */
    put("mixedup/ztall.ply", &tall);
    mesh ytall;
    mesh_init(&ytall);
    mesh_box(&ytall, 3, 4, 5, 0.1, 2.0, 0.2);
    put("mixedup/ytall.ply", &ytall);
    mesh_free(&ytall);
    snprintf(p, sizeof p, "%s/orient", D);
    fs_mkdir_p(p, &e);
    snprintf(p, sizeof p, "%s/orient/orientations.tsv", D);
    { const char *tab = "id\tup\tfront\nztall\tz\t-\n"; fs_write_atomic(p, tab, strlen(tab), &e); }
    rc = sh("%s/trishift-import --in meshes=%s/mixedup --in orientations=%s/orient --out meshes=%s/i8 --progress none >/dev/null 2>&1", BIN, D, D, D);
    int tall_y = 0;
    for (int k = 0; k < 2 && !rc; k++) {
        snprintf(p, sizeof p, "%s/i8/meshes/%s.ply", D, k ? "ytall" : "ztall");
        if (mesh_read(&m, p, &e)) break;
        mesh_bbox(&m, lo, hi);
        mesh_free(&m);
        tall_y += fabsf(hi[1] - lo[1] - 1) < 1e-6f && hi[0] - lo[0] < 0.06f && hi[2] - lo[2] < 0.11f;
    }
    CHECK("import orientations table: the listed z-up file and the y-up one both stand along +Y", rc == 0 && tall_y == 2, "rc %d, %d upright", rc, tall_y);
    snprintf(p, sizeof p, "%s/orient/orientations.tsv", D);
    { const char *tab = "id\tup\tfront\nytall\t-\t-\nztal\tz\t-\n"; fs_write_atomic(p, tab, strlen(tab), &e); }
    rc = sh("%s/trishift-import --in meshes=%s/mixedup --in orientations=%s/orient --out meshes=%s/i9 --progress none >%s/i9.log 2>&1", BIN, D, D, D, D);
    snprintf(p, sizeof p, "%s/i9", D);
    int gone = !fs_exists(p);
    snprintf(p, sizeof p, "%s/i9.log", D);
    CHECK("import orientations table naming a missing id: exit 2 naming file and line, no output", rc == 2 && gone && file_has(p, "orientations.tsv:3: no mesh with id 'ztal'"),
          "rc %d", rc);
    snprintf(p, sizeof p, "%s/orient/orientations.tsv", D);
    { const char *tab = "id\tup\tfront\nztall\tup\t-\n"; fs_write_atomic(p, tab, strlen(tab), &e); }
    rc = sh("%s/trishift-import --in meshes=%s/mixedup --in orientations=%s/orient --out meshes=%s/i10 --progress none >%s/i10.log 2>&1", BIN, D, D, D, D);
    snprintf(p, sizeof p, "%s/i10.log", D);
    CHECK("import orientations table with a bad up: exit 2 naming the value", rc == 2 && file_has(p, "orientations.tsv:2: up 'up' is not one of"), "rc %d", rc);
    mesh_free(&tall);
    mesh_free(&c);
}

static void test_watertight(void) {
    mesh m;
    /* (a) a face removed, (b) a small hole, (c) two overlapping boxes, (d) flipped + duplicated faces */
    grid_cube(&m, 1, 0);
    put("wt/open_cube.ply", &m);
    mesh_free(&m);
    grid_cube(&m, 96, 96 * 48 + 48); /* one quad of 1/96: a hole of 1.3 voxels */
    put("wt/holed_cube.ply", &m);
    mesh_free(&m);
    mesh_init(&m);
    mesh_box(&m, -0.2, 0, 0, 0.3, 0.3, 0.3);
    mesh_box(&m, 0.2, 0.1, 0, 0.3, 0.2, 0.2);
    put("wt/two_boxes.ply", &m);
    mesh_free(&m);
    grid_cube(&m, 4, -1);
    for (size_t t = 0; t < m.nf; t += 3) { int32_t x = m.f[3 * t + 1]; m.f[3 * t + 1] = m.f[3 * t + 2]; m.f[3 * t + 2] = x; }
    size_t nf = m.nf;
    for (size_t t = 0; t < nf; t += 5) mesh_tri(&m, m.f[3 * t], m.f[3 * t + 1], m.f[3 * t + 2]);
    put("wt/flipped_dup_cube.ply", &m);
    mesh_free(&m);
    int rc = sh("%s/trishift-synth --out meshes=%s/wt_synth --out counterparts=%s/wt_cp --param count=1 --progress none >/dev/null 2>&1", BIN, D, D);
    char p[512];
    snprintf(p, sizeof p, "cp %s/wt_synth/meshes/armchair-0000.ply %s/wt/", D, D);
    rc |= sh("%s", p);
    rc |= sh("%s/trishift-import --in meshes=%s/wt --out meshes=%s/wt_in --progress none >/dev/null 2>&1", BIN, D, D);
    double vox = 1.0 / 128, r = vox;
    rc |= sh("%s/trishift-watertight --in meshes=%s/wt_in --out meshes=%s/wt_out --param voxel=%.17g --progress none --metrics %s/wt.yaml >/dev/null 2>&1",
             BIN, D, D, vox, D);
    CHECK("watertight runs", rc == 0, "rc %d", rc);
    /* three shapes at once (--threads 3: a batch of three, then two) close and sample to the bytes of one at a time */
    rc = sh("%s/trishift-watertight --in meshes=%s/wt_in --out meshes=%s/wt_out3 --param voxel=%.17g --threads 3 --progress none >/dev/null 2>&1", BIN, D, D,
            vox);
    rc |= sh("%s/trishift-sample --in meshes=%s/wt_out --out samples=%s/wt_s1 --param uniform=20000 --param near_surface=20000 --progress none "
             ">/dev/null 2>&1 && %s/trishift-sample --in meshes=%s/wt_out --out samples=%s/wt_s3 --param uniform=20000 --param near_surface=20000 "
             "--threads 3 --progress none >/dev/null 2>&1", BIN, D, D, BIN, D, D);
    {
        char t1[512], t3[512], h1[65] = "", h3[65] = "", s1[65] = "", s3[65] = "";
        ts_err he = {0};
        snprintf(t1, sizeof t1, "%s/wt_out", D), snprintf(t3, sizeof t3, "%s/wt_out3", D);
        fs_tree_sha256(t1, h1, &he), fs_tree_sha256(t3, h3, &he);
        snprintf(t1, sizeof t1, "%s/wt_s1", D), snprintf(t3, sizeof t3, "%s/wt_s3", D);
        fs_tree_sha256(t1, s1, &he), fs_tree_sha256(t3, s3, &he);
        CHECK("watertight and sample, five shapes three at a time: byte-identical to one at a time (meshes, index, report)",
              rc == 0 && h1[0] && !strcmp(h1, h3) && s1[0] && !strcmp(s1, s3), "rc %d: meshes %.12s / %.12s, samples %.12s / %.12s", rc, h1, h3, s1, s3);
    }
    wt_result a = wt_of("wt_out", "open_cube"), b = wt_of("wt_out", "holed_cube"), c = wt_of("wt_out", "two_boxes"), d = wt_of("wt_out", "flipped_dup_cube"),
              s = wt_of("wt_out", "armchair-0000");
    CHECK("cube without a face: closed, manifold, outward, one shell", shell_ok(&a) && a.t.components == 1, "closed %d manifold %d oriented %d comps %zu lost %g",
          a.t.closed, a.t.manifold, a.t.oriented, a.t.components, a.lost);
    CHECK("cube without a face: a thin wall around five faces (hole too wide to close)", a.t.volume < 5 * 2.5 * r && a.t.volume > 5 * 1.5 * r, "volume %g",
          a.t.volume);
    CHECK("cube without a face: one-sided Chamfer about r^2", a.chamfer < 2.5 * r * r && a.chamfer > 0.5 * r * r, "%g vs r^2 %g", a.chamfer, r * r);
    double full = 1 + 6 * r + 3 * M_PI * r * r; /* Minkowski sum of a unit cube and a ball of radius r */
    CHECK("cube with a 1.3-voxel hole: closed to a solid cube", shell_ok(&b) && b.t.components == 1 && fabs(b.t.volume - full) < 0.01 * full,
          "volume %g, expected %g", b.t.volume, full);
    double unionv = 0.6 * 0.6 * 0.6 + 0.1 * 0.4 * 0.4; /* the second box sticks out of the first by 0.1 in x */
    /* import normalises: the union is 0.9 long, scale 1/0.9 */
    double sc = 1 / 0.9;
    CHECK("two overlapping boxes: one closed shell of the union's volume", shell_ok(&c) && c.t.components == 1 &&
          fabs(c.t.volume - unionv * sc * sc * sc) < 0.06 * unionv * sc * sc * sc, "volume %g, union %g", c.t.volume, unionv * sc * sc * sc);
    CHECK("flipped and duplicated faces: closed outward cube", shell_ok(&d) && d.t.components == 1 && fabs(d.t.volume - full) < 0.01 * full,
          "volume %g", d.t.volume);
    CHECK("synth chair: one closed outward shell, no part lost", shell_ok(&s) && s.t.components == 1 && s.chamfer < 3 * r * r, "comps %zu chamfer %g lost %g",
          s.t.components, s.chamfer, s.lost);

    /* the six real furniture meshes (open boundaries, non-manifold edges, internal faces) */
    rc = sh("mkdir -p %s/rf_splits && printf 'armchair-001\\narmchair-086\\n' > %s/rf_splits/armchair.txt && "
            "printf 'armless_chair-031\\narmless_chair-079\\n' > %s/rf_splits/armless_chair.txt && printf 'table-027\\ntable-134\\n' > %s/rf_splits/table.txt", D, D, D, D);
    rc |= sh("%s/trishift-import --in meshes=tests/data/real-furniture --in splits=%s/rf_splits --out meshes=%s/rf_in --progress none >/dev/null 2>&1", BIN, D, D);
    rc |= sh("%s/trishift-watertight --in meshes=%s/rf_in --out meshes=%s/rf_out --param voxel=%.17g --progress none >/dev/null 2>&1", BIN, D, D, vox);
    CHECK("real furniture imports and closes", rc == 0, "rc %d", rc);
    static const char *ids[] = {"armchair-001", "armchair-086", "armless_chair-031", "armless_chair-079", "table-027", "table-134"};
    int all = 1;
    for (int i = 0; i < 6; i++) {
        wt_result w = wt_of("rf_out", ids[i]);
        if (!shell_ok(&w) || w.t.components != 1 || w.chamfer > 3 * r * r) {
            all = 0;
            printf("  %s: closed %d manifold %d oriented %d comps %zu chamfer %g lost %g\n", ids[i], w.t.closed, w.t.manifold, w.t.oriented, w.t.components,
                   w.chamfer, w.lost);
        }
    }
    CHECK("real furniture: every mesh one closed, manifold, outward shell, nothing lost, Chamfer within ~r^2", all, "see above");
    snprintf(p, sizeof p, "%s/rf_in", D);
    meshset ms;
    ts_err e = {0};
    int orc = meshset_open(&ms, p, &e);
    /* a stray two-vertex face and a polyline, as many exporters write them: skipped and counted, the mesh kept */
    rc = sh("mkdir -p %s/edgy && printf 'v 0 0 0\\nv 1 0 0\\nv 0 1 0\\nv 0 0 1\\nf 1 3 2\\nf 1 2 4\\nf 2 3 4\\nf 3 1 4\\nf 1 2\\nl 2 3 4\\n' > %s/edgy/tet.obj && "
            "%s/trishift-import --in meshes=%s/edgy --out meshes=%s/edgy_in --metrics %s/edgy.yaml --progress none >%s/edgy.log 2>&1", D, D, BIN, D, D, D, D);
    CHECK("import keeps a mesh with a two-vertex face and an l line, counting the face in its metrics", rc == 0 &&
          sh("grep -q '^faces_skipped: 1$' %s/edgy.yaml && grep -q '^imported: 1$' %s/edgy.yaml && grep -q 'skipped 1 two-vertex faces' %s/edgy.log", D, D, D) == 0,
          "rc %d", rc);
    /* front: a wedge 1 long along +x, 0.5 along z; front=+x turns it so its length lies along z */
    rc = sh("mkdir -p %s/wedge && printf 'v 0 0 0\\nv 1 0 0\\nv 0 0.2 0\\nv 0 0 0.5\\nf 1 3 2\\nf 1 2 4\\nf 2 3 4\\nf 3 1 4\\n' > %s/wedge/w.obj && "
            "%s/trishift-import --in meshes=%s/wedge --out meshes=%s/wedge_x --param front=+x --progress none >/dev/null 2>&1 && "
            "%s/trishift-import --in meshes=%s/wedge --out meshes=%s/wedge_a --progress none >/dev/null 2>&1", D, D, BIN, D, D, BIN, D, D);
    mesh wx, wa;
    char wp[512];
    snprintf(wp, sizeof wp, "%s/wedge_x/meshes/w.ply", D);
    int wok = rc == 0 && !mesh_read_ply(&wx, wp, &e);
    snprintf(wp, sizeof wp, "%s/wedge_a/meshes/w.ply", D);
    wok = wok && !mesh_read_ply(&wa, wp, &e);
    float lo[3], hi[3], lo2[3], hi2[3];
    if (wok) mesh_bbox(&wx, lo, hi), mesh_bbox(&wa, lo2, hi2);
    /* the apex, first at +x: after front=+x it is the vertex of largest z */
    int apex_front = 0;
    for (size_t i = 0; wok && i < wx.nv; i++) apex_front |= wx.v[3 * i + 2] == hi[2] && fabsf(wx.v[3 * i]) < 0.3f;
    CHECK("import front=+x turns the data's +x to +Z (a wedge's length from x to z, its apex in front); flat layout leaves it",
          wok && fabsf(hi[2] - lo[2] - 1) < 1e-5f && fabsf(hi[0] - lo[0] - 0.5f) < 1e-5f && fabsf(hi2[0] - lo2[0] - 1) < 1e-5f && apex_front,
          "rc %d: x %.3f z %.3f (unturned x %.3f)", rc, wok ? hi[0] - lo[0] : -1, wok ? hi[2] - lo[2] : -1, wok ? hi2[0] - lo2[0] : -1);
    if (wok) mesh_free(&wx), mesh_free(&wa);
    CHECK("real furniture domains from the split lists", orc == 0 && meshset_count(&ms) == 6 && !strcmp(meshset_domain(&ms, 2), "armless_chair"), "%s", e.msg);
    if (!orc) meshset_close(&ms);
}

static void test_sample(void) {
    const double R = 0.4;
    mesh m;
    uv_sphere(&m, R, 256, 128);
    char dir[512];
    snprintf(dir, sizeof dir, "%s/sph", D);
    meshset_row row = {"sphere", "ball", "", "test", "train", "-", 0, 0};
    ts_err e = {0};
    meshset_put_mesh(dir, &row, &m, &e);
    meshset_write_index(dir, &row, 1, &e);
    double vol = mesh_signed_volume(&m);
    mesh_free(&m);
    int rc = sh("%s/trishift-sample --in meshes=%s/sph --out samples=%s/sp1 --param uniform=400000 --param near_surface=100000 --threads 2 "
                "--progress none >/dev/null 2>&1", BIN, D, D);
    rc |= sh("%s/trishift-sample --in meshes=%s/sph --out samples=%s/sp2 --param uniform=400000 --param near_surface=100000 --threads 1 "
             "--progress none >/dev/null 2>&1", BIN, D, D);
    CHECK("sample runs", rc == 0, "rc %d", rc);
    char p[512], h1[65], h2[65];
    snprintf(p, sizeof p, "%s/sp1", D);
    fs_tree_sha256(p, h1, &e);
    snprintf(p, sizeof p, "%s/sp2", D);
    fs_tree_sha256(p, h2, &e);
    CHECK("samples are byte-identical across thread counts", !strcmp(h1, h2), "%s vs %s", h1, h2);
    snprintf(p, sizeof p, "%s/sp1/sphere.vdb", D);
    float *pts, *occ;
    size_t n;
    char msg[256];
    rc = vdb_read_samples(p, &pts, &occ, &n, msg, sizeof msg);
    CHECK("the .vdb holds every point with its occupancy", rc == 0 && n == 500000, "rc %d n %zu %s", rc, n, rc ? msg : "");
    if (rc) return;
    /* the polygon sphere lies within its sagitta of the true one: outside that band
     * occupancy must equal |p| < R for every point */
    double sag = R * (1 - cos(M_PI / 128)) + 1e-6;
    size_t wrong = 0, checked = 0, inside = 0, uniform = 0, near = 0;
    for (size_t i = 0; i < n; i++) {
        double rr = sqrt((double)pts[3 * i] * pts[3 * i] + (double)pts[3 * i + 1] * pts[3 * i + 1] + (double)pts[3 * i + 2] * pts[3 * i + 2]);
        if (fabs(rr - R) < 0.03) near++;
        if (fabs(rr - R) <= sag) continue;
        checked++;
        wrong += (occ[i] > 0.5f) != (rr < R);
    }
    CHECK("sphere occupancy equals |p| < r for every point", wrong == 0 && checked > 490000, "%zu wrong of %zu", wrong, checked);
    CHECK("near-surface points concentrate at the surface", near > 100000, "%zu within 0.03", near);
    /* points come back in the order they were drawn: the uniform ones first, spread over
     * the cube, then the near-surface ones, every one close to the sphere */
    size_t near_tail = 0, far_head = 0;
    for (size_t i = 0; i < n; i++) {
        double rr = sqrt((double)pts[3 * i] * pts[3 * i] + (double)pts[3 * i + 1] * pts[3 * i + 1] + (double)pts[3 * i + 2] * pts[3 * i + 2]);
        if (i >= 400000) near_tail += fabs(rr - R) < 0.06;
        else far_head += fabs(rr - R) > 0.1;
    }
    CHECK("points read back in the written order (uniform first, then near-surface)", near_tail == 100000 && far_head > 200000,
          "%zu of 100000 tail points near the surface, %zu head points far", near_tail, far_head);
    free(pts);
    free(occ);
    /* inside fraction of the uniform points = volume / cube volume within 1% (index.tsv) */
    snprintf(p, sizeof p, "%s/sp1/index.tsv", D);
    tsv_table t;
    if (tsv_read(&t, p, &e) == 0) {
        double frac = atof(t.rows[0][tsv_col(&t, "inside_fraction")]);
        CHECK_NEAR("inside fraction x cube volume = mesh volume within 1%", frac * 1.1 * 1.1 * 1.1, vol, 0.01 * vol);
        tsv_free(&t);
    }
    (void)inside;
    (void)uniform;
    rc = sh("%s/trishift-sample --in meshes=%s/sph --out samples=%s/sp3 --param uniform=0 --param near_surface=0 --progress none >/dev/null 2>&1", BIN, D, D);
    CHECK("sample with no points: exit 2", rc == 2, "rc %d", rc);

    /* a hollow ball (an inward inner sphere inside the outer one): the level
     * set reads the enclosed void as solid; the mesh's parity says outside */
    mesh shell, inner;
    uv_sphere(&shell, 0.4, 96, 48);
    uv_sphere(&inner, 0.25, 96, 48);
    int32_t off = (int32_t)shell.nv;
    for (size_t i = 0; i < inner.nv; i++) mesh_vertex(&shell, inner.v[3 * i], inner.v[3 * i + 1], inner.v[3 * i + 2]);
    for (size_t f = 0; f < inner.nf; f++) mesh_tri(&shell, off + inner.f[3 * f], off + inner.f[3 * f + 2], off + inner.f[3 * f + 1]);
    double svol = mesh_signed_volume(&shell);
    mesh_free(&inner);
    meshset_row srow = {"hollow", "ball", "", "test", "train", "-", 0, 0};
    snprintf(dir, sizeof dir, "%s/hollow", D);
    meshset_put_mesh(dir, &srow, &shell, &e);
    meshset_write_index(dir, &srow, 1, &e);
    mesh_free(&shell);
    rc = sh("%s/trishift-sample --in meshes=%s/hollow --out samples=%s/hs --param uniform=100000 --param near_surface=1000 --threads 2 --progress none "
            ">%s/hs.log 2>&1", BIN, D, D, D);
    snprintf(p, sizeof p, "%s/hs/index.tsv", D);
    int hok = rc == 0 && tsv_read(&t, p, &e) == 0;
    double hfrac = hok ? atof(t.rows[0][tsv_col(&t, "inside_fraction")]) : -1, hz = hok ? atof(t.rows[0][tsv_col(&t, "occupancy_z")]) : -1;
    int by_mesh = hok && !strcmp(t.rows[0][tsv_col(&t, "decided_by")], "mesh");
    printf("  hollow ball: inside fraction %.4f, shell volume share %.4f (%.1f sd), decided by %s\n", hfrac, svol / (1.1 * 1.1 * 1.1), hz,
           hok ? t.rows[0][tsv_col(&t, "decided_by")] : "?");
    CHECK("a hollow ball: the level set's wrong sign is caught, the mesh decides every point", by_mesh, "rc %d", rc);
    CHECK("... and the inside fraction is the shell's volume share (within 4 sd), not the full ball's", hok && hz < 4 &&
          fabs(hfrac * 1.331 - svol) < 0.05 * svol, "fraction %.4f", hfrac);
    if (hok) tsv_free(&t);
}

/* The level set's per-thread accessor must follow the level set it reads:
 * sample frees each shape's level set and makes the next one, at times at
 * the freed one's address. A box holding the origin alternates with an
 * empty mesh (made with so few allocations that the new level set lands
 * where the freed one was); each new level set must say at the origin
 * whether it holds it. A stale accessor aborted on its cleared tree, so the
 * loop runs in a child. OpenVDB's threads make the heap's order vary: about
 * one level set in 80 lands at the address just freed, so 800 of them do
 * (all miss with probability about e^-10). */
#define LEVELSETS 800
static int levelset_sequence(int *same_address) {
    int wrong = 0;
    const vdb_levelset *prev = NULL;
    *same_address = 0;
    for (int i = 0; i < LEVELSETS; i++) {
        mesh m;
        mesh_init(&m);
        if (i % 2 == 0) mesh_box(&m, 0, 0, 0, 0.2, 0.2, 0.2);
        char msg[256];
        vdb_levelset *ls = vdb_levelset_new(m.v, m.nv, m.f, m.nf, 0.02, 3.0, msg, sizeof msg);
        mesh_free(&m);
        if (!ls) return 100;
        *same_address += ls == prev;
        prev = ls;
        const float origin[3] = {0, 0, 0};
        float v = vdb_levelset_value(ls, origin);
        wrong += i % 2 ? !(v > 0) : !(v < 0);
        vdb_levelset_free(ls);
    }
    return wrong;
}

static void test_levelset_reuse(void) {
    fflush(stdout);
    pid_t pid = fork();
    if (pid == 0) {
        int same, wrong = levelset_sequence(&same);
        _exit((wrong > 0) | (same == 0) << 1);
    }
    int status = 0;
    waitpid(pid, &status, 0);
    int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    CHECK("each new level set, at a freed one's address or not, reads its own grid", code >= 0 && !(code & 1), "child %s %d",
          code >= 0 ? "exit" : "signal", code >= 0 ? code : WTERMSIG(status));
    CHECK("... and some of them were made at the freed one's address (what the check is for)", code >= 0 && !(code & 2), "child exit %d", code);
}

int main(void) {
    TEST_BEGIN();
    if (getenv("BIN")) BIN = getenv("BIN");
    if (!mkdtemp(D)) { printf("FAIL mkdtemp: cannot make %s\n", D); return 1; }
    test_import();
    test_watertight();
    test_sample();
    test_levelset_reuse();
    ts_err e = {0};
    fs_rm_rf(D, &e);
    return TEST_END();
}
