/* png.h — a cairo image surface to a PNG file, written to a temporary name
 * and renamed, so a picture appears complete or not at all. */
#ifndef TS_PNG_H
#define TS_PNG_H

#include <cairo.h>

#include "core/err.h"

int png_write_atomic(cairo_surface_t *s, const char *path, ts_err *err);

#endif
