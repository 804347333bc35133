/* The judge, evaluation, pictures and report stages on shapes whose answers
 * are known: boxes and balls as two domains; the one-sided CD of a cube
 * against a shifted cube computed independently by quadrature; outputs that
 * are target shapes (MMD-CD exactly 0); a judge that must tell boxes from
 * balls; a cube's silhouette against its projected hull; plots read back
 * pixel by pixel; a report whose HTML names only images that exist. */
#include <cairo.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "core/tsv.h"
#include "geom/mesh.h"
#include "geom/meshset.h"
#include "io/plot.h"
#include "io/render.h"
#include "testhelp.h"
#include "teststage.h"
#include "testshapes.h"

static char D[64] = "/tmp/ts-evalstages-XXXXXX";
static const char *BIN = "bin";

/* a meshset of boxes (domain box) and balls (domain ball); sizes vary with the index */
static int make_shapes(void) {
    char dir[512];
    snprintf(dir, sizeof dir, "%s/shapes", D);
    meshset_row rows[20];
    ts_err e = {0};
    int n = 0, rc = 0;
    for (int i = 0; i < 10; i++) {
        mesh m;
        mesh_init(&m);
        meshset_row *r = &rows[n++];
        memset(r, 0, sizeof *r);
        snprintf(r->id, sizeof r->id, "box-%02d", i);
        snprintf(r->domain, sizeof r->domain, "box");
        snprintf(r->source, sizeof r->source, "test");
        snprintf(r->split, sizeof r->split, "%s", i < 7 ? "train" : "test");
        snprintf(r->counterpart, sizeof r->counterpart, "%s", i < 7 ? "-" : "cp-ball");
        mesh_box(&m, 0, 0, 0, 0.5, 0.25 + 0.025 * i, 0.5 - 0.02 * i);
        rc |= meshset_put_mesh(dir, r, &m, &e);
        mesh_free(&m);
        mesh_init(&m);
        r = &rows[n++];
        memset(r, 0, sizeof *r);
        snprintf(r->id, sizeof r->id, "ball-%02d", i);
        snprintf(r->domain, sizeof r->domain, "ball");
        snprintf(r->source, sizeof r->source, "test");
        snprintf(r->split, sizeof r->split, "%s", i < 7 ? "train" : "test");
        snprintf(r->counterpart, sizeof r->counterpart, "-");
        uv_sphere(&m, 0.3 + 0.02 * i, 48, 24);
        rc |= meshset_put_mesh(dir, r, &m, &e);
        mesh_free(&m);
    }
    rc |= meshset_write_index(dir, rows, (size_t)n, &e);
    /* the "translations": each test box's output is a training ball itself (same id, same mesh) */
    snprintf(dir, sizeof dir, "%s/outputs", D);
    for (int i = 7; i < 10; i++) {
        mesh m;
        mesh_init(&m);
        meshset_row *r = &rows[i - 7];
        memset(r, 0, sizeof *r);
        snprintf(r->id, sizeof r->id, "ball-%02d", i - 7);
        snprintf(r->domain, sizeof r->domain, "ball");
        snprintf(r->source, sizeof r->source, "box-%02d", i);
        snprintf(r->split, sizeof r->split, "test");
        snprintf(r->counterpart, sizeof r->counterpart, "-");
        uv_sphere(&m, 0.3 + 0.02 * (i - 7), 48, 24);
        rc |= meshset_put_mesh(dir, r, &m, &e);
        mesh_free(&m);
    }
    rc |= meshset_write_index(dir, rows, 3, &e);
    /* the training balls alone, as a model's samples would be (mode generation) */
    snprintf(dir, sizeof dir, "%s/balls", D);
    for (int i = 0; i < 7; i++) {
        mesh m;
        uv_sphere(&m, 0.3 + 0.02 * i, 48, 24);
        meshset_row *r = &rows[i];
        memset(r, 0, sizeof *r);
        snprintf(r->id, sizeof r->id, "ball-%02d", i); /* the training ball's id: the same evaluation cloud */
        snprintf(r->domain, sizeof r->domain, "ball");
        snprintf(r->source, sizeof r->source, "-");
        snprintf(r->split, sizeof r->split, "sample");
        snprintf(r->counterpart, sizeof r->counterpart, "-");
        rc |= meshset_put_mesh(dir, r, &m, &e);
        mesh_free(&m);
    }
    rc |= meshset_write_index(dir, rows, 7, &e);
    /* the counterpart of every test box: a ball (the ideal translation) */
    snprintf(dir, sizeof dir, "%s/counterparts", D);
    mesh m;
    mesh_init(&m);
    memset(&rows[0], 0, sizeof rows[0]);
    snprintf(rows[0].id, sizeof rows[0].id, "cp-ball");
    snprintf(rows[0].domain, sizeof rows[0].domain, "ball");
    snprintf(rows[0].source, sizeof rows[0].source, "-");
    snprintf(rows[0].split, sizeof rows[0].split, "test");
    snprintf(rows[0].counterpart, sizeof rows[0].counterpart, "-");
    uv_sphere(&m, 0.3, 48, 24);
    rc |= meshset_put_mesh(dir, &rows[0], &m, &e);
    mesh_free(&m);
    rc |= meshset_write_index(dir, rows, 1, &e);
    /* a cube and the cube shifted by 0.25 along x */
    snprintf(dir, sizeof dir, "%s/cube", D);
    meshset_row cr[2] = {{"cube", "box", "", "-", "test", "-", 0, 0}, {"cube-shifted", "ball", "", "cube", "train", "-", 0, 0}};
    mesh_init(&m);
    mesh_box(&m, 0, 0, 0, 0.5, 0.5, 0.5);
    rc |= meshset_put_mesh(dir, &cr[0], &m, &e);
    mesh_free(&m);
    mesh_init(&m);
    mesh_box(&m, 0.25, 0, 0, 0.5, 0.5, 0.5);
    rc |= meshset_put_mesh(dir, &cr[1], &m, &e);
    mesh_free(&m);
    rc |= meshset_write_index(dir, cr, 2, &e);
    if (rc) printf("  make_shapes: %s\n", e.msg);
    return rc;
}

static double summary_num(const char *dir, const char *metric) {
    char p[600];
    snprintf(p, sizeof p, "%s/summary.tsv", dir);
    tsv_table t;
    ts_err e = {0};
    if (tsv_read(&t, p, &e)) return NAN;
    char **row = tsv_find(&t, metric);
    double v = row ? atof(row[tsv_col(&t, "value")]) : NAN;
    tsv_free(&t);
    return v;
}

#define PN_SMALL "--param points=256 --param mlp=16,32,64 --param fc=32,16 --param batch_size=4 --param draws=2 --param lr=0.003"

static void test_pointnet(void) {
    int rc = sh("%s/trishift-pointnet --in meshes=%s/shapes --out judge=%s/judge " PN_SMALL " --param steps=300 --param checkpoint_every=50 "
                "--threads 2 --progress none --metrics %s/pn.yaml >%s/pn.log 2>&1",
                BIN, D, D, D, D);
    char p[600];
    snprintf(p, sizeof p, "%s/judge/accuracy.tsv", D);
    tsv_table t;
    ts_err e = {0};
    int ok = rc == 0 && !tsv_read(&t, p, &e);
    double acc = -1;
    if (ok) {
        char **row = tsv_find(&t, "all");
        acc = row ? atof(row[tsv_col(&t, "accuracy")]) : -1;
        tsv_free(&t);
    }
    CHECK("pointnet: the judge tells held-out boxes from balls (accuracy 1)", ok && acc == 1.0, "rc %d, accuracy %g (see %s/pn.log)", rc, acc, D);
    snprintf(p, sizeof p, "%s/judge/confusion.tsv", D);
    char *txt = NULL;
    size_t len = 0;
    ok = !fs_read_all(p, 1 << 20, &txt, &len, &e);
    CHECK("pointnet: the confusion matrix counts 3 test shapes of each domain on the diagonal",
          ok && strstr(txt, "box\t3\t0") && strstr(txt, "ball\t0\t3"), "%s", txt ? txt : e.msg);
    free(txt);
    /* SIGKILL after step 50, resumed: the same judge bytes */
    rc = sh("TS_KILL_AT=pointnet.step:120 %s/trishift-pointnet --in meshes=%s/shapes --out judge=%s/jk " PN_SMALL
            " --param steps=300 --param checkpoint_every=50 --threads 2 --progress none >/dev/null 2>&1",
            BIN, D, D);
    int rc2 = sh("%s/trishift-pointnet --in meshes=%s/shapes --out judge=%s/jk " PN_SMALL
                 " --param steps=300 --param checkpoint_every=50 --threads 2 --progress none --resume >/dev/null 2>&1",
                 BIN, D, D);
    char a[600], b[600];
    snprintf(a, sizeof a, "%s/judge/judge.h5", D);
    snprintf(b, sizeof b, "%s/jk/judge.h5", D);
    CHECK("pointnet: killed at step 120 and resumed, the judge equals the uninterrupted one's bytes", rc == 137 && rc2 == 0 && same_file(a, b),
          "rc %d / %d", rc, rc2);
    /* two data-parallel ranks train the same judge (to float rounding) */
    rc = sh("%s/trishift-pointnet --in meshes=%s/shapes --out judge=%s/jr " PN_SMALL " --param steps=300 --param checkpoint_every=50 --threads 1 --ranks 2 "
            "--progress none >%s/jr.log 2>&1",
            BIN, D, D, D);
    snprintf(p, sizeof p, "%s/jr/accuracy.tsv", D);
    ok = rc == 0 && !tsv_read(&t, p, &e);
    acc = -1;
    if (ok) {
        char **row = tsv_find(&t, "all");
        acc = row ? atof(row[tsv_col(&t, "accuracy")]) : -1;
        tsv_free(&t);
    }
    CHECK("pointnet --ranks 2: the judge trained by two MPI ranks is as accurate (1.0)", ok && acc == 1.0, "rc %d, accuracy %g (see %s/jr.log)", rc, acc, D);
    rc = sh("%s/trishift-pointnet --in meshes=%s/shapes --out judge=%s/j1 --param domains=box " PN_SMALL " --progress none 2>%s/err.txt", BIN, D, D, D);
    snprintf(p, sizeof p, "%s/err.txt", D);
    txt = NULL;
    fs_read_all(p, 1 << 20, &txt, &len, &e);
    snprintf(p, sizeof p, "%s/j1", D);
    CHECK("pointnet: one domain is refused (exit 2, a message, nothing published)", rc == 2 && txt && strstr(txt, "two or more domains") && !fs_exists(p),
          "rc %d: %s", rc, txt ? txt : "");
    free(txt);
}

/* squared distance from p to the surface of the box centred at c with half size h */
static double box_surface_d2(const double p[3], const double c[3], double h) {
    double q[3], out = 0, in = INFINITY;
    int inside = 1;
    for (int k = 0; k < 3; k++) {
        q[k] = fabs(p[k] - c[k]) - h;
        if (q[k] > 0) out += q[k] * q[k], inside = 0;
        if (-q[k] < in) in = -q[k];
    }
    return inside ? in * in : out;
}

/* the mean over the unit cube's surface of the squared distance to the shifted cube's surface, by a midpoint rule */
static double cube_shift_cd(double shift) {
    const int G = 400;
    double sum = 0, c[3] = {shift, 0, 0};
    for (int axis = 0; axis < 3; axis++)
        for (int side = -1; side <= 1; side += 2)
            for (int i = 0; i < G; i++)
                for (int j = 0; j < G; j++) {
                    double p[3], u = -0.5 + (i + 0.5) / G, v = -0.5 + (j + 0.5) / G;
                    p[axis] = 0.5 * side, p[(axis + 1) % 3] = u, p[(axis + 2) % 3] = v;
                    sum += box_surface_d2(p, c, 0.5);
                }
    return sum / (6.0 * G * G);
}

/* valid_success against volumes computed here: each test box's output is a training ball, valid when the judge
 * says ball, the mesh is whole and its volume is 0.5-2x the box's; then a ball with a detached box (not whole);
 * then mode generation on the target's own training shapes. */
static void valid_cases(void) {
    char ev[600], p[600];
    /* each test box's output a ball, two of them within 0.5-2x of the box's volume and one below */
    const double radius[3] = {0.45, 0.38, 0.6};
    int want = 0, rc = 0;
    meshset_row rows[3];
    ts_err e = {0};
    snprintf(p, sizeof p, "%s/outputs3", D);
    for (int i = 7; i < 10; i++) {
        mesh box, ball;
        mesh_init(&box);
        mesh_box(&box, 0, 0, 0, 0.5, 0.25 + 0.025 * i, 0.5 - 0.02 * i);
        uv_sphere(&ball, radius[i - 7], 48, 24);
        double r = fabs(mesh_signed_volume(&ball)) / fabs(mesh_signed_volume(&box));
        want += r >= 0.5 && r <= 2;
        meshset_row *w = &rows[i - 7];
        memset(w, 0, sizeof *w);
        snprintf(w->id, sizeof w->id, "ball-%02d", i - 7), snprintf(w->domain, sizeof w->domain, "ball"), snprintf(w->source, sizeof w->source, "box-%02d", i);
        snprintf(w->split, sizeof w->split, "test"), snprintf(w->counterpart, sizeof w->counterpart, "-");
        rc |= meshset_put_mesh(p, w, &ball, &e);
        mesh_free(&box), mesh_free(&ball);
    }
    rc |= meshset_write_index(p, rows, 3, &e);
    rc = rc ? rc : sh("%s/trishift-evaluate --in sources=%s/shapes --in outputs=%s/outputs3 --in target=%s/shapes --in judge=%s/judge --param source_domain=box "
                      "--param target_domain=ball --param points=256 --out evaluation=%s/ev_valid --progress none >/dev/null 2>&1",
                      BIN, D, D, D, D, D);
    snprintf(ev, sizeof ev, "%s/ev_valid", D);
    /* each row: valid exactly when judged ball and 0.5-2x the volume computed here */
    tsv_table t;
    int rows_ok, agree = 0, judged_out_of_range = 0, nvalid = 0;
    char tp[700];
    snprintf(tp, sizeof tp, "%s/per_shape.tsv", ev);
    rows_ok = !tsv_read(&t, tp, &e) && t.nrows == 3;
    for (size_t k = 0; rows_ok && k < t.nrows; k++) {
        int i = atoi(t.rows[k][tsv_col(&t, "id")] + 4) - 7; /* box-07.. */
        mesh box, ball;
        mesh_init(&box);
        mesh_box(&box, 0, 0, 0, 0.5, 0.25 + 0.025 * (i + 7), 0.5 - 0.02 * (i + 7));
        uv_sphere(&ball, radius[i], 48, 24);
        double r = fabs(mesh_signed_volume(&ball)) / fabs(mesh_signed_volume(&box));
        mesh_free(&box), mesh_free(&ball);
        int judged = !strcmp(t.rows[k][tsv_col(&t, "judged")], "target"), in_range = r >= 0.5 && r <= 2, valid = !strcmp(t.rows[k][tsv_col(&t, "valid")], "yes");
        agree += valid == (judged && in_range);
        judged_out_of_range += judged && !in_range;
        nvalid += valid;
    }
    if (rows_ok) tsv_free(&t);
    double vs = summary_num(ev, "valid_success");
    CHECK("evaluate: valid exactly where judged ball and 0.5-2x the box's volume (computed here), one judged ball too small; valid_success their mean",
          rc == 0 && rows_ok && agree == 3 && judged_out_of_range >= 1 && want >= 1 && fabs(vs - nvalid / 3.0) < 1e-5 /* summary.tsv keeps 6 digits */, "rc %d: agree %d, judged but out of range %d, valid_success %g",
          rc, agree, judged_out_of_range, vs);
    CHECK("evaluate: one-piece outputs are whole, one component each", summary_num(ev, "whole") == 1 && summary_num(ev, "components") == 1, "%g %g",
          summary_num(ev, "whole"), summary_num(ev, "components"));
    /* box-07's output: its ball plus a detached box holding a third of the volume */
    snprintf(p, sizeof p, "%s/outputs2", D);
    meshset_row r;
    memset(&r, 0, sizeof r);
    snprintf(r.id, sizeof r.id, "ball-00"), snprintf(r.domain, sizeof r.domain, "ball"), snprintf(r.source, sizeof r.source, "box-07");
    snprintf(r.split, sizeof r.split, "test"), snprintf(r.counterpart, sizeof r.counterpart, "-");
    mesh m;
    uv_sphere(&m, 0.55, 48, 24);
    mesh_box(&m, 0, 1.2, 0, 0.3, 0.3, 0.3);
    rc = meshset_put_mesh(p, &r, &m, &e) || meshset_write_index(p, &r, 1, &e);
    mesh_free(&m);
    rc = rc ? rc : sh("%s/trishift-evaluate --in sources=%s/shapes --in outputs=%s/outputs2 --in target=%s/shapes --in judge=%s/judge --param source_domain=box "
                      "--param target_domain=ball --param points=256 --out evaluation=%s/ev_split --progress none >/dev/null 2>&1",
                      BIN, D, D, D, D, D);
    snprintf(ev, sizeof ev, "%s/ev_split", D);
    CHECK("evaluate: a ball with a detached box is not whole (2 components) and not a valid success", rc == 0 && summary_num(ev, "whole") == 0 &&
          summary_num(ev, "components") == 2 && summary_num(ev, "valid_success") == 0, "rc %d: whole %g, components %g, valid %g", rc,
          summary_num(ev, "whole"), summary_num(ev, "components"), summary_num(ev, "valid_success"));
    /* generation: the target's own training balls as samples */
    rc = sh("%s/trishift-evaluate --in outputs=%s/balls --in target=%s/shapes --param mode=generation --param target_domain=ball --param points=256 "
            "--out evaluation=%s/ev_gen --progress none >%s/ev_gen.log 2>&1",
            BIN, D, D, D, D);
    snprintf(ev, sizeof ev, "%s/ev_gen", D);
    CHECK("evaluate generation: training shapes as samples: MMD-CD 0, COV 1 of the train shapes, whole, mean volume ratio 1",
          rc == 0 && summary_num(ev, "mmd_cd") == 0 && summary_num(ev, "cov_train") == 1 && summary_num(ev, "whole") == 1 &&
              fabs(summary_num(ev, "volume_ratio") - 1) < 1e-4 && isfinite(summary_num(ev, "nna_test")),
          "rc %d: mmd %g cov %g whole %g volume %g", rc, summary_num(ev, "mmd_cd"), summary_num(ev, "cov_train"), summary_num(ev, "whole"),
          summary_num(ev, "volume_ratio"));
    rc = sh("%s/trishift-evaluate --in outputs=%s/balls --in target=%s/shapes --param mode=generation --param baseline=identity --param points=256 "
            "--out evaluation=%s/ev_genbad --progress none >/dev/null 2>&1", BIN, D, D, D);
    CHECK("evaluate generation: a baseline is refused (exit 2)", rc == 2, "rc %d", rc);
    /* baseline training: the same training balls, taken from the target itself (no outputs input) */
    rc = sh("%s/trishift-evaluate --in target=%s/shapes --param mode=generation --param baseline=training --param target_domain=ball --param points=256 "
            "--out evaluation=%s/ev_gentrain --progress none >%s/ev_gentrain.log 2>&1",
            BIN, D, D, D);
    char a[700], b[700];
    snprintf(a, sizeof a, "%s/ev_gen/summary.tsv", D);
    snprintf(b, sizeof b, "%s/ev_gentrain/summary.tsv", D);
    snprintf(ev, sizeof ev, "%s/ev_gentrain", D);
    CHECK("evaluate generation, baseline training: the summary of the training balls given as samples, byte for byte, and 1-NNA 0 against "
          "themselves (each one's nearest is its twin)",
          rc == 0 && same_file(a, b) && summary_num(ev, "nna_train") == 0, "rc %d, nna_train %g", rc, summary_num(ev, "nna_train"));
    rc = sh("%s/trishift-evaluate --in sources=%s/shapes --in target=%s/shapes --param baseline=training --param source_domain=box --param points=256 "
            "--out evaluation=%s/ev_trainbad --progress none 2>%s/ev_trainbad.log >/dev/null",
            BIN, D, D, D, D);
    snprintf(b, sizeof b, "%s/ev_trainbad.log", D);
    CHECK("evaluate: baseline training in mode translation is refused (exit 2), naming the mode", rc == 2 && file_has(b, "needs mode generation"), "rc %d", rc);
}

static void test_evaluate(void) {
    char ev[600], err_txt[600];
    snprintf(err_txt, sizeof err_txt, "%s/err.txt", D);
    /* the outputs are target training shapes themselves */
    int rc = sh("%s/trishift-evaluate --in sources=%s/shapes --in outputs=%s/outputs --in target=%s/shapes --in counterparts=%s/counterparts "
                "--in judge=%s/judge --param source_domain=box --param target_domain=ball --param points=256 --param method=balls --threads 2 "
                "--out evaluation=%s/ev --progress none >%s/ev.log 2>&1",
                BIN, D, D, D, D, D, D, D);
    snprintf(ev, sizeof ev, "%s/ev", D);
    CHECK("evaluate: runs on boxes translated to training balls", rc == 0, "rc %d (see %s/ev.log)", rc, D);
    CHECK("evaluate: outputs that are target training shapes have MMD-CD exactly 0", summary_num(ev, "mmd_cd") == 0, "%g", summary_num(ev, "mmd_cd"));
    CHECK("evaluate: the judge puts every ball output in the target domain (success 1)", summary_num(ev, "success_rate") == 1, "%g",
          summary_num(ev, "success_rate"));
    double paired = summary_num(ev, "paired_cd"), two = summary_num(ev, "cd_two_sided");
    CHECK("evaluate: paired CD against the ball counterpart is far below the CD to the box input", paired < 0.2 * two, "paired %g, input %g", paired, two);
    double fpd = summary_num(ev, "fpd");
    CHECK("evaluate: FPD is reported, finite and non-negative", isfinite(fpd) && fpd >= 0, "%g", fpd);
    double nna = summary_num(ev, "nna_test"), cov = summary_num(ev, "cov_test");
    CHECK("evaluate: 1-NNA and COV against the target test set are in [0, 1]", nna >= 0 && nna <= 1 && cov > 0 && cov <= 1, "%g %g", nna, cov);
    char p[700];
    snprintf(p, sizeof p, "%s/ev/per_shape.tsv", D);
    tsv_table t;
    ts_err e = {0};
    int ok = !tsv_read(&t, p, &e) && t.nrows == 3;
    char **row = ok ? tsv_find(&t, "box-08") : NULL;
    CHECK("evaluate: per_shape.tsv has a row per source with its output and nearest training shape",
          row && !strcmp(row[tsv_col(&t, "output")], "ball-01") && !strcmp(row[tsv_col(&t, "nearest_train")], "ball-01"), "%s",
          row ? row[tsv_col(&t, "nearest_train")] : e.msg);
    if (ok) tsv_free(&t);
    /* identity: the input is the output, CD 0, and nothing is a ball */
    rc = sh("%s/trishift-evaluate --in sources=%s/shapes --in target=%s/shapes --in judge=%s/judge --param baseline=identity --param source_domain=box "
            "--param target_domain=ball --param points=256 --out evaluation=%s/ev_id --progress none >/dev/null 2>&1",
            BIN, D, D, D, D);
    snprintf(ev, sizeof ev, "%s/ev_id", D);
    CHECK("evaluate: identity has one-sided CD exactly 0 and success 0", rc == 0 && summary_num(ev, "cd_input") == 0 && summary_num(ev, "success_rate") == 0,
          "rc %d, cd %g, success %g", rc, summary_num(ev, "cd_input"), summary_num(ev, "success_rate"));
    rc = sh("%s/trishift-evaluate --in sources=%s/shapes --in target=%s/shapes --param baseline=retrieval --param source_domain=box "
            "--param target_domain=ball --param points=256 --out evaluation=%s/ev_rt --progress none >/dev/null 2>&1",
            BIN, D, D, D);
    snprintf(ev, sizeof ev, "%s/ev_rt", D);
    CHECK("evaluate: retrieval's outputs are training shapes (MMD-CD 0), no judge needed", rc == 0 && summary_num(ev, "mmd_cd") == 0, "rc %d", rc);
    /* one-sided CD of a cube against a shifted cube: quadrature of the surfaces, plus the sampling of 2048 points */
    rc = sh("%s/trishift-evaluate --in sources=%s/cube --in outputs=%s/cube --in target=%s/cube --param source_domain=box --param target_domain=ball "
            "--param points=2048 --out evaluation=%s/ev_cube --progress none >/dev/null 2>&1",
            BIN, D, D, D, D);
    snprintf(ev, sizeof ev, "%s/ev_cube", D);
    double got = summary_num(ev, "cd_input"), want = cube_shift_cd(0.25);
    printf("  cube vs cube shifted by 0.25: one-sided CD %.5f, surfaces' %.5f by quadrature\n", got, want);
    CHECK("evaluate: the one-sided CD of a cube to a shifted cube is the surfaces' (within 10% + the sampling's 0.0015)", fabs(got - want) < 0.1 * want + 0.0015,
          "%.5f vs %.5f", got, want);
    /* bad inputs: exit 2, a message, nothing published */
    rc = sh("%s/trishift-evaluate --in sources=%s/counterparts --in outputs=%s/outputs --in target=%s/shapes --param source_split=all --param points=256 "
            "--out evaluation=%s/bad1 --progress none 2>%s",
            BIN, D, D, D, D, err_txt);
    char *txt = NULL;
    size_t len = 0;
    fs_read_all(err_txt, 1 << 20, &txt, &len, &e);
    snprintf(p, sizeof p, "%s/bad1", D);
    CHECK("evaluate: outputs that translate none of the sources: exit 2, says so, nothing published",
          rc == 2 && txt && strstr(txt, "none of its meshes is the translation") && !fs_exists(p), "rc %d: %s", rc, txt ? txt : "");
    free(txt), txt = NULL;
    rc = sh("%s/trishift-evaluate --in sources=%s/shapes --in outputs=%s/outputs --in target=%s/shapes --in judge=%s/shapes/index.tsv "
            "--param source_domain=box --param target_domain=ball --param points=256 --out evaluation=%s/bad2 --progress none 2>%s",
            BIN, D, D, D, D, D, err_txt);
    fs_read_all(err_txt, 1 << 20, &txt, &len, &e);
    snprintf(p, sizeof p, "%s/bad2.partial", D);
    CHECK("evaluate: a judge that is not an HDF5 judge: exit 2 naming the file, no partial output left", rc == 2 && txt && strstr(txt, "index.tsv") && !fs_exists(p),
          "rc %d: %s", rc, txt ? txt : "");
    free(txt), txt = NULL;
    rc = sh("%s/trishift-evaluate --in sources=%s/shapes --in outputs=%s/outputs --in target=%s/shapes --param source_domain=box "
            "--param target_domain=chair --param points=256 --out evaluation=%s/bad3 --progress none 2>%s",
            BIN, D, D, D, D, err_txt);
    fs_read_all(err_txt, 1 << 20, &txt, &len, &e);
    CHECK("evaluate: a target domain the target meshset lacks: exit 2, named", rc == 2 && txt && strstr(txt, "'chair'"), "rc %d: %s", rc, txt ? txt : "");
    free(txt), txt = NULL;
    rc = sh("%s/trishift-evaluate --in sources=%s/shapes --in outputs=%s/outputs --in target=%s/shapes --param source_domain=ball "
            "--param target_domain=ball --param points=256 --out evaluation=%s/bad4 --progress none 2>%s",
            BIN, D, D, D, D, err_txt);
    fs_read_all(err_txt, 1 << 20, &txt, &len, &e);
    snprintf(p, sizeof p, "%s/bad4", D);
    CHECK("evaluate: target_domain equal to the source domain: exit 2, says so, nothing published",
          rc == 2 && txt && strstr(txt, "target_domain") && strstr(txt, "source domain") && !fs_exists(p), "rc %d: %s", rc, txt ? txt : "");
    free(txt), txt = NULL;
    /* the default target is the first train row's domain: the target set's first train row is a box, as the sources' */
    rc = sh("%s/trishift-evaluate --in sources=%s/shapes --in outputs=%s/outputs --in target=%s/shapes --param source_domain=box "
            "--param points=256 --out evaluation=%s/bad5 --progress none 2>%s",
            BIN, D, D, D, D, err_txt);
    fs_read_all(err_txt, 1 << 20, &txt, &len, &e);
    CHECK("evaluate: no target_domain, and the target set's first train row has the source's domain: exit 2", rc == 2 && txt && strstr(txt, "'box'"), "rc %d: %s",
          rc, txt ? txt : "");
    free(txt);
    valid_cases();
}

/* convex hull area of n 2-D points (monotone chain) */
static int cmp_pt(const void *a, const void *b) {
    const double *p = a, *q = b;
    return p[0] < q[0] ? -1 : p[0] > q[0] ? 1 : p[1] < q[1] ? -1 : p[1] > q[1];
}
static double cross(const double *o, const double *a, const double *b) { return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]); }
static double hull_area(double (*p)[2], int n, double *perimeter) {
    qsort(p, (size_t)n, sizeof *p, cmp_pt);
    double h[32][2];
    int k = 0;
    for (int i = 0; i < n; i++) {
        while (k >= 2 && cross(h[k - 2], h[k - 1], p[i]) <= 0) k--;
        memcpy(h[k++], p[i], sizeof h[0]);
    }
    for (int i = n - 2, t = k + 1; i >= 0; i--) {
        while (k >= t && cross(h[k - 2], h[k - 1], p[i]) <= 0) k--;
        memcpy(h[k++], p[i], sizeof h[0]);
    }
    double a = 0, per = 0;
    for (int i = 0; i + 1 < k; i++) a += h[i][0] * h[i + 1][1] - h[i + 1][0] * h[i][1], per += hypot(h[i + 1][0] - h[i][0], h[i + 1][1] - h[i][1]);
    *perimeter = per;
    return fabs(a) / 2;
}

static void test_render(void) {
    ts_err e = {0};
    renderer *r = NULL;
    const int W = 256, H = 256;
    int rc = renderer_open(&r, W, H, &e);
    CHECK("render: an OpenGL context off screen through EGL", rc == 0, "%s", e.msg);
    if (rc) return;
    printf("  renderer: %s\n", renderer_name(r));
    unsigned char *px = malloc((size_t)W * H * 4);
    mesh m;
    mesh_init(&m);
    mesh_box(&m, 0, 0, 0, 0.5, 0.5, 0.5);
    render_view v = render_default_view();
    rc = renderer_draw(r, &m, &v, px, &e);
    long shaded = 0;
    for (long i = 0; i < (long)W * H; i++) shaded += px[4 * i] < 250 || px[4 * i + 1] < 250 || px[4 * i + 2] < 250;
    /* the silhouette from the camera, projected here with its own look-at and perspective */
    double az = v.azimuth_deg * M_PI / 180, el = v.elevation_deg * M_PI / 180, t = 1 / tan(0.5 * v.fov_deg * M_PI / 180);
    double eye[3] = {v.distance * sin(az) * cos(el), v.distance * sin(el), v.distance * cos(az) * cos(el)};
    double f[3] = {-eye[0] / v.distance, -eye[1] / v.distance, -eye[2] / v.distance};
    double s[3] = {-f[2], 0, f[0]}, sl = hypot(s[0], s[2]);
    s[0] /= sl, s[2] /= sl;
    double u[3] = {s[1] * f[2] - s[2] * f[1], s[2] * f[0] - s[0] * f[2], s[0] * f[1] - s[1] * f[0]};
    double pts[8][2];
    for (int c = 0; c < 8; c++) {
        double p[3] = {c & 1 ? 0.5 : -0.5, c & 2 ? 0.5 : -0.5, c & 4 ? 0.5 : -0.5}, q[3] = {p[0] - eye[0], p[1] - eye[1], p[2] - eye[2]};
        double xc = q[0] * s[0] + q[1] * s[1] + q[2] * s[2], yc = q[0] * u[0] + q[1] * u[1] + q[2] * u[2], zc = q[0] * f[0] + q[1] * f[1] + q[2] * f[2];
        pts[c][0] = (t * xc / zc + 1) / 2 * W;
        pts[c][1] = (1 - t * yc / zc) / 2 * H;
    }
    double per, area = hull_area(pts, 8, &per);
    printf("  cube silhouette: %ld pixels, projected hull %.0f (perimeter %.0f)\n", shaded, area, per);
    CHECK("render: a cube's silhouette has its projected hull's pixel count (within half the perimeter + 1%)",
          rc == 0 && fabs((double)shaded - area) < 0.5 * per + 0.01 * area, "%ld vs %.0f (%s)", shaded, area, e.msg);
    /* its faces are shaded differently (three visible faces, three grey levels) */
    int levels[256] = {0}, distinct = 0;
    for (long i = 0; i < (long)W * H; i++)
        if (px[4 * i] < 250) levels[px[4 * i]]++;
    for (int g = 0; g < 256; g++) distinct += levels[g] > 2000;
    CHECK("render: the three visible faces get three distinct shades", distinct == 3, "%d levels with > 2000 pixels", distinct);
    mesh_free(&m);
    mesh_init(&m);
    rc = renderer_draw(r, &m, &v, px, &e);
    long white = 0;
    for (long i = 0; i < (long)W * H * 4; i++) white += px[i] == 255;
    CHECK("render: an empty mesh gives a white picture", rc == 0 && white == (long)W * H * 4, "%ld of %ld", white, (long)W * H * 4);
    free(px);
    renderer_close(r);

    /* the stage: a grid of boxes | outputs, one row per test box, a blank cell where a box has no output */
    rc = sh("%s/trishift-render --in meshes=%s/shapes --in meshes=%s/outputs --param columns=input,output --param domain=box --param size=64 "
            "--out images=%s/img --progress none >%s/render.log 2>&1",
            BIN, D, D, D, D);
    char p[600];
    snprintf(p, sizeof p, "%s/img/grid.png", D);
    cairo_surface_t *g = cairo_image_surface_create_from_png(p);
    int gw = cairo_image_surface_get_width(g), gh = cairo_image_surface_get_height(g);
    CHECK("render: the grid has 3 rows and 2 columns of 64-pixel thumbnails (plus titles and labels)", rc == 0 && gw == 150 + 2 * 64 && gh == 28 + 3 * 64,
          "rc %d, %dx%d (see %s/render.log)", rc, gw, gh, D);
    cairo_surface_destroy(g);
    snprintf(p, sizeof p, "%s/img/index.tsv", D);
    tsv_table tt;
    int ok = !tsv_read(&tt, p, &e);
    CHECK("render: index.tsv lists the 6 thumbnails", ok && tt.nrows == 6, "%zu rows", ok ? tt.nrows : 0);
    if (ok) tsv_free(&tt);

    /* a real collection's long file names: the label column widens to the widest id instead of cutting it */
    char lp[600];
    snprintf(lp, sizeof lp, "%s/longnames", D);
    mesh_free(&m);
    mesh_init(&m);
    mesh_box(&m, 0, 0, 0, 0.5, 0.3, 0.4);
    meshset_row lr[2];
    memset(lr, 0, sizeof lr);
    const char *ids[2] = {"short", "an-uncommonly-long-real-file-name-of-a-chair-0042"};
    for (int i = 0; i < 2; i++) {
        snprintf(lr[i].id, sizeof lr[i].id, "%s", ids[i]);
        snprintf(lr[i].domain, sizeof lr[i].domain, "box"), snprintf(lr[i].source, sizeof lr[i].source, "test");
        snprintf(lr[i].split, sizeof lr[i].split, "test"), snprintf(lr[i].counterpart, sizeof lr[i].counterpart, "-");
        meshset_put_mesh(lp, &lr[i], &m, &e);
    }
    meshset_write_index(lp, lr, 2, &e);
    mesh_free(&m);
    rc = sh("%s/trishift-render --in meshes=%s --param columns=input --param size=64 --out images=%s/img_long --progress none >%s/render_long.log 2>&1", BIN, lp, D, D);
    snprintf(p, sizeof p, "%s/img_long/grid.png", D);
    g = cairo_image_surface_create_from_png(p);
    gw = cairo_image_surface_get_width(g);
    cairo_surface_destroy(g);
    cairo_surface_t *ms = cairo_image_surface_create(CAIRO_FORMAT_RGB24, 1, 1);
    cairo_t *cr = cairo_create(ms);
    cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_font_size(cr, 11);
    cairo_text_extents_t te;
    cairo_text_extents(cr, ids[1], &te);
    cairo_destroy(cr);
    cairo_surface_destroy(ms);
    CHECK("render: a 50-character id widens the label column past its width in 11 pt (no cut label)", rc == 0 && gw - 64 >= te.x_advance + 6 && gw - 64 > 150,
          "rc %d, label column %d px, the id needs %.0f", rc, gw - 64, te.x_advance);
}

static void test_plot(void) {
    ts_err e = {0};
    double x[2] = {0, 10}, y[2] = {0.5, 0.5};
    plot_series s = {.x = x, .y = y, .n = 2, .label = "half", .rgb = {0, 0, 0}, .width = 3};
    plot_spec sp = plot_spec_default("a flat line", "x", "y");
    sp.ymin = 0, sp.ymax = 1;
    char p[600];
    snprintf(p, sizeof p, "%s/plot.png", D);
    int rc = plot_png(p, &sp, &s, 1, &e);
    double px, py, qx, qy;
    plot_map(&sp, &s, 1, 5, 0.5, &px, &py);
    plot_map(&sp, &s, 1, 5, 0.8, &qx, &qy);
    cairo_surface_t *g = cairo_image_surface_create_from_png(p);
    int ok = rc == 0 && cairo_surface_status(g) == CAIRO_STATUS_SUCCESS && cairo_image_surface_get_width(g) == 640;
    const unsigned char *d = ok ? cairo_image_surface_get_data(g) : NULL;
    int stride = ok ? cairo_image_surface_get_stride(g) : 0;
#define PIX(X, Y) (d[(size_t)(int)(Y) * stride + 4 * (int)(X) + 1])
    CHECK("plot: the series is drawn where plot_map puts it (y = 0.5 mid-frame)", ok && PIX(px, py) < 60, "pixel %d", ok ? PIX(px, py) : -1);
    CHECK("plot: above the line the frame is background", ok && PIX(qx, qy) > 200, "pixel %d", ok ? PIX(qx, qy) : -1);
    int dark = 0;
    for (int yy = 30; ok && yy < 330; yy++)
        for (int xx = 30; xx < 70; xx++) dark += PIX(xx, yy) < 128;
    CHECK("plot: tick labels are drawn left of the frame", dark > 40, "%d dark pixels", dark);
#undef PIX
    cairo_surface_destroy(g);
    float loss[300];
    for (int i = 0; i < 300; i++) loss[i] = 1.0f / (1 + i);
    snprintf(p, sizeof p, "%s/loss.png", D);
    rc = plot_loss_png(p, loss, 300, "loss", &e);
    g = cairo_image_surface_create_from_png(p);
    CHECK("plot: a loss curve writes a 640x360 PNG", rc == 0 && cairo_image_surface_get_height(g) == 360, "rc %d", rc);
    cairo_surface_destroy(g);
}

static void test_report(void) {
    /* the same outputs labelled as the two plane modes, for Table 3 */
    int rc = 0;
    const char *labels[2] = {"full", "full (concat)"};
    for (int k = 0; k < 2; k++)
        rc |= sh("%s/trishift-evaluate --in sources=%s/shapes --in outputs=%s/outputs --in target=%s/shapes --param source_domain=box "
                 "--param target_domain=ball --param points=256 --param 'method=%s' --out evaluation=%s/ev_mode%d --progress none >/dev/null 2>&1",
                 BIN, D, D, D, labels[k], D, k);
    rc |= sh("%s/trishift-report --in evaluations=%s/ev_id --in evaluations=%s/ev --in evaluations=%s/ev_rt --in evaluations=%s/ev_mode0 "
             "--in evaluations=%s/ev_mode1 --in images=%s/img --out report=%s/rep --progress none >%s/report.log 2>&1",
             BIN, D, D, D, D, D, D, D, D);
    char p[600], *html = NULL;
    size_t len = 0;
    ts_err e = {0};
    snprintf(p, sizeof p, "%s/rep/report.html", D);
    int ok = rc == 0 && !fs_read_all(p, 1 << 24, &html, &len, &e);
    CHECK("report: writes report.html", ok, "rc %d (see %s/report.log)", rc, D);
    int imgs = 0, missing = 0;
    for (const char *q = html; ok && (q = strstr(q, "src=\"")); q += 5) {
        const char *end = strchr(q + 5, '"');
        char rel[300], path[1000];
        snprintf(rel, sizeof rel, "%.*s", (int)(end - q - 5), q + 5);
        snprintf(path, sizeof path, "%s/rep/%s", D, rel);
        imgs++;
        missing += !fs_exists(path) || rel[0] == '/';
    }
    CHECK("report: every image the page names is in the report folder (relative links)", ok && imgs >= 1 && missing == 0, "%d images, %d missing", imgs,
          missing);
    int tables = 0, empty = 0;
    for (const char *q = html; ok && (q = strstr(q, "<table>")); q += 7) {
        const char *end = strstr(q, "</table>");
        int digits = 0;
        for (const char *c = strstr(q, "<td"); c && c < end; c = strstr(c + 3, "<td")) {
            const char *gt = strchr(c, '>');
            digits += gt && gt[1] >= '0' && gt[1] <= '9';
        }
        tables++;
        empty += digits == 0;
    }
    CHECK("report: every table has numbers (Table 1, Table 2, paired, success, FPD, Table 3, all metrics)", ok && tables >= 7 && empty == 0,
          "%d tables, %d empty", tables, empty);
    CHECK("report: Table 3 sets the cross-plane model against the concat one", ok && strstr(html, "Table 3: cross-plane against concat") &&
                                                                                  strstr(html, "<td>cross-plane</td>") && strstr(html, "<td>concat</td>"),
          "no Table 3");
    CHECK("report: rows are labelled by method", ok && strstr(html, "<td>identity</td>") && strstr(html, "<td>balls</td>") && strstr(html, "<td>retrieval</td>"),
          "labels missing");
    free(html);
    snprintf(p, sizeof p, "%s/rep/report.csv", D);
    tsv_table t;
    char *csv = NULL;
    ok = !fs_read_all(p, 1 << 24, &csv, &len, &e);
    CHECK("report: report.csv has one line per cell", ok && strstr(csv, "table,direction,method,metric,value,lo,hi,n,step,key\n") &&
                                                         strstr(csv, "\"box -> ball\",\"balls\",mmd_cd,0,"),
          "%s", csv ? csv : e.msg);
    free(csv);
    (void)t;
}

int main(void) {
    TEST_BEGIN();
    if (!mkdtemp(D)) { printf("FAIL mkdtemp: cannot make %s\n", D); return 1; }
    if (getenv("BIN")) BIN = getenv("BIN");
    CHECK("shapes for the evaluation tests", make_shapes() == 0, "see above");
    test_pointnet();
    test_evaluate();
    test_render();
    test_plot();
    test_report();
    char cmd[128];
    snprintf(cmd, sizeof cmd, "rm -rf %s", D);
    if (th_failed == 0 && system(cmd)) return 1;
    return TEST_END();
}
