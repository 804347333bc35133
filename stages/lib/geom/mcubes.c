#include "geom/mcubes.h"

#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "geom/meshops.h"

/* Corner c = x + 2y + 4z. Edges 0-3 run along x, 4-7 along y, 8-11 along z. */
static const int EDGE_CORNERS[12][2] = {{0, 1}, {2, 3}, {4, 5}, {6, 7}, {0, 2}, {1, 3}, {4, 6}, {5, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
/* Faces with corners counter-clockwise seen from outside the cube. */
static const int FACE_CORNERS[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};

/* Per case: triangles as vertex codes, -1 terminated. Codes 0-11 are edge
 * vertices; 12+k is the centre of loop k, used where no fan of the loop
 * avoids a diagonal between two vertices of one face (such a diagonal would
 * be shared with the neighbouring cell: a non-manifold edge). */
static signed char TRI[256][40];
static signed char LOOPS[256][4][13]; /* edges of the loops that need a centre, -1 terminated */
static pthread_once_t TABLE_ONCE = PTHREAD_ONCE_INIT;

static int edge_of(int a, int b) {
    for (int e = 0; e < 12; e++)
        if ((EDGE_CORNERS[e][0] == a && EDGE_CORNERS[e][1] == b) || (EDGE_CORNERS[e][0] == b && EDGE_CORNERS[e][1] == a)) return e;
    return -1;
}

static int edges_share_face(int a, int b) {
    for (int f = 0; f < 6; f++) {
        int has_a = 0, has_b = 0;
        for (int k = 0; k < 4; k++) {
            int e = edge_of(FACE_CORNERS[f][k], FACE_CORNERS[f][(k + 1) % 4]);
            has_a |= e == a;
            has_b |= e == b;
        }
        if (has_a && has_b) return 1;
    }
    return 0;
}

static void build_table(void) {
    for (int cs = 0; cs < 256; cs++) {
        int next[12];
        for (int e = 0; e < 12; e++) next[e] = -1;
        for (int f = 0; f < 6; f++) {
            const int *c = FACE_CORNERS[f];
            int cross_e[4], cross_in[4], n = 0; /* cross_in: the walk enters the inside here */
            for (int k = 0; k < 4; k++) {
                int a = c[k], b = c[(k + 1) % 4];
                int ia = (cs >> a) & 1, ib = (cs >> b) & 1;
                if (ia != ib) { cross_e[n] = edge_of(a, b); cross_in[n] = ib; n++; }
            }
            for (int k = 0; k < n; k++) {
                if (!cross_in[k]) continue;
                for (int s = 1; s < n; s++) {
                    int j = (k + s) % n;
                    if (!cross_in[j]) { next[cross_e[k]] = cross_e[j]; break; }
                }
            }
        }
        int seen[12] = {0}, nt = 0, nloops = 0;
        for (int k = 0; k < 4; k++) LOOPS[cs][k][0] = -1;
        for (int e0 = 0; e0 < 12; e0++) {
            if (next[e0] < 0 || seen[e0]) continue;
            int loop[12], L = 0;
            for (int e = e0; !seen[e]; e = next[e]) { seen[e] = 1; loop[L++] = e; }
            int apex = -1;
            for (int a = 0; a < L && apex < 0; a++) {
                int ok = 1;
                for (int j = 2; j + 1 < L && ok; j++) ok = !edges_share_face(loop[a], loop[(a + j) % L]);
                if (ok) apex = a;
            }
            if (apex >= 0) {
                for (int k = 1; k + 1 < L; k++) {
                    TRI[cs][3 * nt] = (signed char)loop[apex];
                    TRI[cs][3 * nt + 1] = (signed char)loop[(apex + k) % L];
                    TRI[cs][3 * nt + 2] = (signed char)loop[(apex + k + 1) % L];
                    nt++;
                }
            } else {
                for (int k = 0; k < L; k++) {
                    TRI[cs][3 * nt] = (signed char)(12 + nloops);
                    TRI[cs][3 * nt + 1] = (signed char)loop[k];
                    TRI[cs][3 * nt + 2] = (signed char)loop[(k + 1) % L];
                    nt++;
                    LOOPS[cs][nloops][k] = (signed char)loop[k];
                }
                LOOPS[cs][nloops][L] = -1;
                nloops++;
            }
        }
        TRI[cs][3 * nt] = -1;
    }
}

int mc_extract(const mc_grid *g, mesh *m, ts_err *err) {
    pthread_once(&TABLE_ONCE, build_table);
    size_t nx = g->nx, ny = g->ny, nz = g->nz;
    if (nx < 2 || ny < 2 || nz < 2) return TS_OK;
    size_t layer = nx * ny;
    /* vertex ids of the edges: x and y edges on the two layers of a slab, z edges within it */
    int32_t *ex[2], *ey[2], *ez;
    ex[0] = malloc(layer * sizeof(int32_t)); ex[1] = malloc(layer * sizeof(int32_t));
    ey[0] = malloc(layer * sizeof(int32_t)); ey[1] = malloc(layer * sizeof(int32_t));
    ez = malloc(layer * sizeof(int32_t));
    unsigned char *in[2] = {malloc(layer), malloc(layer)};
    if (!ex[0] || !ex[1] || !ey[0] || !ey[1] || !ez || !in[0] || !in[1]) {
        free(ex[0]); free(ex[1]); free(ey[0]); free(ey[1]); free(ez); free(in[0]); free(in[1]);
        return ts_fail(err, TS_EINTERNAL, "marching cubes: out of memory");
    }
    const float *V = g->values;
    float iso = (float)g->iso;
    for (size_t i = 0; i < layer; i++) in[0][i] = g->inside_above ? V[i] > iso : V[i] < iso;
    for (size_t i = 0; i < layer; i++) ex[0][i] = ey[0][i] = -1;
    for (size_t z = 0; z + 1 < nz; z++) {
        const float *L0 = V + z * layer, *L1 = L0 + layer;
        for (size_t i = 0; i < layer; i++) {
            in[1][i] = g->inside_above ? L1[i] > iso : L1[i] < iso;
            ex[1][i] = ey[1][i] = ez[i] = -1;
        }
        for (size_t y = 0; y + 1 < ny; y++) {
            for (size_t x = 0; x + 1 < nx; x++) {
                size_t i0 = y * nx + x;
                int cs = in[0][i0] | in[0][i0 + 1] << 1 | in[0][i0 + nx] << 2 | in[0][i0 + nx + 1] << 3 | in[1][i0] << 4 |
                         in[1][i0 + 1] << 5 | in[1][i0 + nx] << 6 | in[1][i0 + nx + 1] << 7;
                if (cs == 0 || cs == 255) continue;
                int32_t vid[16];
                for (const signed char *t = TRI[cs]; *t >= 0; t++) {
                    int e = *t;
                    if (e >= 12) continue;
                    int32_t *slot;
                    int c0 = EDGE_CORNERS[e][0], c1 = EDGE_CORNERS[e][1];
                    size_t cx = x + (c0 & 1), cy = y + ((c0 >> 1) & 1), cz = (size_t)((c0 >> 2) & 1);
                    size_t idx = cy * nx + cx;
                    if (e < 4) slot = &ex[cz][idx];
                    else if (e < 8) slot = &ey[cz][idx];
                    else slot = &ez[idx];
                    if (*slot < 0) {
                        const float *La = cz ? L1 : L0;
                        size_t dx = (size_t)(c1 & 1) - (c0 & 1), dy = (size_t)((c1 >> 1) & 1) - ((c0 >> 1) & 1);
                        float fa = La[idx], fb = (e >= 8) ? L1[idx] : La[idx + dx + dy * nx];
                        double t01 = (iso - fa) / (double)(fb - fa);
                        /* keep vertices off the corners: no zero-area triangles */
                        if (t01 < 1e-3) t01 = 1e-3;
                        if (t01 > 1 - 1e-3) t01 = 1 - 1e-3;
                        double p[3] = {(double)cx, (double)cy, (double)(z + cz)};
                        p[e < 4 ? 0 : e < 8 ? 1 : 2] += t01;
                        *slot = mesh_vertex(m, g->origin[0] + p[0] * g->spacing[0], g->origin[1] + p[1] * g->spacing[1],
                                            g->origin[2] + p[2] * g->spacing[2]);
                    }
                    vid[e] = *slot;
                }
                for (int k = 0; k < 4 && LOOPS[cs][k][0] >= 0; k++) {
                    double c[3] = {0, 0, 0};
                    int L = 0;
                    for (const signed char *e = LOOPS[cs][k]; *e >= 0; e++, L++)
                        for (int d = 0; d < 3; d++) c[d] += m->v[3 * vid[(int)*e] + d];
                    vid[12 + k] = mesh_vertex(m, c[0] / L, c[1] / L, c[2] / L);
                }
                for (const signed char *t = TRI[cs]; *t >= 0; t += 3) mesh_tri(m, vid[(int)t[0]], vid[(int)t[1]], vid[(int)t[2]]);
                if (m->oom) break;
            }
        }
        int32_t *tx = ex[0]; ex[0] = ex[1]; ex[1] = tx;
        int32_t *ty = ey[0]; ey[0] = ey[1]; ey[1] = ty;
        unsigned char *ti = in[0]; in[0] = in[1]; in[1] = ti;
    }
    free(ex[0]); free(ex[1]); free(ey[0]); free(ey[1]); free(ez); free(in[0]); free(in[1]);
    return m->oom ? ts_fail(err, TS_EINTERNAL, "marching cubes: out of memory") : TS_OK;
}

int mc_extract_sparse(const mc_sparse *g, mesh *m, ts_err *err) {
    /* the weld below must not touch vertices that were there before */
    if (m->nv) return ts_fail(err, TS_EINTERNAL, "mc_extract_sparse: the mesh must start empty");
    size_t s = g->brick + 1, per = s * s * s;
    for (size_t b = 0; b < g->nbricks; b++) {
        mc_grid d = {g->values + b * per, s, s, s, {0, 0, 0}, {g->spacing[0], g->spacing[1], g->spacing[2]}, g->iso, g->inside_above};
        for (int k = 0; k < 3; k++) d.origin[k] = g->origin[k] + (double)g->coords[3 * b + k] * (double)g->brick * g->spacing[k];
        int rc = mc_extract(&d, m, err);
        if (rc) return rc;
    }
    /* a vertex on a brick face comes from both bricks, equal up to rounding
     * of the brick origin; distinct vertices are at least 1e-3 of a cell
     * apart (mc_extract keeps them off the corners) */
    double h = g->spacing[0];
    for (int k = 1; k < 3; k++) h = g->spacing[k] < h ? g->spacing[k] : h;
    mesh_weld(m, 1e-5 * h);
    return m->oom ? ts_fail(err, TS_EINTERNAL, "marching cubes: out of memory") : TS_OK;
}
