/* testshapes.h — meshes the tests build from first principles. */
#ifndef TS_TESTSHAPES_H
#define TS_TESTSHAPES_H

#include <math.h>

#include "geom/mesh.h"

/* A UV sphere of radius r: nu segments around, nv rings from pole to pole;
 * closed and outward. */
static inline void uv_sphere(mesh *m, double r, int nu, int nv) {
    mesh_init(m);
    int32_t top = mesh_vertex(m, 0, r, 0), bot = mesh_vertex(m, 0, -r, 0);
    for (int i = 1; i < nv; i++)
        for (int j = 0; j < nu; j++) {
            double th = M_PI * i / nv, ph = 2 * M_PI * j / nu;
            mesh_vertex(m, r * sin(th) * cos(ph), r * cos(th), r * sin(th) * sin(ph));
        }
#define RING(i, j) (2 + ((i) - 1) * nu + ((j) % nu))
    for (int j = 0; j < nu; j++) {
        mesh_tri(m, top, RING(1, j + 1), RING(1, j));
        mesh_tri(m, bot, RING(nv - 1, j), RING(nv - 1, j + 1));
        for (int i = 1; i + 1 < nv; i++) mesh_quad(m, RING(i, j), RING(i, j + 1), RING(i + 1, j + 1), RING(i + 1, j));
    }
#undef RING
}

#endif
