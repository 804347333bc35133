/* plot.h — plots as PNG through cairo: one or more series on linear or
 * log-scaled y, axes with "nice" ticks (1, 2, 5 x 10^k; decades on a log
 * axis), tick labels, axis titles, a title and a legend. */
#ifndef TS_PLOT_H
#define TS_PLOT_H

#include <stddef.h>

#include "core/err.h"

typedef struct {
    const double *x, *y;
    size_t n;
    const char *label;      /* in the legend; NULL: none */
    float rgb[3];
    double width;           /* line width in pixels (0: no line) */
    int markers;            /* a dot at every point */
} plot_series;

typedef struct {
    const char *title, *xlabel, *ylabel;
    int logy;
    double xmin, xmax, ymin, ymax; /* NAN: from the data */
    int width, height;
} plot_spec;

/* A spec with auto ranges, 640 x 360 and the given labels. */
plot_spec plot_spec_default(const char *title, const char *xlabel, const char *ylabel);
/* The pixel of data point (x, y) in a plot of this spec and these series (what plot_png draws). */
void plot_map(const plot_spec *spec, const plot_series *s, size_t ns, double x, double y, double *px, double *py);
/* Written to a temp name and renamed. Non-finite points are skipped. */
int plot_png(const char *path, const plot_spec *spec, const plot_series *s, size_t ns, ts_err *err);
/* A training curve: y[i] at step i + 1 on a log axis, raw values light, a running mean dark. */
int plot_loss_png(const char *path, const float *y, size_t n, const char *title, ts_err *err);

#endif
