#include "io/plot.h"

#include <math.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "core/fsutil.h"

typedef struct {
    unsigned char *px; /* RGB */
    int w, h;
} canvas;

static void dot(canvas *c, int x, int y, const unsigned char rgb[3]) {
    if (x < 0 || y < 0 || x >= c->w || y >= c->h) return;
    memcpy(c->px + 3 * ((size_t)y * c->w + x), rgb, 3);
}

static void line(canvas *c, int x0, int y0, int x1, int y1, const unsigned char rgb[3]) {
    int dx = abs(x1 - x0), dy = -abs(y1 - y0), sx = x0 < x1 ? 1 : -1, sy = y0 < y1 ? 1 : -1, e = dx + dy;
    for (;;) {
        dot(c, x0, y0, rgb);
        if (x0 == x1 && y0 == y1) break;
        int e2 = 2 * e;
        if (e2 >= dy) e += dy, x0 += sx;
        if (e2 <= dx) e += dx, y0 += sy;
    }
}

/* 3x5 glyphs, rows top to bottom, 3 bits each: digits, '.', '-', 'e' */
static const char *GLYPHS = "0123456789.-e";
static const unsigned short FONT[13][5] = {
    {7, 5, 5, 5, 7}, {2, 6, 2, 2, 7}, {7, 1, 7, 4, 7}, {7, 1, 7, 1, 7}, {5, 5, 7, 1, 1}, {7, 4, 7, 1, 7}, {7, 4, 7, 5, 7},
    {7, 1, 1, 1, 1}, {7, 5, 7, 5, 7}, {7, 5, 7, 1, 7}, {0, 0, 0, 0, 2}, {0, 0, 7, 0, 0}, {0, 7, 5, 6, 7},
};

static void text(canvas *c, int x, int y, const char *s, int scale, const unsigned char rgb[3]) {
    for (; *s; s++, x += 4 * scale) {
        const char *g = strchr(GLYPHS, *s);
        if (!g) continue;
        int k = (int)(g - GLYPHS);
        for (int r = 0; r < 5; r++)
            for (int b = 0; b < 3; b++)
                if (FONT[k][r] >> (2 - b) & 1)
                    for (int i = 0; i < scale; i++)
                        for (int j = 0; j < scale; j++) dot(c, x + b * scale + j, y + r * scale + i, rgb);
    }
}

static int write_png(const char *path, const canvas *c, ts_err *err) {
    FILE *f = fopen(path, "wb");
    if (!f) return ts_fail(err, TS_EINTERNAL, "%s: cannot create", path);
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    if (!png || !info || setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, &info);
        fclose(f);
        return ts_fail(err, TS_EINTERNAL, "%s: PNG encoding failed", path);
    }
    png_init_io(png, f);
    png_set_IHDR(png, info, (png_uint_32)c->w, (png_uint_32)c->h, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
                 PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    for (int y = 0; y < c->h; y++) png_write_row(png, c->px + 3 * (size_t)y * c->w);
    png_write_end(png, NULL);
    png_destroy_write_struct(&png, &info);
    return fclose(f) ? ts_fail(err, TS_EINTERNAL, "%s: write failed", path) : TS_OK;
}

static int finish_png(const char *path, canvas *c, ts_err *err) {
    char tmp[4096 + 32];
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid());
    int rc = write_png(tmp, c, err);
    free(c->px);
    if (!rc) rc = fs_rename_durable(tmp, path, err);
    if (rc) unlink(tmp);
    return rc;
}

int plot_xy_png(const char *path, const double *x, const double *y, size_t n, double xmax, double ylo, double yhi, int width, int height,
                ts_err *err) {
    canvas c = {calloc((size_t)width * height, 3), width, height};
    if (!c.px) return ts_fail(err, TS_EINTERNAL, "out of memory");
    memset(c.px, 255, (size_t)width * height * 3);
    const unsigned char axis[3] = {40, 40, 40}, grid[3] = {225, 225, 225}, ink[3] = {20, 80, 170};
    int L = 56, R = width - 12, T = 12, B = height - 28;
    if (!(yhi > ylo)) yhi = ylo + 1;
    if (!(xmax > 0)) xmax = 1;
    for (int k = 0; k <= 10; k++) {
        int py = B - (int)(k / 10.0 * (B - T));
        line(&c, L, py, R, py, grid);
    }
    char lab[32];
    snprintf(lab, sizeof lab, "%.3g", ylo);
    text(&c, 4, B - 5, lab, 2, axis);
    snprintf(lab, sizeof lab, "%.3g", yhi);
    text(&c, 4, T - 5, lab, 2, axis);
    line(&c, L, T, L, B, axis);
    line(&c, L, B, R, B, axis);
    text(&c, L, B + 8, "0", 2, axis);
    snprintf(lab, sizeof lab, "%g", xmax);
    text(&c, R - 4 * 2 * (int)strlen(lab), B + 8, lab, 2, axis);
    int px = -1, py = -1;
    for (size_t i = 0; i < n; i++) {
        if (!isfinite(y[i]) || !isfinite(x[i])) continue;
        int qx = L + (int)(x[i] / xmax * (R - L)), qy = B - (int)((y[i] - ylo) / (yhi - ylo) * (B - T));
        for (int a = -2; a <= 2; a++) line(&c, qx - 2, qy + a, qx + 2, qy + a, ink);
        if (px >= 0) line(&c, px, py, qx, qy, ink), line(&c, px, py + 1, qx, qy + 1, ink);
        px = qx, py = qy;
    }
    return finish_png(path, &c, err);
}

int plot_curve_png(const char *path, const float *y, size_t n, int width, int height, ts_err *err) {
    canvas c = {calloc((size_t)width * height, 3), width, height};
    if (!c.px) return ts_fail(err, TS_EINTERNAL, "out of memory");
    memset(c.px, 255, (size_t)width * height * 3);
    const unsigned char axis[3] = {40, 40, 40}, grid[3] = {225, 225, 225}, raw[3] = {170, 200, 235}, mean[3] = {20, 80, 170};
    int L = 56, R = width - 12, T = 12, B = height - 28;
    double lo = INFINITY, hi = -INFINITY;
    for (size_t i = 0; i < n; i++)
        if (y[i] > 0 && isfinite(y[i])) lo = fmin(lo, y[i]), hi = fmax(hi, y[i]);
    if (!(lo <= hi)) lo = 1e-3, hi = 1;
    double d0 = floor(log10(lo)), d1 = ceil(log10(hi));
    if (d1 <= d0) d1 = d0 + 1;
    /* decade grid lines with their labels */
    for (double d = d0; d <= d1; d++) {
        int py = B - (int)((d - d0) / (d1 - d0) * (B - T));
        line(&c, L, py, R, py, grid);
        char lab[16];
        snprintf(lab, sizeof lab, "1e%d", (int)d);
        text(&c, 4, py - 5, lab, 2, axis);
    }
    line(&c, L, T, L, B, axis);
    line(&c, L, B, R, B, axis);
    char nl[32];
    snprintf(nl, sizeof nl, "%zu", n);
    text(&c, R - 4 * 2 * (int)strlen(nl), B + 8, nl, 2, axis);
    text(&c, L, B + 8, "1", 2, axis);
    double acc = 0;
    size_t win = n / 50 + 1;
    int px = -1, py = -1, qx = -1, qy = -1;
    for (size_t i = 0; i < n; i++) {
        int x = L + (int)((double)i / (double)(n > 1 ? n - 1 : 1) * (R - L));
        double v = y[i] > 0 ? y[i] : lo;
        int yy = B - (int)((log10(v) - d0) / (d1 - d0) * (B - T));
        if (px >= 0) line(&c, px, py, x, yy, raw);
        px = x, py = yy;
        acc += v;
        if (i >= win) acc -= y[i - win] > 0 ? y[i - win] : lo;
        double m = acc / (double)(i + 1 < win ? i + 1 : win);
        int my = B - (int)((log10(m) - d0) / (d1 - d0) * (B - T));
        if (qx >= 0) line(&c, qx, qy, x, my, mean), line(&c, qx, qy + 1, x, my + 1, mean);
        qx = x, qy = my;
    }
    char tmp[4096 + 32];
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid());
    int rc = write_png(tmp, &c, err);
    free(c.px);
    if (!rc) rc = fs_rename_durable(tmp, path, err);
    if (rc) unlink(tmp);
    return rc;
}
