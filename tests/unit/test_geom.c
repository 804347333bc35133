/* Mesh primitives and PLY/meshset I/O: exact volumes, closed and
 * consistently oriented surfaces, the canonical frame, round trips and the
 * refusal of damaged files. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"
#include "geom/bvh.h"
#include "geom/mesh.h"
#include "geom/meshset.h"
#include "testhelp.h"

/* Closed and consistently oriented: every directed edge (a,b) occurs once and
 * its reverse (b,a) once. Returns the number of offending edges. */
static size_t bad_edges(const mesh *m) {
    size_t ne = 3 * m->nf;
    uint64_t *e = malloc(ne * sizeof *e);
    for (size_t t = 0; t < m->nf; t++)
        for (int k = 0; k < 3; k++) {
            uint64_t a = (uint32_t)m->f[3 * t + k], b = (uint32_t)m->f[3 * t + (k + 1) % 3];
            e[3 * t + k] = a << 32 | b;
        }
    int (*cmp)(const void *, const void *) = NULL;
    (void)cmp;
    for (size_t i = 1; i < ne; i++) /* insertion sort is plenty for test meshes */
        for (size_t j = i; j > 0 && e[j - 1] > e[j]; j--) { uint64_t x = e[j]; e[j] = e[j - 1]; e[j - 1] = x; }
    size_t bad = 0;
    for (size_t i = 0; i < ne; i++) {
        if (i + 1 < ne && e[i + 1] == e[i]) { bad++; continue; }
        uint64_t rev = (e[i] & 0xffffffffu) << 32 | e[i] >> 32;
        size_t lo = 0, hi = ne;
        while (lo < hi) { size_t mid = (lo + hi) / 2; if (e[mid] < rev) lo = mid + 1; else hi = mid; }
        if (lo == ne || e[lo] != rev) bad++;
    }
    free(e);
    return bad;
}

static void test_primitives(void) {
    mesh m;
    mesh_init(&m);
    mesh_box(&m, 0.1, 0.2, 0.3, 0.5, 0.25, 0.125);
    CHECK_NEAR("box volume", mesh_signed_volume(&m), 8 * 0.5 * 0.25 * 0.125, 1e-6);
    CHECK_NEAR("box area", mesh_area(&m), 8 * (0.5 * 0.25 + 0.25 * 0.125 + 0.5 * 0.125), 1e-6);
    CHECK("box closed and oriented", bad_edges(&m) == 0, "%zu bad edges", bad_edges(&m));
    mesh_free(&m);

    frame3 left = {{0, 0, 0}, {0, 0, 0.5}, {0, 0.5, 0}, {0.5, 0, 0}}; /* left-handed axes */
    mesh_box_frame(&m, &left);
    CHECK_NEAR("left-handed frame box still outward", mesh_signed_volume(&m), 1.0, 1e-6);
    mesh_free(&m);

    double p0[3] = {0, 0, 0}, p1[3] = {0.3, 0.4, 0};
    mesh_beam(&m, p0, p1, 0.1, 0.2);
    CHECK_NEAR("beam volume", mesh_signed_volume(&m), 0.5 * 0.1 * 0.2, 1e-6);
    CHECK("beam closed", bad_edges(&m) == 0, "%zu", bad_edges(&m));
    mesh_free(&m);

    int seg = 24;
    double c0[3] = {0.1, -0.2, 0.05}, c1[3] = {0.4, 0.5, -0.3}, r = 0.15;
    mesh_cylinder(&m, c0, c1, r, seg);
    double h = sqrt(0.09 + 0.49 + 0.1225);
    double poly = 0.5 * seg * sin(2 * M_PI / seg) * r * r;
    CHECK_NEAR("cylinder volume = polygon area x height", mesh_signed_volume(&m), poly * h, 1e-5);
    CHECK("cylinder closed and oriented", bad_edges(&m) == 0, "%zu", bad_edges(&m));
    mesh_free(&m);

    mesh_rounded_slab(&m, 0.2, -0.1, 0.3, 0.2, 0.08, 0.0, 0.05, 64);
    double area = 4 * 0.3 * 0.2 - (4 - M_PI) * 0.08 * 0.08;
    CHECK_NEAR("rounded slab volume", mesh_signed_volume(&m), area * 0.05, area * 0.05 * 1e-3);
    CHECK("rounded slab closed and oriented", bad_edges(&m) == 0, "%zu", bad_edges(&m));

    mesh_normalize(&m, 1.0);
    float lo[3], hi[3];
    mesh_bbox(&m, lo, hi);
    double longest = fmax(hi[0] - lo[0], fmax(hi[1] - lo[1], hi[2] - lo[2]));
    CHECK_NEAR("normalised longest side", longest, 1.0, 1e-6);
    CHECK_NEAR("normalised centre x", 0.5 * (lo[0] + hi[0]), 0.0, 1e-6);
    CHECK_NEAR("normalised centre z", 0.5 * (lo[2] + hi[2]), 0.0, 1e-6);
    mesh_free(&m);
}

static void test_io(void) {
    char dir[] = "/tmp/ts-geom-XXXXXX";
    if (!mkdtemp(dir)) { CHECK("a temporary folder", 0, "mkdtemp failed for %s", dir); return; }
    ts_err e = {0};
    mesh m, r;
    mesh_init(&m);
    double a[3] = {0, 0, 0}, b[3] = {0, 1, 0};
    mesh_cylinder(&m, a, b, 0.3, 12);
    mesh_box(&m, 0, 0.5, 0, 0.5, 0.1, 0.5);
    char p[256];
    snprintf(p, sizeof p, "%s/x.ply", dir);
    int rc = mesh_write_ply(&m, p, &e) || mesh_read_ply(&r, p, &e);
    CHECK("ply round trip is exact", rc == 0 && r.nv == m.nv && r.nf == m.nf && !memcmp(r.v, m.v, m.nv * 12) && !memcmp(r.f, m.f, m.nf * 12), "%s", e.msg);
    mesh_free(&r);

    /* damaged copies: truncated, index out of range, wrong magic */
    char *data;
    size_t len;
    fs_read_all(p, 1 << 20, &data, &len, &e);
    char q[256];
    snprintf(q, sizeof q, "%s/trunc.ply", dir);
    fs_write_atomic(q, data, len - 7, &e);
    ts_err_clear(&e);
    rc = mesh_read_ply(&r, q, &e);
    CHECK("ply truncated refused", rc == TS_EINPUT && strstr(e.msg, "truncated"), "%s", e.msg);
    int32_t big = 1 << 20;
    memcpy(data + len - 4, &big, 4);
    snprintf(q, sizeof q, "%s/index.ply", dir);
    fs_write_atomic(q, data, len, &e);
    ts_err_clear(&e);
    rc = mesh_read_ply(&r, q, &e);
    CHECK("ply index out of range refused", rc == TS_EINPUT && strstr(e.msg, "out of range"), "%s", e.msg);
    data[0] = 'x';
    snprintf(q, sizeof q, "%s/magic.ply", dir);
    fs_write_atomic(q, data, len, &e);
    ts_err_clear(&e);
    rc = mesh_read_ply(&r, q, &e);
    CHECK("ply wrong magic refused", rc == TS_EINPUT && strstr(e.msg, "wrong magic"), "%s", e.msg);
    free(data);

    /* a meshset of two */
    meshset_row rows[2] = {{"a-0", "armchair", "", "synth", "train", "b-0", 0, 0}, {"b-0", "armless_chair", "", "x\ty", "test", "", 0, 0}};
    ts_err_clear(&e);
    rc = meshset_put_mesh(dir, &rows[0], &m, &e) || meshset_put_mesh(dir, &rows[1], &m, &e) || meshset_write_index(dir, rows, 2, &e);
    meshset s;
    rc = rc || meshset_open(&s, dir, &e);
    CHECK("meshset reads back", rc == 0 && meshset_count(&s) == 2 && !strcmp(meshset_domain(&s, 1), "armless_chair") && !strcmp(meshset_split(&s, 0), "train"),
          "%s", e.msg);
    if (!rc) {
        rc = meshset_load(&s, 1, &r, &e);
        CHECK("meshset mesh loads", rc == 0 && r.nf == m.nf, "%s", e.msg);
        mesh_free(&r);
        meshset_close(&s);
    }
    meshset_row bad = {"../evil", "x", "", "", "", "", 0, 0};
    ts_err_clear(&e);
    CHECK("meshset refuses unsafe ids", meshset_put_mesh(dir, &bad, &m, &e) == TS_EINPUT, "%s", e.msg);
    mesh_free(&m);
    fs_rm_rf(dir, &e);
}

/* bvh_inside is the majority of three ray parities and skips the third ray when
 * the first two agree. Small open triangles across chosen rays from the origin
 * make the parities disagree on purpose: every pattern must give the majority,
 * whichever ray is the odd one out. */
static void add_target(mesh *m, const double d[3]) {
    double u[3] = {-d[1], d[0], 0}, nu = sqrt(u[0] * u[0] + u[1] * u[1]);
    for (int k = 0; k < 3; k++) u[k] /= nu;
    double w[3] = {d[1] * u[2] - d[2] * u[1], d[2] * u[0] - d[0] * u[2], d[0] * u[1] - d[1] * u[0]}, r = 0.05, c[3];
    for (int k = 0; k < 3; k++) c[k] = 0.5 * d[k];
    int32_t a = mesh_vertex(m, c[0] + r * u[0], c[1] + r * u[1], c[2] + r * u[2]);
    int32_t b = mesh_vertex(m, c[0] - 0.5 * r * u[0] + 0.87 * r * w[0], c[1] - 0.5 * r * u[1] + 0.87 * r * w[1], c[2] - 0.5 * r * u[2] + 0.87 * r * w[2]);
    int32_t e = mesh_vertex(m, c[0] - 0.5 * r * u[0] - 0.87 * r * w[0], c[1] - 0.5 * r * u[1] - 0.87 * r * w[1], c[2] - 0.5 * r * u[2] - 0.87 * r * w[2]);
    mesh_tri(m, a, b, e);
}

static void test_inside_majority(void) {
    static const int hit[6][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, 1, 1}, {1, 0, 1}, {1, 1, 0}};
    const float o[3] = {0, 0, 0};
    for (int c = 0; c < 6; c++) {
        mesh m;
        mesh_init(&m);
        for (int k = 0; k < 3; k++)
            if (hit[c][k]) add_target(&m, bvh_inside_rays[k]);
        bvh b;
        ts_err e = {0};
        int ok = bvh_build(&b, &m, &e) == 0, crossings_ok = 1;
        for (int k = 0; ok && k < 3; k++) crossings_ok &= (int)bvh_crossings(&b, (const double[3]){0, 0, 0}, bvh_inside_rays[k]) == hit[c][k];
        int want = hit[c][0] + hit[c][1] + hit[c][2] >= 2, got = ok ? bvh_inside(&b, o) : -1;
        CHECK("bvh_inside: each ray crosses exactly its own triangles", ok && crossings_ok, "pattern %d%d%d", hit[c][0], hit[c][1], hit[c][2]);
        CHECK("bvh_inside: the majority of the three parities", got == want, "pattern %d%d%d: got %d, want %d", hit[c][0], hit[c][1], hit[c][2], got, want);
        if (ok) bvh_free(&b);
        mesh_free(&m);
    }
}

int main(void) {
    TEST_BEGIN();
    test_primitives();
    test_io();
    test_inside_majority();
    return TEST_END();
}
