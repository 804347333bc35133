/* Mesh readers: a unit cube in every format and variant reads back as the
 * same closed, outward cube; every file of the bad corpus is refused with
 * its message (file and line or offset); thousands of random mutations of
 * the good files never crash a reader. Also the OBJ writer round trip. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/rng.h"
#include "core/tsv.h"
#include "geom/meshio.h"
#include "geom/meshops.h"
#include "testhelp.h"

#define DATA "tests/data/meshes"

static void test_good(void) {
    fs_list l;
    ts_err e = {0};
    fs_walk(DATA "/good", &l, &e);
    CHECK("good corpus present", l.n >= 10, "%zu files", l.n);
    for (size_t i = 0; i < l.n; i++) {
        char p[512], name[256];
        snprintf(p, sizeof p, DATA "/good/%s", l.paths[i]);
        mesh m;
        ts_err_clear(&e);
        int rc = mesh_read(&m, p, &e);
        snprintf(name, sizeof name, "read %s", l.paths[i]);
        CHECK(name, rc == 0, "%s", e.msg);
        if (rc) continue;
        mesh_weld(&m, 0);
        mesh_topology t;
        mesh_topology_of(&m, &t);
        snprintf(name, sizeof name, "%s is the closed outward unit cube", l.paths[i]);
        CHECK(name, m.nv == 8 && m.nf == 12 && t.closed && t.oriented && fabs(t.volume - 1) < 1e-6, "nv %zu nf %zu closed %d oriented %d volume %g",
              m.nv, m.nf, t.closed, t.oriented, t.volume);
        mesh_free(&m);
    }
    fs_list_free(&l);
}

static void test_bad(void) {
    tsv_table t;
    ts_err e = {0};
    if (tsv_read(&t, DATA "/bad/EXPECT.tsv", &e)) { CHECK("bad corpus manifest", 0, "%s", e.msg); return; }
    CHECK("bad corpus present", t.nrows >= 20, "%zu", t.nrows);
    for (size_t i = 0; i < t.nrows; i++) {
        char p[512], name[300];
        snprintf(p, sizeof p, DATA "/bad/%s", t.rows[i][0]);
        mesh m;
        ts_err_clear(&e);
        int rc = mesh_read(&m, p, &e);
        snprintf(name, sizeof name, "refuse %s: %s", t.rows[i][0], t.rows[i][1]);
        CHECK(name, rc == TS_EINPUT && strstr(e.msg, t.rows[i][1]) && strstr(e.msg, t.rows[i][0]), "rc %d: %s", rc, e.msg);
        if (!rc) mesh_free(&m);
    }
    tsv_free(&t);
}

/* Random byte flips, truncations and insertions of every good file. */
static void test_mutations(void) {
    fs_list l;
    ts_err e = {0};
    fs_walk(DATA "/good", &l, &e);
    ts_rng r;
    rng_seed(&r, 2024);
    size_t runs = 0, refused = 0, crashed_or_bad = 0;
    for (size_t f = 0; f < l.n; f++) {
        char p[512], *data;
        size_t len;
        snprintf(p, sizeof p, DATA "/good/%s", l.paths[f]);
        if (fs_read_all(p, 1 << 20, &data, &len, &e)) continue;
        mesh_format fmt = mesh_format_of(p);
        char *buf = malloc(len + 64);
        for (int k = 0; k < 400; k++) {
            memcpy(buf, data, len);
            size_t n = len;
            int kind = rng_int(&r, 0, 2);
            if (kind == 0) for (int j = 0; j < 1 + rng_int(&r, 0, 4); j++) buf[rng_int(&r, 0, (int)n - 1)] = (char)rng_int(&r, 0, 255);
            else if (kind == 1) n = (size_t)rng_int(&r, 0, (int)n);
            else { size_t at = (size_t)rng_int(&r, 0, (int)n - 1); memcpy(buf + at, "99999999999 -1 nan ", 19 < n - at ? 19 : n - at); }
            mesh m;
            ts_err me = {0};
            int rc = mesh_read_mem(&m, fmt, "mutant", buf, n, &me);
            runs++;
            if (rc == TS_OK) {
                for (size_t t = 0; t < 3 * m.nf; t++) if (m.f[t] < 0 || (size_t)m.f[t] >= m.nv) crashed_or_bad++;
                for (size_t v = 0; v < 3 * m.nv; v++) if (!isfinite(m.v[v])) crashed_or_bad++;
                mesh_free(&m);
            } else if (rc == TS_EINPUT && me.msg[0]) refused++;
            else crashed_or_bad++;
        }
        free(buf);
        free(data);
    }
    fs_list_free(&l);
    CHECK("mutated files: every result valid or refused with a message", crashed_or_bad == 0 && runs > 3000, "%zu bad of %zu", crashed_or_bad, runs);
    CHECK("mutated files: most damage is noticed", refused > runs / 4, "%zu refused of %zu", refused, runs);
}

static void test_obj_roundtrip(void) {
    mesh m, r;
    mesh_init(&m);
    double a[3] = {0.1234567, -0.7654321, 0.3333333}, b[3] = {0.4, 0.5, 0.6};
    mesh_cylinder(&m, a, b, 0.123456789, 17);
    char dir[] = "/tmp/ts-meshio-XXXXXX";
    if (!mkdtemp(dir)) { CHECK("a temporary folder", 0, "mkdtemp failed for %s", dir); return; }
    char p[256];
    snprintf(p, sizeof p, "%s/c.obj", dir);
    ts_err e = {0};
    int rc = mesh_write_obj(&m, p, &e) || mesh_read(&r, p, &e);
    CHECK("OBJ round trip keeps every float", rc == 0 && r.nv == m.nv && r.nf == m.nf && !memcmp(r.v, m.v, m.nv * 12) && !memcmp(r.f, m.f, m.nf * 12),
          "%s", e.msg);
    if (!rc) mesh_free(&r);
    mesh_free(&m);
    fs_rm_rf(dir, &e);
}

int main(void) {
    TEST_BEGIN();
    test_good();
    test_bad();
    test_mutations();
    test_obj_roundtrip();
    return TEST_END();
}
