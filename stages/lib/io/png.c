#include "io/png.h"

#include <stdio.h>

int png_write_atomic(cairo_surface_t *s, const char *path, ts_err *err) {
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    cairo_status_t st = cairo_surface_write_to_png(s, tmp);
    if (st != CAIRO_STATUS_SUCCESS) {
        remove(tmp);
        return ts_fail(err, TS_EINTERNAL, "%s: cannot write the PNG (%s)", path, cairo_status_to_string(st));
    }
    if (rename(tmp, path)) {
        remove(tmp);
        return ts_fail(err, TS_EINTERNAL, "%s: cannot rename the PNG into place", path);
    }
    return TS_OK;
}
