#include "geom/mesh.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"

void mesh_init(mesh *m) { memset(m, 0, sizeof *m); }

void mesh_free(mesh *m) {
    free(m->v);
    free(m->f);
    memset(m, 0, sizeof *m);
}

int32_t mesh_vertex(mesh *m, double x, double y, double z) {
    if (m->nv == m->capv) {
        size_t nc = m->capv ? m->capv * 2 : 256;
        float *nv = ts_realloc(m->v, nc * 3 * sizeof *nv, NULL);
        if (!nv || nc > INT32_MAX) { m->oom = 1; return 0; }
        m->v = nv;
        m->capv = nc;
    }
    float *p = m->v + 3 * m->nv;
    p[0] = (float)x; p[1] = (float)y; p[2] = (float)z;
    return (int32_t)m->nv++;
}

void mesh_tri(mesh *m, int32_t a, int32_t b, int32_t c) {
    if (m->nf == m->capf) {
        size_t nc = m->capf ? m->capf * 2 : 256;
        int32_t *nf = ts_realloc(m->f, nc * 3 * sizeof *nf, NULL);
        if (!nf) { m->oom = 1; return; }
        m->f = nf;
        m->capf = nc;
    }
    int32_t *t = m->f + 3 * m->nf++;
    t[0] = a; t[1] = b; t[2] = c;
}

void mesh_quad(mesh *m, int32_t a, int32_t b, int32_t c, int32_t d) {
    mesh_tri(m, a, b, c);
    mesh_tri(m, a, c, d);
}

void mesh_box_frame(mesh *m, const frame3 *fr) {
    int32_t id[8];
    for (int i = 0; i < 8; i++) {
        double sx = (i & 1) ? 1 : -1, sy = (i & 2) ? 1 : -1, sz = (i & 4) ? 1 : -1;
        double p[3];
        for (int k = 0; k < 3; k++) p[k] = fr->c[k] + sx * fr->ax[k] + sy * fr->ay[k] + sz * fr->az[k];
        id[i] = mesh_vertex(m, p[0], p[1], p[2]);
    }
    /* Orientation depends on the frame's handedness; flip if left-handed. */
    double cr[3] = {fr->ax[1] * fr->ay[2] - fr->ax[2] * fr->ay[1], fr->ax[2] * fr->ay[0] - fr->ax[0] * fr->ay[2],
                    fr->ax[0] * fr->ay[1] - fr->ax[1] * fr->ay[0]};
    int flip = cr[0] * fr->az[0] + cr[1] * fr->az[1] + cr[2] * fr->az[2] < 0;
    static const int q[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};
    for (int i = 0; i < 6; i++) {
        if (flip) mesh_quad(m, id[q[i][0]], id[q[i][3]], id[q[i][2]], id[q[i][1]]);
        else mesh_quad(m, id[q[i][0]], id[q[i][1]], id[q[i][2]], id[q[i][3]]);
    }
}

void mesh_box(mesh *m, double cx, double cy, double cz, double hx, double hy, double hz) {
    frame3 fr = {{cx, cy, cz}, {hx, 0, 0}, {0, hy, 0}, {0, 0, hz}};
    mesh_box_frame(m, &fr);
}

static void normalize3(double v[3]) {
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (n > 0) { v[0] /= n; v[1] /= n; v[2] /= n; }
}

static void cross3(const double a[3], const double b[3], double o[3]) {
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

/* Two unit vectors perpendicular to axis d (unit): `u` horizontal when possible. */
static void perp_basis(const double d[3], double u[3], double w[3]) {
    double up[3] = {0, 1, 0};
    if (fabs(d[1]) > 0.9) { up[0] = 1; up[1] = 0; }
    cross3(up, d, u);
    normalize3(u);
    cross3(d, u, w);
    normalize3(w);
}

void mesh_beam(mesh *m, const double p0[3], const double p1[3], double w, double h) {
    double d[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
    double len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (len <= 0) return;
    double dn[3] = {d[0] / len, d[1] / len, d[2] / len}, u[3], v[3];
    perp_basis(dn, u, v);
    frame3 fr;
    for (int k = 0; k < 3; k++) {
        fr.c[k] = 0.5 * (p0[k] + p1[k]);
        fr.ax[k] = 0.5 * len * dn[k];
        fr.ay[k] = 0.5 * w * u[k];
        fr.az[k] = 0.5 * h * v[k];
    }
    mesh_box_frame(m, &fr);
}

void mesh_cylinder(mesh *m, const double p0[3], const double p1[3], double r, int seg) {
    double d[3] = {p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]};
    double len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (len <= 0 || seg < 3) return;
    double dn[3] = {d[0] / len, d[1] / len, d[2] / len}, u[3], w[3];
    perp_basis(dn, u, w);
    int32_t base = (int32_t)m->nv;
    for (int i = 0; i < seg; i++) {
        double a = 2 * M_PI * i / seg, ca = cos(a) * r, sa = sin(a) * r;
        for (int e = 0; e < 2; e++) {
            const double *p = e ? p1 : p0;
            mesh_vertex(m, p[0] + ca * u[0] + sa * w[0], p[1] + ca * u[1] + sa * w[1], p[2] + ca * u[2] + sa * w[2]);
        }
    }
    int32_t c0 = mesh_vertex(m, p0[0], p0[1], p0[2]), c1 = mesh_vertex(m, p1[0], p1[1], p1[2]);
    /* u × w = d, so increasing angle runs counter-clockwise seen from p1. */
    for (int i = 0; i < seg; i++) {
        int j = (i + 1) % seg;
        int32_t a0 = base + 2 * i, a1 = a0 + 1, b0 = base + 2 * j, b1 = b0 + 1;
        mesh_quad(m, a0, b0, b1, a1);
        mesh_tri(m, c1, a1, b1);
        mesh_tri(m, c0, b0, a0);
    }
}

void mesh_rounded_slab(mesh *m, double cx, double cz, double hx, double hz, double rc, double y0, double y1, int seg) {
    if (rc > hx) rc = hx;
    if (rc > hz) rc = hz;
    /* Outline: the four corners in turn, each a quarter arc; the direction
     * (sin a, cos a) in (x, z) sweeps a full turn once. */
    int per = seg < 1 ? 1 : seg, n = 4 * (per + 1);
    double (*pt)[2] = malloc((size_t)n * sizeof *pt);
    if (!pt) { m->oom = 1; return; }
    static const double corner[4][2] = {{1, 1}, {1, -1}, {-1, -1}, {-1, 1}};
    int k = 0;
    for (int c = 0; c < 4; c++) {
        double ox = cx + corner[c][0] * (hx - rc), oz = cz + corner[c][1] * (hz - rc);
        double a0 = c * M_PI / 2;
        for (int i = 0; i <= per; i++) {
            double a = a0 + (M_PI / 2) * i / per;
            pt[k][0] = ox + rc * sin(a);
            pt[k][1] = oz + rc * cos(a);
            k++;
        }
    }
    int32_t base = (int32_t)m->nv;
    for (int i = 0; i < n; i++) {
        mesh_vertex(m, pt[i][0], y0, pt[i][1]);
        mesh_vertex(m, pt[i][0], y1, pt[i][1]);
    }
    int32_t top = mesh_vertex(m, cx, y1, cz), bot = mesh_vertex(m, cx, y0, cz);
    /* Decide winding from the outline's signed area in (x, z). */
    double area = 0;
    for (int i = 0; i < n; i++) {
        int j = (i + 1) % n;
        area += pt[i][0] * pt[j][1] - pt[j][0] * pt[i][1];
    }
    int ccw_xz = area > 0;
    for (int i = 0; i < n; i++) {
        int j = (i + 1) % n;
        int32_t a0 = base + 2 * i, a1 = a0 + 1, b0 = base + 2 * j, b1 = b0 + 1;
        if (ccw_xz) {
            mesh_quad(m, a0, a1, b1, b0);
            mesh_tri(m, top, b1, a1);
            mesh_tri(m, bot, a0, b0);
        } else {
            mesh_quad(m, a0, b0, b1, a1);
            mesh_tri(m, top, a1, b1);
            mesh_tri(m, bot, b0, a0);
        }
    }
    free(pt);
}

void mesh_bbox(const mesh *m, float lo[3], float hi[3]) {
    for (int k = 0; k < 3; k++) { lo[k] = INFINITY; hi[k] = -INFINITY; }
    for (size_t i = 0; i < m->nv; i++)
        for (int k = 0; k < 3; k++) {
            float x = m->v[3 * i + k];
            if (x < lo[k]) lo[k] = x;
            if (x > hi[k]) hi[k] = x;
        }
}

double mesh_normalize(mesh *m, double size) {
    float lo[3], hi[3];
    mesh_bbox(m, lo, hi);
    double c[3], ext = 0;
    for (int k = 0; k < 3; k++) {
        c[k] = 0.5 * ((double)lo[k] + hi[k]);
        double e = (double)hi[k] - lo[k];
        if (e > ext) ext = e;
    }
    double s = ext > 0 ? size / ext : 1;
    for (size_t i = 0; i < m->nv; i++)
        for (int k = 0; k < 3; k++) m->v[3 * i + k] = (float)(((double)m->v[3 * i + k] - c[k]) * s);
    return s;
}

double mesh_signed_volume(const mesh *m) {
    double vol = 0;
    for (size_t t = 0; t < m->nf; t++) {
        const float *a = m->v + 3 * m->f[3 * t], *b = m->v + 3 * m->f[3 * t + 1], *c = m->v + 3 * m->f[3 * t + 2];
        vol += (double)a[0] * ((double)b[1] * c[2] - (double)b[2] * c[1]) - (double)a[1] * ((double)b[0] * c[2] - (double)b[2] * c[0]) +
               (double)a[2] * ((double)b[0] * c[1] - (double)b[1] * c[0]);
    }
    return vol / 6.0;
}

double mesh_area(const mesh *m) {
    double area = 0;
    for (size_t t = 0; t < m->nf; t++) {
        const float *a = m->v + 3 * m->f[3 * t], *b = m->v + 3 * m->f[3 * t + 1], *c = m->v + 3 * m->f[3 * t + 2];
        double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]}, x[3];
        cross3(u, w, x);
        area += 0.5 * sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    }
    return area;
}

int mesh_write_ply(const mesh *m, const char *path, ts_err *err) {
    fs_atomic a;
    int rc = fs_atomic_open(&a, path, err);
    if (rc) return rc;
    fprintf(a.f, "ply\nformat binary_little_endian 1.0\ncomment trishift canonical frame: centred, longest side 1, +Y up, front +Z\n"
                 "element vertex %zu\nproperty float x\nproperty float y\nproperty float z\n"
                 "element face %zu\nproperty list uchar int vertex_indices\nend_header\n", m->nv, m->nf);
    /* x86-64 and aarch64 are little-endian, as the format line promises. */
    int ok = fwrite(m->v, sizeof(float) * 3, m->nv, a.f) == m->nv;
    for (size_t t = 0; ok && t < m->nf; t++) {
        unsigned char three = 3;
        ok = fwrite(&three, 1, 1, a.f) == 1 && fwrite(m->f + 3 * t, sizeof(int32_t), 3, a.f) == 3;
    }
    if (!ok) {
        fs_atomic_abort(&a);
        return ts_fail(err, TS_EINTERNAL, "%s: write failed: %s", path, strerror(errno));
    }
    return fs_atomic_commit(&a, err);
}
