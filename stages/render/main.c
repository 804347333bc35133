/* trishift-render — thumbnails and input/output grids of meshsets, drawn
 * with OpenGL off screen (io/render.h) and laid out with cairo. */
#include <cairo.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"
#include "core/progress.h"
#include "core/stage.h"
#include "geom/meshset.h"
#include "io/png.h"
#include "io/render.h"

enum { MAX_COLS = 16, TITLE_H = 28, LABEL_W = 150, LABEL_W_MAX = 640, LABEL_PT = 11 };

typedef struct {
    size_t ncols, nrows;
    meshset sets[MAX_COLS];
    char titles[MAX_COLS][64];
    size_t *rows;  /* row -> index in set 0 */
    long *cell;    /* [nrows][ncols]: index in the column's set, or -1 */
} grid;

static int matches(const meshset *s, size_t i, const char *id) {
    if (!strcmp(meshset_id(s, i), id)) return 1;
    int c = tsv_col(&s->t, "source");
    if (c >= 0 && !strcmp(s->t.rows[i][c], id)) return 1;
    return s->c_counterpart >= 0 && !strcmp(s->t.rows[i][s->c_counterpart], id);
}

/* the params, bound once (bind_params) */
typedef struct {
    const char *columns, *split, *domain;
    double azimuth, elevation;
    int size, max_rows;
} render_params;

static void bind_params(render_params *P, const stage_ctx *ctx) {
    P->columns = stage_str(ctx, "columns"), P->split = stage_str(ctx, "split"), P->domain = stage_str(ctx, "domain");
    P->azimuth = stage_float(ctx, "azimuth"), P->elevation = stage_float(ctx, "elevation");
    P->size = (int)stage_int(ctx, "size"), P->max_rows = (int)stage_int(ctx, "max_rows");
}

static int build_grid(stage_ctx *S, const render_params *P, grid *g, ts_err *err) {
    char *const *dirs;
    g->ncols = stage_in_list(S, "meshes", &dirs);
    if (g->ncols > MAX_COLS) return ts_fail(err, TS_EINPUT, "render: %zu meshsets, at most %d columns", g->ncols, MAX_COLS);
    int named = ts_split_names(P->columns, g->titles, MAX_COLS);
    for (size_t c = named < 0 ? MAX_COLS : (size_t)named; c < g->ncols; c++) snprintf(g->titles[c], sizeof g->titles[c], "column %zu", c + 1);
    for (size_t c = 0; c < g->ncols; c++) {
        int rc = meshset_open(&g->sets[c], dirs[c], err);
        if (rc) {
            for (size_t k = 0; k < c; k++) meshset_close(&g->sets[k]);
            g->ncols = 0;
            return rc;
        }
    }
    const meshset *first = &g->sets[0];
    size_t n = meshset_count(first);
    g->rows = malloc((n + 1) * sizeof *g->rows);
    g->cell = malloc((n + 1) * g->ncols * sizeof *g->cell);
    if (!g->rows || !g->cell) return ts_fail(err, TS_EINTERNAL, "out of memory");
    const char *split = P->split, *domain = P->domain;
    for (size_t i = 0; i < n; i++) {
        if (strcmp(split, "all") && strcmp(meshset_split(first, i), split)) continue;
        if (domain[0] && strcmp(meshset_domain(first, i), domain)) continue;
        size_t r = g->nrows++;
        g->rows[r] = i;
        const char *id = meshset_id(first, i);
        g->cell[r * g->ncols] = (long)i;
        for (size_t c = 1; c < g->ncols; c++) {
            g->cell[r * g->ncols + c] = -1;
            for (size_t k = 0; k < meshset_count(&g->sets[c]) && g->cell[r * g->ncols + c] < 0; k++)
                if (matches(&g->sets[c], k, id)) g->cell[r * g->ncols + c] = (long)k;
        }
    }
    if (!g->nrows) return ts_fail(err, TS_EINPUT, "%s: no shape of split '%s'%s%s to render", dirs[0], split, domain[0] ? " and domain " : "", domain);
    return TS_OK;
}

static void free_grid(grid *g) {
    for (size_t c = 0; c < g->ncols; c++) meshset_close(&g->sets[c]);
    free(g->rows), free(g->cell);
}

/* one thumbnail per cell into <part>/thumbs/<column>/<id>.png */
static int render_cells(stage_ctx *S, const render_params *P, grid *g, const char *part, FILE *index, ts_err *err) {
    int size = P->size;
    renderer *r;
    int rc = renderer_open(&r, size, size, err);
    if (rc) return rc;
    render_view v = render_default_view();
    v.azimuth_deg = P->azimuth, v.elevation_deg = P->elevation;
    unsigned char *rgba = malloc((size_t)size * size * 4);
    if (!rgba) rc = ts_fail(err, TS_EINTERNAL, "out of memory");
    ts_progress prog;
    progress_begin(&prog, S->progress, "render", "meshes", (long)(g->nrows * g->ncols));
    long done = 0;
    for (size_t c = 0; c < g->ncols && !rc; c++) {
        char dir[PATH_MAX];
        snprintf(dir, sizeof dir, "%s/thumbs/%zu", part, c + 1);
        if ((rc = fs_mkdir_p(dir, err))) break;
        for (size_t row = 0; row < g->nrows && !rc; row++) {
            long k = g->cell[row * g->ncols + c];
            if (k < 0) continue;
            if (stage_interrupted()) { rc = ts_fail(err, TS_EINTR, "interrupted"); break; }
            const meshset *s = &g->sets[c];
            mesh m;
            mesh_init(&m);
            rc = meshset_load(s, (size_t)k, &m, err);
            if (!rc) rc = renderer_draw(r, &m, &v, rgba, err);
            char png[PATH_MAX + 200];
            snprintf(png, sizeof png, "%s/%s.png", dir, meshset_id(s, (size_t)k));
            if (!rc) rc = render_write_png(png, rgba, size, size, err);
            if (!rc) fprintf(index, "%zu\t%zu\t%s\t%s\tthumbs/%zu/%s.png\n", row + 1, c + 1, g->titles[c], meshset_id(s, (size_t)k), c + 1, meshset_id(s, (size_t)k));
            mesh_free(&m);
            progress_update(&prog, ++done, NULL);
        }
    }
    progress_end(&prog, NULL);
    if (!rc) printf("render: %ld thumbnails of %dx%d through %s\n", done, size, size, renderer_name(r));
    free(rgba);
    renderer_close(r);
    return rc;
}

static void text(cairo_t *cr, double x, double y, double size, const char *s, int centred) {
    cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_font_size(cr, size);
    cairo_text_extents_t e;
    cairo_text_extents(cr, s, &e);
    cairo_move_to(cr, centred ? x - e.width / 2 - e.x_bearing : x, y);
    cairo_show_text(cr, s);
}

/* the label column's width: the widest shape id of the grid, so a real file's long name is not cut */
static int label_width(const grid *g) {
    cairo_surface_t *s = cairo_image_surface_create(CAIRO_FORMAT_RGB24, 1, 1);
    cairo_t *cr = cairo_create(s);
    cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_font_size(cr, LABEL_PT);
    double widest = 0;
    for (size_t R = 0; R < g->nrows; R++) {
        cairo_text_extents_t e;
        cairo_text_extents(cr, meshset_id(&g->sets[0], g->rows[R]), &e);
        if (e.x_advance > widest) widest = e.x_advance;
    }
    cairo_destroy(cr);
    cairo_surface_destroy(s);
    int w = (int)widest + 14;
    return w < LABEL_W ? LABEL_W : w > LABEL_W_MAX ? LABEL_W_MAX : w;
}

/* grid images of max_rows rows: titles on top, shape ids on the left */
static int compose_grids(grid *g, const char *part, int size, int max_rows, int *pages, ts_err *err) {
    *pages = 0;
    const int LW = label_width(g);
    for (size_t r0 = 0; r0 < g->nrows; r0 += (size_t)max_rows) {
        size_t nr = g->nrows - r0 < (size_t)max_rows ? g->nrows - r0 : (size_t)max_rows;
        int W = LW + (int)g->ncols * size, H = TITLE_H + (int)nr * size;
        cairo_surface_t *s = cairo_image_surface_create(CAIRO_FORMAT_RGB24, W, H);
        cairo_t *cr = cairo_create(s);
        cairo_set_source_rgb(cr, 1, 1, 1);
        cairo_paint(cr);
        cairo_set_source_rgb(cr, 0.15, 0.15, 0.15);
        for (size_t c = 0; c < g->ncols; c++) text(cr, LW + (c + 0.5) * size, TITLE_H - 9, 15, g->titles[c], 1);
        for (size_t row = 0; row < nr; row++) {
            size_t R = r0 + row;
            cairo_set_source_rgb(cr, 0.15, 0.15, 0.15);
            text(cr, 6, TITLE_H + row * size + size / 2.0, LABEL_PT, meshset_id(&g->sets[0], g->rows[R]), 0);
            for (size_t c = 0; c < g->ncols; c++) {
                long k = g->cell[R * g->ncols + c];
                double x = LW + (double)c * size, y = TITLE_H + (double)row * size;
                if (k < 0) {
                    cairo_set_source_rgb(cr, 0.6, 0.6, 0.6);
                    text(cr, x + size / 2.0, y + size / 2.0, 13, "(none)", 1);
                    continue;
                }
                char png[PATH_MAX + 200];
                snprintf(png, sizeof png, "%s/thumbs/%zu/%s.png", part, c + 1, meshset_id(&g->sets[c], (size_t)k));
                cairo_surface_t *t = cairo_image_surface_create_from_png(png);
                if (cairo_surface_status(t) == CAIRO_STATUS_SUCCESS) {
                    cairo_set_source_surface(cr, t, x, y);
                    cairo_paint(cr);
                }
                cairo_surface_destroy(t);
            }
        }
        cairo_set_source_rgb(cr, 0.85, 0.85, 0.85); /* thin separators between columns */
        cairo_set_line_width(cr, 1);
        for (size_t c = 1; c < g->ncols; c++) {
            cairo_move_to(cr, LW + (double)c * size + 0.5, TITLE_H);
            cairo_line_to(cr, LW + (double)c * size + 0.5, H);
        }
        cairo_stroke(cr);
        cairo_destroy(cr);
        char path[PATH_MAX + 32];
        (*pages)++;
        if (*pages == 1) snprintf(path, sizeof path, "%s/grid.png", part);
        else snprintf(path, sizeof path, "%s/grid-%d.png", part, *pages);
        int rc = png_write_atomic(s, path, err);
        cairo_surface_destroy(s);
        if (rc) return rc;
    }
    return TS_OK;
}

static int run(stage_ctx *S, ts_err *err) {
    grid g;
    memset(&g, 0, sizeof g);
    render_params P;
    bind_params(&P, S);
    int rc = build_grid(S, &P, &g, err);
    const char *out = stage_out(S, "images");
    char part[PATH_MAX] = "", p[PATH_MAX + 32];
    int resumed = 0, size = P.size, pages = 0;
    if (!rc) rc = stage_out_dir_begin(out, 0, part, sizeof part, &resumed, err);
    fs_atomic fa;
    snprintf(p, sizeof p, "%s/index.tsv", part);
    if (!rc && !(rc = fs_atomic_open(&fa, p, err))) {
        fprintf(fa.f, "row\tcolumn\ttitle\tid\tfile\n");
        rc = render_cells(S, &P, &g, part, fa.f, err);
        if (!rc) rc = fs_atomic_commit(&fa, err);
        else fs_atomic_abort(&fa);
    }
    if (!rc) rc = compose_grids(&g, part, size, P.max_rows, &pages, err);
    if (!rc) rc = stage_out_dir_commit(out, part, err);
    else if (part[0]) fs_rm_rf(part, NULL); /* not resumable: nothing of a failed run stays */
    if (!rc) {
        metrics_int(&S->metrics, "rows", (long long)g.nrows);
        metrics_int(&S->metrics, "columns", (long long)g.ncols);
        metrics_int(&S->metrics, "grids", pages);
        printf("render: %zu rows x %zu columns in %d grid image%s\n", g.nrows, g.ncols, pages, pages == 1 ? "" : "s");
    }
    free_grid(&g);
    return rc;
}

STAGE_MAIN("trishift-render", run)
