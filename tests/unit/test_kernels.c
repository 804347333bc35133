/* Geometry kernels against known shapes: marching cubes on a sphere (volume,
 * area, closed manifold of genus 0) and a torus (genus 1) and a random field
 * (still closed); Chamfer of a lattice cube to a shifted copy; k-d tree and
 * pruned MMD against brute force; surface sampling proportional to area;
 * welding and topology of boxes. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/rng.h"
#include "geom/chamfer.h"
#include "geom/kdtree.h"
#include "geom/mcubes.h"
#include "geom/mesh.h"
#include "geom/meshops.h"
#include "geom/surface.h"
#include "testhelp.h"

static float *field(size_t n, double lo, double hi, double (*f)(double, double, double)) {
    float *v = malloc(n * n * n * sizeof *v);
    double h = (hi - lo) / (double)(n - 1);
    for (size_t z = 0; z < n; z++)
        for (size_t y = 0; y < n; y++)
            for (size_t x = 0; x < n; x++) v[(z * n + y) * n + x] = (float)f(lo + h * x, lo + h * y, lo + h * z);
    return v;
}

static double sphere_sdf(double x, double y, double z) { return sqrt(x * x + y * y + z * z) - 0.4; }
static double sphere_occ(double x, double y, double z) { return 1.0 / (1.0 + exp(sphere_sdf(x, y, z) / 0.01)); }
static double torus_sdf(double x, double y, double z) {
    double q = sqrt(x * x + z * z) - 0.3;
    return sqrt(q * q + y * y) - 0.1;
}

static void mc(const float *v, size_t n, double lo, double hi, double iso, int above, mesh *m) {
    double h = (hi - lo) / (double)(n - 1);
    mc_grid g = {v, n, n, n, {lo, lo, lo}, {h, h, h}, iso, above};
    ts_err e = {0};
    mesh_init(m);
    mc_extract(&g, m, &e);
}

/* The dense field cut into bricks, keeping those the surface crosses. */
static void test_mcubes_sparse(void) {
    size_t n = 129, B = 8, nb = (n - 1) / B, s = B + 1;
    float *v = field(n, -0.55, 0.55, sphere_sdf);
    int32_t *coords = malloc(nb * nb * nb * 3 * sizeof *coords);
    float *vals = malloc(nb * nb * nb * s * s * s * sizeof *vals);
    size_t active = 0;
    for (size_t k = 0; k < nb; k++)
        for (size_t j = 0; j < nb; j++)
            for (size_t i = 0; i < nb; i++) {
                float *dst = vals + active * s * s * s;
                int neg = 0, pos = 0;
                for (size_t z = 0; z < s; z++)
                    for (size_t y = 0; y < s; y++)
                        for (size_t x = 0; x < s; x++) {
                            float f = v[((k * B + z) * n + j * B + y) * n + i * B + x];
                            dst[(z * s + y) * s + x] = f;
                            neg |= f < 0, pos |= f >= 0;
                        }
                if (!(neg && pos)) continue;
                coords[3 * active] = (int32_t)i, coords[3 * active + 1] = (int32_t)j, coords[3 * active + 2] = (int32_t)k;
                active++;
            }
    double h = 1.1 / (double)(n - 1);
    mc_sparse g = {B, active, coords, vals, {-0.55, -0.55, -0.55}, {h, h, h}, 0.0, 0};
    mesh sm, dm;
    mesh_init(&sm);
    ts_err e = {0};
    int rc = mc_extract_sparse(&g, &sm, &e);
    mc(v, n, -0.55, 0.55, 0.0, 0, &dm);
    mesh_topology ts, td;
    mesh_topology_of(&sm, &ts);
    mesh_topology_of(&dm, &td);
    CHECK("sparse mc: a fraction of the bricks", rc == 0 && active > 0 && active < nb * nb * nb / 3, "rc %d, %zu of %zu bricks", rc, active,
          nb * nb * nb);
    CHECK("sparse mc equals dense: same vertices and faces", sm.nv == dm.nv && sm.nf == dm.nf, "sparse %zu/%zu dense %zu/%zu", sm.nv, sm.nf,
          dm.nv, dm.nf);
    CHECK_NEAR("sparse mc equals dense: volume", ts.volume, td.volume, 1e-6 * td.volume);
    CHECK("sparse mc: closed, manifold, oriented, genus 0 across brick faces", ts.closed && ts.manifold && ts.oriented && ts.genus == 0,
          "boundary %zu nonmanifold %zu genus %ld", ts.boundary_edges, ts.nonmanifold_edges, ts.genus);
    mesh_free(&sm);
    mesh_free(&dm);
    free(v), free(coords), free(vals);
}

static void test_mcubes(void) {
    const double r = 0.4, V = 4.0 / 3.0 * M_PI * r * r * r, A = 4 * M_PI * r * r;
    size_t n = 128;
    float *v = field(n, -0.55, 0.55, sphere_sdf);
    mesh m;
    mc(v, n, -0.55, 0.55, 0.0, 0, &m);
    mesh_topology t;
    mesh_topology_of(&m, &t);
    CHECK_NEAR("mc sphere 128^3: volume within 1%", t.volume, V, 0.01 * V);
    CHECK_NEAR("mc sphere 128^3: area within 1%", t.area, A, 0.01 * A);
    CHECK("mc sphere: closed, manifold, oriented", t.closed && t.manifold && t.oriented, "boundary %zu nonmanifold %zu misoriented %zu",
          t.boundary_edges, t.nonmanifold_edges, t.misoriented_edges);
    CHECK("mc sphere: one component of genus 0", t.components == 1 && t.genus == 0 && t.euler == 2, "components %zu genus %ld euler %ld",
          t.components, t.genus, t.euler);
    CHECK("mc sphere: triangles face outward", t.volume > 0, "volume %g", t.volume);
    /* shared vertices: V - E + F = 2 only holds if vertices are shared; also no duplicates */
    size_t nv = m.nv;
    CHECK("mc vertices are shared (welding finds none)", mesh_weld(&m, 0) == 0 && m.nv == nv, "welded %zu", nv - m.nv);
    float lo[3], hi[3];
    mesh_bbox(&m, lo, hi);
    CHECK_NEAR("mc sphere: extent", hi[0] - lo[0], 2 * r, 2e-3);
    mesh_free(&m);
    free(v);

    v = field(n, -0.55, 0.55, sphere_occ);
    mc(v, n, -0.55, 0.55, 0.5, 1, &m);
    mesh_topology_of(&m, &t);
    CHECK_NEAR("mc occupancy field (inside above 0.5): volume", t.volume, V, 0.01 * V);
    CHECK("mc occupancy field: closed manifold", t.closed && t.manifold && t.oriented && t.genus == 0, "genus %ld", t.genus);
    mesh_free(&m);
    free(v);

    v = field(96, -0.55, 0.55, torus_sdf);
    mc(v, 96, -0.55, 0.55, 0.0, 0, &m);
    mesh_topology_of(&m, &t);
    double tv = 2 * M_PI * M_PI * 0.3 * 0.1 * 0.1;
    CHECK("mc torus: closed manifold of genus 1", t.closed && t.manifold && t.oriented && t.components == 1 && t.genus == 1, "genus %ld components %zu",
          t.genus, t.components);
    CHECK_NEAR("mc torus: volume within 1%", t.volume, tv, 0.01 * tv);
    mesh_free(&m);
    free(v);

    /* a random field, outside on the border: every ambiguous case occurs,
     * and the surface must still be closed and manifold */
    size_t rn = 40;
    float *rv = malloc(rn * rn * rn * sizeof *rv);
    ts_rng rg;
    rng_seed(&rg, 5);
    for (size_t z = 0; z < rn; z++)
        for (size_t y = 0; y < rn; y++)
            for (size_t x = 0; x < rn; x++) {
                int border = !x || !y || !z || x == rn - 1 || y == rn - 1 || z == rn - 1;
                rv[(z * rn + y) * rn + x] = border ? 1.0f : (float)(rng_uniform(&rg) - 0.5);
            }
    mc(rv, rn, 0, 1, 0.0, 0, &m);
    mesh_topology_of(&m, &t);
    CHECK("mc random field: closed, manifold, oriented", m.nf > 1000 && t.closed && t.manifold && t.oriented,
          "faces %zu boundary %zu nonmanifold %zu misoriented %zu", m.nf, t.boundary_edges, t.nonmanifold_edges, t.misoriented_edges);
    CHECK("mc random field: positive volume", t.volume > 0, "%g", t.volume);
    mesh_free(&m);
    free(rv);
}

static void test_chamfer(void) {
    /* lattice points on the unit cube's surface, spacing 0.1; shifted by s < 0.05
     * every point's nearest neighbour is its own twin */
    float *a = malloc(11 * 11 * 11 * 3 * sizeof *a), *b;
    size_t n = 0;
    for (int i = 0; i <= 10; i++)
        for (int j = 0; j <= 10; j++)
            for (int k = 0; k <= 10; k++) {
                if (i && j && k && i < 10 && j < 10 && k < 10) continue;
                a[3 * n] = -0.5f + 0.1f * i; a[3 * n + 1] = -0.5f + 0.1f * j; a[3 * n + 2] = -0.5f + 0.1f * k;
                n++;
            }
    b = malloc(n * 3 * sizeof *b);
    float s = 0.02f;
    for (size_t i = 0; i < n; i++) { b[3 * i] = a[3 * i] + s; b[3 * i + 1] = a[3 * i + 1]; b[3 * i + 2] = a[3 * i + 2]; }
    ts_err e = {0};
    CHECK_NEAR("chamfer of a cube to itself", chamfer(a, n, a, n, &e), 0.0, 1e-12);
    CHECK_NEAR("one-sided chamfer to a shifted cube = s^2", chamfer_one_sided(a, n, b, n, &e), (double)s * s, 1e-9);
    CHECK_NEAR("symmetric chamfer to a shifted cube = 2 s^2", chamfer(a, n, b, n, &e), 2.0 * s * s, 1e-9);
    free(a);
    free(b);

    /* tree and brute force agree, indices too */
    ts_rng r;
    rng_seed(&r, 3);
    size_t na = 3000, nb = 5000;
    a = malloc(na * 3 * sizeof *a);
    b = malloc(nb * 3 * sizeof *b);
    for (size_t i = 0; i < 3 * na; i++) a[i] = (float)rng_normal(&r);
    for (size_t i = 0; i < 3 * nb; i++) b[i] = (float)rng_uniform(&r);
    kdtree t;
    kd_build(&t, b, nb, &e);
    int same = 1;
    for (size_t i = 0; i < na && same; i++) {
        int32_t idx;
        float d = kd_nearest(&t, a + 3 * i, &idx), best = 1e30f;
        int32_t bi = -1;
        for (size_t j = 0; j < nb; j++) {
            float dx = a[3 * i] - b[3 * j], dy = a[3 * i + 1] - b[3 * j + 1], dz = a[3 * i + 2] - b[3 * j + 2];
            float dd = dx * dx + dy * dy + dz * dz;
            if (dd < best) { best = dd; bi = (int32_t)j; }
        }
        same = d == best && (idx == bi || d == 0);
        if (!same) printf("  query %zu: tree %g (%d), brute %g (%d)\n", i, d, idx, best, bi);
    }
    CHECK("k-d tree nearest equals brute force", same, "see above");
    double ct = chamfer_one_sided_tree(a, na, &t), cb = chamfer_one_sided_brute(a, na, b, nb);
    CHECK_NEAR("chamfer: tree equals brute", ct, cb, 1e-9 * cb);
    /* the vector loop's tails: query counts off the row block, clouds off the lane width */
    int tails_ok = 1;
    size_t sizes[][2] = {{1, 1}, {5, 17}, {3, 33}, {7, 2}};
    for (int k = 0; k < 4; k++) {
        size_t qa = sizes[k][0], qb = sizes[k][1];
        double naive = 0;
        for (size_t i = 0; i < qa; i++) {
            float best = 1e30f;
            for (size_t j = 0; j < qb; j++) {
                float dx = a[3 * i] - b[3 * j], dy = a[3 * i + 1] - b[3 * j + 1], dz = a[3 * i + 2] - b[3 * j + 2];
                float dd = dx * dx + dy * dy + dz * dz;
                if (dd < best) best = dd;
            }
            naive += best;
        }
        naive /= (double)qa;
        double got = chamfer_one_sided_brute(a, qa, b, qb);
        if (fabs(got - naive) > 1e-6 * naive) { tails_ok = 0; printf("  %zu x %zu: %g vs %g\n", qa, qb, got, naive); }
    }
    CHECK("brute chamfer at sizes off the vector width", tails_ok, "see above");
    kd_free(&t);
    free(a);
    free(b);

    /* MMD with pruning equals the exhaustive minimum */
    size_t nq = 6, nr = 25, np = 256;
    float **Q = malloc(nq * sizeof *Q), **R = malloc(nr * sizeof *R);
    for (size_t i = 0; i < nq; i++) {
        Q[i] = malloc(np * 3 * sizeof(float));
        for (size_t k = 0; k < 3 * np; k++) Q[i][k] = (float)(0.1 * rng_normal(&r) + 0.05 * (double)i);
    }
    for (size_t j = 0; j < nr; j++) {
        R[j] = malloc(np * 3 * sizeof(float));
        for (size_t k = 0; k < 3 * np; k++) R[j][k] = (float)(0.1 * rng_normal(&r) + 0.02 * (double)j);
    }
    double mmd = 0, want = 0;
    size_t match[6];
    mmd_chamfer((const float *const *)Q, nq, (const float *const *)R, nr, np, &mmd, match, &e);
    int match_ok = 1;
    for (size_t i = 0; i < nq; i++) {
        double best = 1e30;
        size_t bj = 0;
        for (size_t j = 0; j < nr; j++) {
            double d = chamfer_one_sided_brute(Q[i], np, R[j], np) + chamfer_one_sided_brute(R[j], np, Q[i], np);
            if (d < best) { best = d; bj = j; }
        }
        want += best / nq;
        match_ok &= match[i] == bj;
    }
    CHECK_NEAR("pruned MMD equals exhaustive", mmd, want, 1e-9 * want);
    CHECK("pruned MMD finds the same matches", match_ok, "a match differs");
    for (size_t i = 0; i < nq; i++) free(Q[i]);
    for (size_t j = 0; j < nr; j++) free(R[j]);
    free(Q);
    free(R);
}

static void test_sampling_and_topology(void) {
    mesh m;
    mesh_init(&m);
    mesh_box(&m, 0, 0, 0, 0.5, 0.25, 0.125); /* faces of area 0.125 (x), 0.25 (y), 0.5 (z) per pair */
    size_t n = 200000;
    float *p = malloc(n * 3 * sizeof *p);
    ts_rng r;
    rng_seed(&r, 11);
    ts_err e = {0};
    surface_sample(&m, n, &r, p, NULL, &e);
    size_t onx = 0, ony = 0, onz = 0;
    for (size_t i = 0; i < n; i++) {
        onx += fabsf(fabsf(p[3 * i]) - 0.5f) < 1e-6f;
        ony += fabsf(fabsf(p[3 * i + 1]) - 0.25f) < 1e-6f;
        onz += fabsf(fabsf(p[3 * i + 2]) - 0.125f) < 1e-6f;
    }
    double total = 2 * (0.5 * 0.25 + 0.5 * 0.125 + 0.25 * 0.125) * 4;
    CHECK_NEAR("samples on the x faces in proportion to area", (double)onx / n, 2 * 0.25 * 0.125 * 4 / total, 0.005);
    CHECK_NEAR("samples on the y faces in proportion to area", (double)ony / n, 2 * 0.5 * 0.125 * 4 / total, 0.005);
    CHECK_NEAR("samples on the z faces in proportion to area", (double)onz / n, 2 * 0.5 * 0.25 * 4 / total, 0.005);
    float *p2 = malloc(n * 3 * sizeof *p2);
    rng_seed(&r, 11);
    surface_sample(&m, n, &r, p2, NULL, &e);
    CHECK("surface sampling is deterministic", !memcmp(p, p2, n * 3 * sizeof *p), "differs");
    free(p);
    free(p2);

    mesh_topology t;
    mesh_topology_of(&m, &t);
    CHECK("box topology: V 8, E 18, F 12, euler 2, genus 0", t.vertices == 8 && t.edges == 18 && t.faces == 12 && t.euler == 2 && t.genus == 0,
          "V %zu E %zu F %zu chi %ld g %ld", t.vertices, t.edges, t.faces, t.euler, t.genus);
    /* open it: drop the last two triangles (one face) */
    m.nf -= 2;
    mesh_topology_of(&m, &t);
    CHECK("open box: 4 boundary edges, not closed", t.boundary_edges == 4 && !t.closed && t.genus == -1, "boundary %zu", t.boundary_edges);
    m.nf += 2;
    int32_t x = m.f[1]; m.f[1] = m.f[2]; m.f[2] = x; /* flip one triangle */
    mesh_topology_of(&m, &t);
    CHECK("a flipped triangle shows as 3 misoriented edges", t.misoriented_edges == 3 && !t.oriented, "%zu", t.misoriented_edges);
    x = m.f[1]; m.f[1] = m.f[2]; m.f[2] = x;
    /* duplicate a face: non-manifold edges, and drop_degenerate removes it */
    mesh_tri(&m, m.f[0], m.f[1], m.f[2]);
    mesh_topology_of(&m, &t);
    CHECK("a duplicated face makes non-manifold edges", t.nonmanifold_edges == 3, "%zu", t.nonmanifold_edges);
    CHECK("drop_degenerate removes the duplicate", mesh_drop_degenerate(&m) == 1 && m.nf == 12, "nf %zu", m.nf);
    mesh_free(&m);

    /* a closed box held together by a flat triangle: edge (a,b) of the first
     * face split at its midpoint m on one side; (a,b,m) has zero area and
     * three distinct vertices, and closes the surface */
    mesh_init(&m);
    mesh_box(&m, 0, 0, 0, 1, 1, 1);
    {
        int32_t a = m.f[0], b = m.f[1], c = m.f[2], mid;
        const float *pa = m.v + 3 * a, *pb = m.v + 3 * b;
        mid = mesh_vertex(&m, 0.5 * (pa[0] + pb[0]), 0.5 * (pa[1] + pb[1]), 0.5 * (pa[2] + pb[2]));
        m.f[0] = a, m.f[1] = mid, m.f[2] = c; /* (a,b,c) -> (a,m,c) + (m,b,c) + the flat (a,b,m) */
        mesh_tri(&m, mid, b, c);
        mesh_tri(&m, a, b, mid);
        mesh_tri(&m, a, a, c); /* and one collapsed face */
    }
    mesh_topology_of(&m, &t);
    size_t collapsed = mesh_drop_collapsed(&m);
    mesh_topology_of(&m, &t);
    CHECK("drop_collapsed: drops the collapsed face, keeps the flat one; the box stays closed and manifold", collapsed == 1 && m.nf == 14 && t.closed && t.manifold && t.oriented,
          "dropped %zu, nf %zu, boundary %zu", collapsed, m.nf, t.boundary_edges);
    mesh_drop_degenerate(&m);
    mesh_topology_of(&m, &t);
    CHECK("... where drop_degenerate drops the flat face too and opens it (3 boundary edges)", m.nf == 13 && !t.closed && t.boundary_edges == 3, "nf %zu, boundary %zu",
          m.nf, t.boundary_edges);
    mesh_free(&m);

    /* a box as six separate quads (24 vertices) welds back to 8 */
    mesh q;
    mesh_init(&q);
    mesh_box(&m, 0, 0, 0, 1, 1, 1);
    for (size_t f = 0; f < m.nf; f++) {
        int32_t id[3];
        for (int k = 0; k < 3; k++) { const float *v = m.v + 3 * m.f[3 * f + k]; id[k] = mesh_vertex(&q, v[0], v[1], v[2]); }
        mesh_tri(&q, id[0], id[1], id[2]);
    }
    CHECK("welding 36 corner copies gives 8 vertices", mesh_weld(&q, 0) == 28 && q.nv == 8, "nv %zu", q.nv);
    mesh_topology_of(&q, &t);
    CHECK("welded box is closed and oriented", t.closed && t.oriented && t.genus == 0, "-");
    for (size_t i = 0; i < q.nv; i++) q.v[3 * i] += (float)(1e-7 * (double)(i % 3));
    mesh_box(&q, 3, 0, 0, 1, 1, 1);
    CHECK("two boxes are two components", mesh_components(&q, NULL) == 2, "%zu", mesh_components(&q, NULL));
    mesh_free(&q);
    mesh_free(&m);
}

int main(void) {
    TEST_BEGIN();
    test_mcubes();
    test_mcubes_sparse();
    test_chamfer();
    test_sampling_and_topology();
    return TEST_END();
}
