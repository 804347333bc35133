#define GL_GLEXT_PROTOTYPES
#include "io/render.h"
#include "io/png.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <GL/gl.h>
#include <GL/glext.h>
#include <cairo.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"

struct renderer {
    EGLDisplay dpy;
    EGLContext ctx;
    int w, h;
    GLuint fbo_ms, rb_color_ms, rb_depth_ms, fbo, rb_color, prog, vao, vbo;
    char name[128];
};

render_view render_default_view(void) {
    render_view v = {.azimuth_deg = 35, .elevation_deg = 22, .fov_deg = 30, .color = {0.72f, 0.74f, 0.78f}};
    v.distance = 0.8660254 / sin(0.5 * v.fov_deg * M_PI / 180) * 1.02;
    return v;
}

void render_matrices(const render_view *v, int width, int height, float view[16], float proj[16]) {
    double az = v->azimuth_deg * M_PI / 180, el = v->elevation_deg * M_PI / 180;
    double eye[3] = {v->distance * sin(az) * cos(el), v->distance * sin(el), v->distance * cos(az) * cos(el)};
    double f[3] = {-eye[0], -eye[1], -eye[2]}, up[3] = {0, 1, 0}, s[3], u[3];
    double fl = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    for (int k = 0; k < 3; k++) f[k] /= fl;
    s[0] = f[1] * up[2] - f[2] * up[1], s[1] = f[2] * up[0] - f[0] * up[2], s[2] = f[0] * up[1] - f[1] * up[0];
    double sl = sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
    for (int k = 0; k < 3; k++) s[k] /= sl;
    u[0] = s[1] * f[2] - s[2] * f[1], u[1] = s[2] * f[0] - s[0] * f[2], u[2] = s[0] * f[1] - s[1] * f[0];
    memset(view, 0, 16 * sizeof *view);
    for (int k = 0; k < 3; k++) {
        view[4 * k + 0] = (float)s[k];
        view[4 * k + 1] = (float)u[k];
        view[4 * k + 2] = (float)-f[k];
    }
    view[12] = (float)-(s[0] * eye[0] + s[1] * eye[1] + s[2] * eye[2]);
    view[13] = (float)-(u[0] * eye[0] + u[1] * eye[1] + u[2] * eye[2]);
    view[14] = (float)(f[0] * eye[0] + f[1] * eye[1] + f[2] * eye[2]);
    view[15] = 1;
    double n = v->distance - 1.0, fa = v->distance + 1.0, t = 1.0 / tan(0.5 * v->fov_deg * M_PI / 180), aspect = (double)width / height;
    if (n < 0.01) n = 0.01;
    memset(proj, 0, 16 * sizeof *proj);
    proj[0] = (float)(t / aspect);
    proj[5] = (float)t;
    proj[10] = (float)((fa + n) / (n - fa));
    proj[11] = -1;
    proj[14] = (float)(2 * fa * n / (n - fa));
}

static const char *VS =
    "#version 330 core\n"
    "layout(location = 0) in vec3 pos;\n"
    "layout(location = 1) in vec3 nrm;\n"
    "uniform mat4 view, proj;\n"
    "out vec3 n_world;\n"
    "void main() { n_world = nrm; gl_Position = proj * view * vec4(pos, 1.0); }\n";

/* key light from the upper left of the camera, a dimmer fill from the right,
 * and a sky/ground ambient term: soft shading without hard black sides */
static const char *FS =
    "#version 330 core\n"
    "in vec3 n_world;\n"
    "uniform vec3 base, key_dir, fill_dir;\n"
    "out vec4 color;\n"
    "void main() {\n"
    "  vec3 n = normalize(n_world);\n"
    "  if (!gl_FrontFacing) n = -n;\n"
    "  float key = max(dot(n, key_dir), 0.0), fill = max(dot(n, fill_dir), 0.0);\n"
    "  float sky = 0.5 + 0.5 * n.y;\n"
    "  vec3 c = base * (0.28 + 0.22 * sky + 0.55 * key + 0.18 * fill);\n"
    "  color = vec4(min(c, vec3(1.0)), 1.0);\n"
    "}\n";

static int compile(GLenum type, const char *src, GLuint *out, ts_err *err) {
    GLuint s = glCreateShader(type);
    glShaderSource(s, 1, &src, NULL);
    glCompileShader(s);
    GLint ok = 0;
    glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
    if (!ok) {
        char log[512] = "";
        glGetShaderInfoLog(s, sizeof log, NULL, log);
        glDeleteShader(s);
        return ts_fail(err, TS_EINTERNAL, "render: shader does not compile: %s", log);
    }
    *out = s;
    return TS_OK;
}

static int make_program(renderer *r, ts_err *err) {
    GLuint vs, fs;
    int rc = compile(GL_VERTEX_SHADER, VS, &vs, err);
    if (!rc) rc = compile(GL_FRAGMENT_SHADER, FS, &fs, err);
    if (rc) return rc;
    r->prog = glCreateProgram();
    glAttachShader(r->prog, vs);
    glAttachShader(r->prog, fs);
    glLinkProgram(r->prog);
    glDeleteShader(vs), glDeleteShader(fs);
    GLint ok = 0;
    glGetProgramiv(r->prog, GL_LINK_STATUS, &ok);
    if (!ok) return ts_fail(err, TS_EINTERNAL, "render: shader program does not link");
    return TS_OK;
}

static int make_framebuffers(renderer *r, ts_err *err) {
    glGenFramebuffers(1, &r->fbo_ms);
    glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_ms);
    glGenRenderbuffers(1, &r->rb_color_ms);
    glBindRenderbuffer(GL_RENDERBUFFER, r->rb_color_ms);
    glRenderbufferStorageMultisample(GL_RENDERBUFFER, 4, GL_RGBA8, r->w, r->h);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, r->rb_color_ms);
    glGenRenderbuffers(1, &r->rb_depth_ms);
    glBindRenderbuffer(GL_RENDERBUFFER, r->rb_depth_ms);
    glRenderbufferStorageMultisample(GL_RENDERBUFFER, 4, GL_DEPTH_COMPONENT24, r->w, r->h);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, r->rb_depth_ms);
    if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE) return ts_fail(err, TS_EINTERNAL, "render: multisampled framebuffer incomplete");
    glGenFramebuffers(1, &r->fbo);
    glBindFramebuffer(GL_FRAMEBUFFER, r->fbo);
    glGenRenderbuffers(1, &r->rb_color);
    glBindRenderbuffer(GL_RENDERBUFFER, r->rb_color);
    glRenderbufferStorage(GL_RENDERBUFFER, GL_RGBA8, r->w, r->h);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, r->rb_color);
    if (glCheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE) return ts_fail(err, TS_EINTERNAL, "render: framebuffer incomplete");
    return TS_OK;
}

int renderer_open(renderer **out, int width, int height, ts_err *err) {
    *out = NULL;
    if (width < 8 || height < 8 || width > 8192 || height > 8192) return ts_fail(err, TS_EINPUT, "render: size %dx%d outside 8..8192", width, height);
    renderer *r = calloc(1, sizeof *r);
    if (!r) return ts_fail(err, TS_EINTERNAL, "out of memory");
    r->w = width, r->h = height;
    PFNEGLGETPLATFORMDISPLAYEXTPROC get_display = (PFNEGLGETPLATFORMDISPLAYEXTPROC)eglGetProcAddress("eglGetPlatformDisplayEXT");
    r->dpy = get_display ? get_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, NULL) : EGL_NO_DISPLAY;
    EGLint major, minor;
    if (r->dpy == EGL_NO_DISPLAY || !eglInitialize(r->dpy, &major, &minor)) {
        free(r);
        return ts_fail(err, TS_EINTERNAL, "render: no EGL display without a window system (EGL error 0x%x; install libegl-mesa0 and libgl1-mesa-dri)",
                       eglGetError());
    }
    const EGLint ctx_attr[] = {EGL_CONTEXT_MAJOR_VERSION, 3, EGL_CONTEXT_MINOR_VERSION, 3, EGL_CONTEXT_OPENGL_PROFILE_MASK,
                               EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT, EGL_NONE};
    if (!eglBindAPI(EGL_OPENGL_API) || !(r->ctx = eglCreateContext(r->dpy, EGL_NO_CONFIG_KHR, EGL_NO_CONTEXT, ctx_attr)) ||
        !eglMakeCurrent(r->dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, r->ctx)) {
        int code = eglGetError();
        eglTerminate(r->dpy);
        free(r);
        return ts_fail(err, TS_EINTERNAL, "render: no OpenGL 3.3 core context off screen (EGL error 0x%x)", code);
    }
    snprintf(r->name, sizeof r->name, "%s", (const char *)glGetString(GL_RENDERER));
    int rc = make_program(r, err);
    if (!rc) rc = make_framebuffers(r, err);
    if (rc) { renderer_close(r); return rc; }
    glGenVertexArrays(1, &r->vao);
    glGenBuffers(1, &r->vbo);
    *out = r;
    return TS_OK;
}

void renderer_close(renderer *r) {
    if (!r) return;
    if (r->ctx) {
        glDeleteBuffers(1, &r->vbo);
        glDeleteVertexArrays(1, &r->vao);
        glDeleteProgram(r->prog);
        glDeleteRenderbuffers(1, &r->rb_color_ms), glDeleteRenderbuffers(1, &r->rb_depth_ms), glDeleteRenderbuffers(1, &r->rb_color);
        glDeleteFramebuffers(1, &r->fbo_ms), glDeleteFramebuffers(1, &r->fbo);
        eglMakeCurrent(r->dpy, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
        eglDestroyContext(r->dpy, r->ctx);
    }
    eglTerminate(r->dpy);
    free(r);
}

const char *renderer_name(const renderer *r) { return r->name; }

/* per face corner: position and normal (the vertex's normal, the face
 * normals weighted by the angle each face makes at the vertex, where it is
 * within 40 degrees of the face's; the face's otherwise, so boxes stay flat
 * and curved surfaces smooth whatever the triangulation) */
static float *corner_buffer(const mesh *m, ts_err *err) {
    float *vn = calloc(3 * m->nv + 1, sizeof *vn), *buf = malloc((18 * m->nf + 1) * sizeof *buf);
    if (!vn || !buf) { free(vn), free(buf); return ts_fail(err, TS_EINTERNAL, "out of memory"), NULL; }
    for (size_t f = 0; f < m->nf; f++) {
        const int32_t *t = m->f + 3 * f;
        const float *p[3] = {m->v + 3 * t[0], m->v + 3 * t[1], m->v + 3 * t[2]};
        float u[3] = {p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]}, w[3] = {p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]};
        float n[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
        float nl = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (!(nl > 0)) continue;
        for (int k = 0; k < 3; k++) {
            const float *a = p[k], *b = p[(k + 1) % 3], *c = p[(k + 2) % 3];
            float e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, e2[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
            float l1 = sqrtf(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]), l2 = sqrtf(e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2]);
            float cs = l1 > 0 && l2 > 0 ? (e1[0] * e2[0] + e1[1] * e2[1] + e1[2] * e2[2]) / (l1 * l2) : 1;
            float angle = acosf(cs < -1 ? -1 : cs > 1 ? 1 : cs);
            for (int j = 0; j < 3; j++) vn[3 * t[k] + j] += angle * n[j] / nl;
        }
    }
    const float crease = cosf(40.0f * (float)M_PI / 180);
    for (size_t f = 0; f < m->nf; f++) {
        const int32_t *t = m->f + 3 * f;
        const float *a = m->v + 3 * t[0], *b = m->v + 3 * t[1], *c = m->v + 3 * t[2];
        float u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        float n[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
        float nl = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (nl > 0) n[0] /= nl, n[1] /= nl, n[2] /= nl;
        for (int k = 0; k < 3; k++) {
            float *o = buf + 18 * f + 6 * k;
            const float *p = m->v + 3 * t[k], *s = vn + 3 * t[k];
            float sl = sqrtf(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
            int smooth = sl > 0 && (s[0] * n[0] + s[1] * n[1] + s[2] * n[2]) / sl > crease;
            memcpy(o, p, 3 * sizeof *o);
            for (int j = 0; j < 3; j++) o[3 + j] = smooth ? s[j] / sl : n[j];
        }
    }
    free(vn);
    return buf;
}

int renderer_draw(renderer *r, const mesh *m, const render_view *v, unsigned char *rgba, ts_err *err) {
    glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_ms);
    glViewport(0, 0, r->w, r->h);
    glClearColor(1, 1, 1, 1);
    glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    if (m->nf) {
        float *buf = corner_buffer(m, err);
        if (!buf) return TS_EINTERNAL;
        glBindVertexArray(r->vao);
        glBindBuffer(GL_ARRAY_BUFFER, r->vbo);
        glBufferData(GL_ARRAY_BUFFER, (GLsizeiptr)(18 * m->nf * sizeof *buf), buf, GL_STREAM_DRAW);
        free(buf);
        glEnableVertexAttribArray(0);
        glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float), (void *)0);
        glEnableVertexAttribArray(1);
        glVertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 6 * sizeof(float), (void *)(3 * sizeof(float)));
        float view[16], proj[16];
        render_matrices(v, r->w, r->h, view, proj);
        glUseProgram(r->prog);
        glUniformMatrix4fv(glGetUniformLocation(r->prog, "view"), 1, GL_FALSE, view);
        glUniformMatrix4fv(glGetUniformLocation(r->prog, "proj"), 1, GL_FALSE, proj);
        glUniform3fv(glGetUniformLocation(r->prog, "base"), 1, v->color);
        /* lights in world space, fixed relative to the default camera's side */
        double az = v->azimuth_deg * M_PI / 180;
        float key[3] = {(float)(0.45 * sin(az - 0.9)), 0.75f, (float)(0.45 * cos(az - 0.9))}, fill[3] = {(float)sin(az + 1.3), 0.1f, (float)cos(az + 1.3)};
        for (float *L = key; L; L = L == key ? fill : NULL) {
            float l = sqrtf(L[0] * L[0] + L[1] * L[1] + L[2] * L[2]);
            L[0] /= l, L[1] /= l, L[2] /= l;
        }
        glUniform3fv(glGetUniformLocation(r->prog, "key_dir"), 1, key);
        glUniform3fv(glGetUniformLocation(r->prog, "fill_dir"), 1, fill);
        glEnable(GL_DEPTH_TEST);
        glEnable(GL_MULTISAMPLE);
        glDrawArrays(GL_TRIANGLES, 0, (GLsizei)(3 * m->nf));
    }
    glBindFramebuffer(GL_READ_FRAMEBUFFER, r->fbo_ms);
    glBindFramebuffer(GL_DRAW_FRAMEBUFFER, r->fbo);
    glBlitFramebuffer(0, 0, r->w, r->h, 0, 0, r->w, r->h, GL_COLOR_BUFFER_BIT, GL_NEAREST);
    glBindFramebuffer(GL_READ_FRAMEBUFFER, r->fbo);
    unsigned char *tmp = malloc((size_t)r->w * r->h * 4);
    if (!tmp) return ts_fail(err, TS_EINTERNAL, "out of memory");
    glPixelStorei(GL_PACK_ALIGNMENT, 1);
    glReadPixels(0, 0, r->w, r->h, GL_RGBA, GL_UNSIGNED_BYTE, tmp);
    for (int y = 0; y < r->h; y++) memcpy(rgba + (size_t)y * r->w * 4, tmp + (size_t)(r->h - 1 - y) * r->w * 4, (size_t)r->w * 4);
    free(tmp);
    GLenum e = glGetError();
    if (e != GL_NO_ERROR) return ts_fail(err, TS_EINTERNAL, "render: OpenGL error 0x%x", e);
    return TS_OK;
}

int render_write_png(const char *path, const unsigned char *rgba, int width, int height, ts_err *err) {
    cairo_surface_t *s = cairo_image_surface_create(CAIRO_FORMAT_ARGB32, width, height);
    if (cairo_surface_status(s) != CAIRO_STATUS_SUCCESS) return ts_fail(err, TS_EINTERNAL, "out of memory for a %dx%d image", width, height);
    cairo_surface_flush(s);
    unsigned char *d = cairo_image_surface_get_data(s);
    int stride = cairo_image_surface_get_stride(s);
    for (int y = 0; y < height; y++)
        for (int x = 0; x < width; x++) {
            const unsigned char *p = rgba + ((size_t)y * width + x) * 4;
            uint32_t a = p[3], px = a << 24 | (uint32_t)(p[0] * a / 255) << 16 | (uint32_t)(p[1] * a / 255) << 8 | (uint32_t)(p[2] * a / 255);
            memcpy(d + (size_t)y * stride + 4 * x, &px, 4);
        }
    cairo_surface_mark_dirty(s);
    int rc = png_write_atomic(s, path, err);
    cairo_surface_destroy(s);
    return rc;
}
