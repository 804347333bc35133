/* plot.h — small raster plots written as PNG (libpng): a training curve with
 * log-scaled y, axes, decade grid lines and tick labels in a built-in 3x5
 * digit font. */
#ifndef TS_PLOT_H
#define TS_PLOT_H

#include <stddef.h>

#include "core/err.h"

/* y[i] at x = i + 1; raw values light, a running mean dark. Written to a
 * temp name and renamed. */
int plot_curve_png(const char *path, const float *y, size_t n, int width, int height, ts_err *err);
/* Points (x[i], y[i]) joined by a line, on linear axes x in [0, xmax] and y
 * in [ylo, yhi] with ten grid lines and tick labels at both ends. */
int plot_xy_png(const char *path, const double *x, const double *y, size_t n, double xmax, double ylo, double yhi, int width, int height,
                ts_err *err);

#endif
