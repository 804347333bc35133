#include "io/plot.h"
#include "io/png.h"

#include <cairo.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { MARGIN_L = 78, MARGIN_R = 20, MARGIN_T = 34, MARGIN_B = 52 };

plot_spec plot_spec_default(const char *title, const char *xlabel, const char *ylabel) {
    plot_spec s = {.title = title, .xlabel = xlabel, .ylabel = ylabel, .xmin = NAN, .xmax = NAN, .ymin = NAN, .ymax = NAN, .width = 640, .height = 360};
    return s;
}

typedef struct {
    double x0, x1, y0, y1; /* data range (y in log10 when logy) */
    int logy;
    double left, right, top, bottom;
} frame;

static double ty(const frame *f, double y) { return f->logy ? log10(y) : y; }

static void ranges(const plot_spec *sp, const plot_series *s, size_t ns, frame *f) {
    double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
    for (size_t k = 0; k < ns; k++)
        for (size_t i = 0; i < s[k].n; i++) {
            double x = s[k].x[i], y = s[k].y[i];
            if (!isfinite(x) || !isfinite(y) || (sp->logy && y <= 0)) continue;
            x0 = fmin(x0, x), x1 = fmax(x1, x), y0 = fmin(y0, y), y1 = fmax(y1, y);
        }
    if (!isfinite(x0)) x0 = 0, x1 = 1, y0 = sp->logy ? 0.1 : 0, y1 = 1;
    if (isfinite(sp->xmin)) x0 = sp->xmin;
    if (isfinite(sp->xmax)) x1 = sp->xmax;
    if (isfinite(sp->ymin)) y0 = sp->ymin;
    if (isfinite(sp->ymax)) y1 = sp->ymax;
    f->logy = sp->logy;
    if (!f->logy && y1 > y0) { /* a margin so no point sits on the frame */
        double pad = 0.06 * (y1 - y0);
        if (!isfinite(sp->ymin)) y0 -= pad;
        if (!isfinite(sp->ymax)) y1 += pad;
    }
    if (f->logy) y0 = floor(log10(y0)), y1 = ceil(log10(y1));
    if (x1 <= x0) x1 = x0 + 1;
    if (y1 <= y0) {
        double pad = fabs(y0) > 0 ? 0.1 * fabs(y0) : 1;
        y0 -= pad, y1 += pad;
    }
    f->x0 = x0, f->x1 = x1, f->y0 = y0, f->y1 = y1;
    f->left = MARGIN_L, f->right = sp->width - MARGIN_R, f->top = MARGIN_T, f->bottom = sp->height - MARGIN_B;
}

static void to_px(const frame *f, double x, double y, double *px, double *py) {
    *px = f->left + (x - f->x0) / (f->x1 - f->x0) * (f->right - f->left);
    *py = f->bottom - (ty(f, y) - f->y0) / (f->y1 - f->y0) * (f->bottom - f->top);
}

void plot_map(const plot_spec *spec, const plot_series *s, size_t ns, double x, double y, double *px, double *py) {
    frame f;
    ranges(spec, s, ns, &f);
    to_px(&f, x, y, px, py);
}

/* a tick step of 1, 2 or 5 x 10^k giving about `want` ticks over span */
static double nice_step(double span, int want) {
    double raw = span / want, p = pow(10, floor(log10(raw))), m = raw / p;
    return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
}

static void label(cairo_t *cr, double x, double y, const char *s, double size, int align /* -1 right, 0 centre, 1 left */, int vertical) {
    cairo_set_font_size(cr, size);
    cairo_text_extents_t e;
    cairo_text_extents(cr, s, &e);
    cairo_save(cr);
    cairo_translate(cr, x, y);
    if (vertical) cairo_rotate(cr, -M_PI / 2);
    double dx = align < 0 ? -e.width - e.x_bearing : align == 0 ? -e.width / 2 - e.x_bearing : 0;
    cairo_move_to(cr, dx, e.height / 2);
    cairo_show_text(cr, s);
    cairo_restore(cr);
}

static void fmt_tick(char *out, size_t cap, double v, double step) {
    if (fabs(v) < step * 1e-9) v = 0;
    if (fabs(v) >= 1e5 || (fabs(v) < 1e-3 && v != 0)) snprintf(out, cap, "%.0e", v);
    else if (step >= 1) snprintf(out, cap, "%.0f", v);
    else snprintf(out, cap, "%.*f", (int)ceil(-log10(step) - 1e-9), v);
}

static void axes(cairo_t *cr, const plot_spec *sp, const frame *f) {
    cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_line_width(cr, 1);
    char t[64];
    double sx = nice_step(f->x1 - f->x0, 6);
    for (double x = ceil(f->x0 / sx) * sx; x <= f->x1 + 1e-9 * sx; x += sx) {
        double px, py;
        to_px(f, x, f->logy ? pow(10, f->y0) : f->y0, &px, &py);
        cairo_set_source_rgb(cr, 0.9, 0.9, 0.9);
        cairo_move_to(cr, floor(px) + 0.5, f->top), cairo_line_to(cr, floor(px) + 0.5, f->bottom), cairo_stroke(cr);
        cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
        fmt_tick(t, sizeof t, x, sx);
        label(cr, px, f->bottom + 12, t, 11, 0, 0);
    }
    double sy = f->logy ? 1 : nice_step(f->y1 - f->y0, 5);
    for (double y = ceil(f->y0 / sy) * sy; y <= f->y1 + 1e-9 * sy; y += sy) {
        double py = f->bottom - (y - f->y0) / (f->y1 - f->y0) * (f->bottom - f->top);
        cairo_set_source_rgb(cr, 0.9, 0.9, 0.9);
        cairo_move_to(cr, f->left, floor(py) + 0.5), cairo_line_to(cr, f->right, floor(py) + 0.5), cairo_stroke(cr);
        cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
        if (f->logy) snprintf(t, sizeof t, "1e%d", (int)lround(y));
        else fmt_tick(t, sizeof t, y, sy);
        label(cr, f->left - 6, py, t, 11, -1, 0);
    }
    cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
    cairo_rectangle(cr, f->left + 0.5, f->top + 0.5, f->right - f->left, f->bottom - f->top);
    cairo_stroke(cr);
    if (sp->xlabel) label(cr, (f->left + f->right) / 2, sp->height - 14, sp->xlabel, 13, 0, 0);
    if (sp->ylabel) label(cr, 16, (f->top + f->bottom) / 2, sp->ylabel, 13, 0, 1);
    if (sp->title) label(cr, (f->left + f->right) / 2, 16, sp->title, 14, 0, 0);
}

static void series(cairo_t *cr, const frame *f, const plot_series *s) {
    cairo_set_source_rgb(cr, s->rgb[0], s->rgb[1], s->rgb[2]);
    if (s->width > 0) {
        cairo_set_line_width(cr, s->width);
        int pen = 0;
        for (size_t i = 0; i < s->n; i++) {
            if (!isfinite(s->x[i]) || !isfinite(s->y[i]) || (f->logy && s->y[i] <= 0)) { pen = 0; continue; }
            double px, py;
            to_px(f, s->x[i], s->y[i], &px, &py);
            if (pen) cairo_line_to(cr, px, py);
            else cairo_move_to(cr, px, py), pen = 1;
        }
        cairo_stroke(cr);
    }
    for (size_t i = 0; s->markers && i < s->n; i++) {
        if (!isfinite(s->x[i]) || !isfinite(s->y[i])) continue;
        double px, py;
        to_px(f, s->x[i], s->y[i], &px, &py);
        cairo_arc(cr, px, py, 3.5, 0, 2 * M_PI);
        cairo_fill(cr);
    }
}

static void legend(cairo_t *cr, const frame *f, const plot_series *s, size_t ns) {
    double y = f->top + 14;
    for (size_t k = 0; k < ns; k++) {
        if (!s[k].label) continue;
        cairo_set_source_rgb(cr, s[k].rgb[0], s[k].rgb[1], s[k].rgb[2]);
        cairo_rectangle(cr, f->right - 150, y - 4, 18, 8);
        cairo_fill(cr);
        cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
        label(cr, f->right - 126, y, s[k].label, 11, 1, 0);
        y += 16;
    }
}

int plot_png(const char *path, const plot_spec *sp, const plot_series *s, size_t ns, ts_err *err) {
    if (sp->width < 160 || sp->height < 120) return ts_fail(err, TS_EINTERNAL, "plot: %dx%d is too small", sp->width, sp->height);
    frame f;
    ranges(sp, s, ns, &f);
    cairo_surface_t *surf = cairo_image_surface_create(CAIRO_FORMAT_RGB24, sp->width, sp->height);
    cairo_t *cr = cairo_create(surf);
    cairo_set_source_rgb(cr, 1, 1, 1);
    cairo_paint(cr);
    axes(cr, sp, &f);
    cairo_save(cr);
    cairo_rectangle(cr, f.left, f.top, f.right - f.left, f.bottom - f.top);
    cairo_clip(cr);
    for (size_t k = 0; k < ns; k++) series(cr, &f, &s[k]);
    cairo_restore(cr);
    legend(cr, &f, s, ns);
    cairo_destroy(cr);
    int rc = png_write_atomic(surf, path, err);
    cairo_surface_destroy(surf);
    return rc;
}

int plot_loss_png(const char *path, const float *y, size_t n, const char *title, ts_err *err) {
    double *x = malloc((n + 1) * sizeof *x), *raw = malloc((n + 1) * sizeof *raw), *avg = malloc((n + 1) * sizeof *avg);
    if (!x || !raw || !avg) { free(x), free(raw), free(avg); return ts_fail(err, TS_EINTERNAL, "out of memory"); }
    size_t w = n / 50 > 1 ? n / 50 : 1;
    double acc = 0;
    for (size_t i = 0; i < n; i++) {
        x[i] = (double)(i + 1), raw[i] = y[i];
        acc += y[i];
        if (i >= w) acc -= y[i - w];
        avg[i] = acc / (double)(i + 1 < w ? i + 1 : w);
    }
    char mean[64];
    snprintf(mean, sizeof mean, "mean of %zu steps", w);
    plot_series s[2] = {{.x = x, .y = raw, .n = n, .label = "loss", .rgb = {0.65f, 0.75f, 0.9f}, .width = 1},
                        {.x = x, .y = avg, .n = n, .label = mean, .rgb = {0.1f, 0.25f, 0.6f}, .width = 2}};
    plot_spec sp = plot_spec_default(title, "step", "loss");
    sp.logy = 1;
    int rc = plot_png(path, &sp, s, 2, err);
    free(x), free(raw), free(avg);
    return rc;
}
