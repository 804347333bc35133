/* render.h — meshes to pictures through real OpenGL off screen: EGL with
 * no display (Mesa's surfaceless platform: llvmpipe on a machine without a
 * GPU, the GPU's driver where there is one), an OpenGL 3.3 core context,
 * a 4x multisampled framebuffer. One fixed camera looks at the canonical
 * frame from a three-quarter view (the paper's Fig. 7 style): soft Lambert
 * shading from a key and a fill light plus a sky/ground ambient term,
 * smooth normals within a crease angle, white background. */
#ifndef TS_RENDER_H
#define TS_RENDER_H

#include <stddef.h>

#include "core/err.h"
#include "geom/mesh.h"

typedef struct {
    double azimuth_deg;    /* about +Y, from the front (+Z) towards +X */
    double elevation_deg;  /* above the horizon */
    double fov_deg;        /* vertical field of view */
    double distance;       /* camera to the frame's centre */
    float color[3];        /* the surface's base colour */
} render_view;

/* The default view: azimuth 35, elevation 22, fov 30, distance so that the
 * bounding sphere of [-0.5, 0.5]^3 fills the frame, a light grey. */
render_view render_default_view(void);

/* The camera matrices the renderer uses (column-major, as OpenGL): clip = proj * view * p. */
void render_matrices(const render_view *v, int width, int height, float view[16], float proj[16]);

typedef struct renderer renderer;

/* An off-screen context of width x height pixels; the message says why when
 * there is no EGL/OpenGL to be had (no Mesa drivers installed). */
int renderer_open(renderer **r, int width, int height, ts_err *err);
void renderer_close(renderer *r);
/* rgba[height][width][4], top row first; the background is white (255). */
int renderer_draw(renderer *r, const mesh *m, const render_view *v, unsigned char *rgba, ts_err *err);
/* The GL_RENDERER string (llvmpipe, or the GPU's). */
const char *renderer_name(const renderer *r);

/* rgba[height][width][4] to a PNG file, atomically (cairo). */
int render_write_png(const char *path, const unsigned char *rgba, int width, int height, ts_err *err);

#endif
