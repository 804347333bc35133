#include "geom/meshio.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "core/fsutil.h"

enum { MAX_MESH_FILE = 1 << 30, MAX_POLY = 1 << 16 };

mesh_format mesh_format_of(const char *path) {
    const char *dot = strrchr(path, '.');
    if (!dot) return MESH_FMT_UNKNOWN;
    if (!strcasecmp(dot, ".obj")) return MESH_FMT_OBJ;
    if (!strcasecmp(dot, ".off")) return MESH_FMT_OFF;
    if (!strcasecmp(dot, ".ply")) return MESH_FMT_PLY;
    if (!strcasecmp(dot, ".stl")) return MESH_FMT_STL;
    return MESH_FMT_UNKNOWN;
}

static int add_vertex(mesh *m, double x, double y, double z, const char *name, const char *where, long at, ts_err *err) {
    if (!isfinite(x) || !isfinite(y) || !isfinite(z) || fabs(x) > 1e30 || fabs(y) > 1e30 || fabs(z) > 1e30)
        return ts_fail(err, TS_EINPUT, "%s: %s %ld: vertex coordinate is NaN, infinite or out of float range", name, where, at);
    mesh_vertex(m, x, y, z);
    return m->oom ? ts_fail(err, TS_EINTERNAL, "%s: out of memory", name) : TS_OK;
}

/* Fans polygon idx[0..n) into triangles; indices already checked. */
static int add_polygon(mesh *m, const int32_t *idx, size_t n, const char *name, ts_err *err) {
    for (size_t k = 1; k + 1 < n; k++) mesh_tri(m, idx[0], idx[k], idx[k + 1]);
    return m->oom ? ts_fail(err, TS_EINTERNAL, "%s: out of memory", name) : TS_OK;
}

/* --------------------------------------------------------------- text lines */

typedef struct {
    const char *p, *end;
    long line;
} text_cursor;

/* Next line into buf (NUL-terminated, comments kept); 0 at end of input. */
static int next_line(text_cursor *c, char *buf, size_t cap, int *too_long) {
    if (c->p >= c->end) return 0;
    const char *nl = memchr(c->p, '\n', (size_t)(c->end - c->p));
    const char *stop = nl ? nl : c->end;
    size_t n = (size_t)(stop - c->p);
    *too_long = n >= cap;
    if (n >= cap) n = cap - 1;
    memcpy(buf, c->p, n);
    buf[n] = 0;
    if (n && buf[n - 1] == '\r') buf[n - 1] = 0;
    c->p = nl ? nl + 1 : c->end;
    c->line++;
    return 1;
}

static int parse_double(const char **s, double *v) {
    while (**s == ' ' || **s == '\t') (*s)++;
    if (!**s) return -1;
    char *end;
    errno = 0;
    *v = strtod(*s, &end);
    if (end == *s) return -1;
    *s = end;
    return 0;
}

static int parse_long(const char **s, long long *v) {
    while (**s == ' ' || **s == '\t') (*s)++;
    char *end;
    errno = 0;
    *v = strtoll(*s, &end, 10);
    if (end == *s || errno == ERANGE) return -1;
    *s = end;
    return 0;
}

/* ------------------------------------------------------------------- OBJ */

static int read_obj(mesh *m, const char *name, const char *data, size_t len, ts_err *err) {
    text_cursor c = {data, data + len, 0};
    char line[65536];
    int32_t *poly = malloc(MAX_POLY * sizeof *poly);
    if (!poly) return ts_fail(err, TS_EINTERNAL, "out of memory");
    int too_long, rc = TS_OK;
    while (rc == TS_OK && next_line(&c, line, sizeof line, &too_long)) {
        if (too_long) { rc = ts_fail(err, TS_EINPUT, "%s: line %ld: longer than %zu characters", name, c.line, sizeof line - 1); break; }
        const char *s = line;
        while (*s == ' ' || *s == '\t') s++;
        if (s[0] == 'v' && (s[1] == ' ' || s[1] == '\t')) {
            double x, y, z;
            s += 2;
            if (parse_double(&s, &x) || parse_double(&s, &y) || parse_double(&s, &z))
                rc = ts_fail(err, TS_EINPUT, "%s: line %ld: a vertex needs three numbers", name, c.line);
            else rc = add_vertex(m, x, y, z, name, "line", c.line, err);
        } else if (s[0] == 'f' && (s[1] == ' ' || s[1] == '\t')) {
            s += 2;
            size_t n = 0;
            for (;;) {
                while (*s == ' ' || *s == '\t') s++;
                if (!*s || *s == '#') break;
                long long idx;
                if (parse_long(&s, &idx)) { rc = ts_fail(err, TS_EINPUT, "%s: line %ld: bad face index near '%.20s'", name, c.line, s); break; }
                while (*s && *s != ' ' && *s != '\t') s++; /* skip /vt/vn */
                long long nv = (long long)m->nv;
                long long abs_i = idx < 0 ? nv + idx : idx - 1;
                if (idx == 0 || abs_i < 0 || abs_i >= nv) {
                    rc = ts_fail(err, TS_EINPUT, "%s: line %ld: face index %lld out of range (%lld vertices so far)", name, c.line, idx, nv);
                    break;
                }
                if (n >= MAX_POLY) { rc = ts_fail(err, TS_EINPUT, "%s: line %ld: face with more than %d vertices", name, c.line, MAX_POLY); break; }
                poly[n++] = (int32_t)abs_i;
            }
            if (rc) break;
            if (n == 2) { m->skipped_faces++; continue; } /* an edge many exporters write as a face: no surface */
            if (n < 3) { rc = ts_fail(err, TS_EINPUT, "%s: line %ld: a face needs at least 3 vertices, it has %zu", name, c.line, n); break; }
            rc = add_polygon(m, poly, n, name, err);
        }
        /* vt, vn, vp, g, o, s, l (polylines), p, usemtl, mtllib, comments: ignored */
    }
    free(poly);
    return rc;
}

/* ------------------------------------------------------------------- OFF */

static int read_off(mesh *m, const char *name, const char *data, size_t len, ts_err *err) {
    text_cursor c = {data, data + len, 0};
    char line[65536];
    int too_long;
    long long counts[3];
    int ncounts = 0, header = 0;
    /* header: "OFF" (or COFF/NOFF), possibly followed by the counts */
    while (ncounts < 3 && next_line(&c, line, sizeof line, &too_long)) {
        const char *s = line;
        while (isspace((unsigned char)*s)) s++;
        if (!*s || *s == '#') continue;
        if (!header) {
            if (strncmp(s, "OFF", 3) && strncmp(s, "COFF", 4) && strncmp(s, "NOFF", 4) && strncmp(s, "CNOFF", 5))
                return ts_fail(err, TS_EINPUT, "%s: line %ld: not an OFF file (no OFF header)", name, c.line);
            header = 1;
            while (*s && !isspace((unsigned char)*s)) s++;
        }
        while (ncounts < 3 && parse_long(&s, &counts[ncounts]) == 0) ncounts++;
    }
    if (ncounts < 2) return ts_fail(err, TS_EINPUT, "%s: missing vertex and face counts", name);
    long long nv = counts[0], nf = counts[1];
    /* a vertex line takes at least 6 bytes, a face line at least 8 */
    if (nv < 0 || nf < 0 || nv > (long long)len / 6 + 1 || nf > (long long)len / 8 + 1)
        return ts_fail(err, TS_EINPUT, "%s: line %ld: counts %lld vertices / %lld faces cannot fit in a %zu-byte file", name, c.line, nv, nf, len);
    int32_t *poly = malloc(MAX_POLY * sizeof *poly);
    if (!poly) return ts_fail(err, TS_EINTERNAL, "out of memory");
    int rc = TS_OK;
    long long got_v = 0, got_f = 0;
    while (rc == TS_OK && (got_v < nv || got_f < nf) && next_line(&c, line, sizeof line, &too_long)) {
        const char *s = line;
        while (isspace((unsigned char)*s)) s++;
        if (!*s || *s == '#') continue;
        if (got_v < nv) {
            double x, y, z;
            if (parse_double(&s, &x) || parse_double(&s, &y) || parse_double(&s, &z))
                rc = ts_fail(err, TS_EINPUT, "%s: line %ld: a vertex needs three numbers", name, c.line);
            else rc = add_vertex(m, x, y, z, name, "line", c.line, err);
            got_v++;
            continue;
        }
        long long k;
        if (parse_long(&s, &k) || k < 3 || k > MAX_POLY) {
            rc = ts_fail(err, TS_EINPUT, "%s: line %ld: a face needs a vertex count of at least 3", name, c.line);
            break;
        }
        for (long long j = 0; j < k; j++) {
            long long idx;
            if (parse_long(&s, &idx)) { rc = ts_fail(err, TS_EINPUT, "%s: line %ld: face has fewer than %lld indices", name, c.line, k); break; }
            if (idx < 0 || idx >= nv) { rc = ts_fail(err, TS_EINPUT, "%s: line %ld: face index %lld out of range (%lld vertices)", name, c.line, idx, nv); break; }
            poly[j] = (int32_t)idx;
        }
        if (!rc) rc = add_polygon(m, poly, (size_t)k, name, err);
        got_f++;
    }
    free(poly);
    if (!rc && (got_v < nv || got_f < nf))
        rc = ts_fail(err, TS_EINPUT, "%s: truncated: %lld of %lld vertices and %lld of %lld faces", name, got_v, nv, got_f, nf);
    return rc;
}

/* ------------------------------------------------------------------- PLY */

typedef enum { PT_NONE, PT_I8, PT_U8, PT_I16, PT_U16, PT_I32, PT_U32, PT_F32, PT_F64 } ply_type;

typedef struct {
    char name[64];
    ply_type type, count_type; /* count_type != PT_NONE: a list */
} ply_prop;

typedef struct {
    char name[64];
    long long count;
    ply_prop props[32];
    int nprops;
} ply_elem;

static ply_type ply_type_of(const char *s) {
    static const struct { const char *n; ply_type t; } map[] = {
        {"char", PT_I8}, {"int8", PT_I8}, {"uchar", PT_U8}, {"uint8", PT_U8}, {"short", PT_I16}, {"int16", PT_I16},
        {"ushort", PT_U16}, {"uint16", PT_U16}, {"int", PT_I32}, {"int32", PT_I32}, {"uint", PT_U32}, {"uint32", PT_U32},
        {"float", PT_F32}, {"float32", PT_F32}, {"double", PT_F64}, {"float64", PT_F64}};
    for (size_t i = 0; i < sizeof map / sizeof *map; i++)
        if (!strcmp(s, map[i].n)) return map[i].t;
    return PT_NONE;
}

static size_t ply_size(ply_type t) {
    static const size_t sz[] = {0, 1, 1, 2, 2, 4, 4, 4, 8};
    return sz[t];
}

/* Reads one binary value; returns 0 on success. */
static int ply_bin(const unsigned char **p, const unsigned char *end, ply_type t, int big, double *out) {
    size_t n = ply_size(t);
    if ((size_t)(end - *p) < n) return -1;
    unsigned char b[8];
    for (size_t i = 0; i < n; i++) b[i] = big ? (*p)[n - 1 - i] : (*p)[i];
    *p += n;
    switch (t) {
    case PT_I8: *out = (int8_t)b[0]; break;
    case PT_U8: *out = b[0]; break;
    case PT_I16: { int16_t v; memcpy(&v, b, 2); *out = v; break; }
    case PT_U16: { uint16_t v; memcpy(&v, b, 2); *out = v; break; }
    case PT_I32: { int32_t v; memcpy(&v, b, 4); *out = v; break; }
    case PT_U32: { uint32_t v; memcpy(&v, b, 4); *out = v; break; }
    case PT_F32: { float v; memcpy(&v, b, 4); *out = v; break; }
    case PT_F64: { double v; memcpy(&v, b, 8); *out = v; break; }
    default: return -1;
    }
    return 0;
}

static int read_ply(mesh *m, const char *name, const char *data, size_t len, ts_err *err) {
    text_cursor c = {data, data + len, 0};
    char line[1024];
    int too_long, fmt = -1; /* 0 ascii, 1 binary LE, 2 binary BE */
    ply_elem elems[16];
    int nelems = 0, ended = 0;
    if (len < 4 || memcmp(data, "ply", 3) || (data[3] != '\n' && data[3] != '\r'))
        return ts_fail(err, TS_EINPUT, "%s: not a PLY file (wrong magic)", name);
    next_line(&c, line, sizeof line, &too_long);
    while (next_line(&c, line, sizeof line, &too_long)) {
        char w1[64] = "", w2[64] = "", w3[64] = "", w4[64] = "", w5[64] = "";
        int nw = sscanf(line, "%63s %63s %63s %63s %63s", w1, w2, w3, w4, w5);
        if (nw <= 0 || !strcmp(w1, "comment") || !strcmp(w1, "obj_info")) continue;
        if (!strcmp(w1, "end_header")) { ended = 1; break; }
        if (!strcmp(w1, "format")) {
            if (!strcmp(w2, "ascii")) fmt = 0;
            else if (!strcmp(w2, "binary_little_endian")) fmt = 1;
            else if (!strcmp(w2, "binary_big_endian")) fmt = 2;
            else return ts_fail(err, TS_EINPUT, "%s: line %ld: unknown format '%s'", name, c.line, w2);
        } else if (!strcmp(w1, "element")) {
            if (nelems >= 16) return ts_fail(err, TS_EINPUT, "%s: line %ld: too many elements", name, c.line);
            ply_elem *e = &elems[nelems++];
            memset(e, 0, sizeof *e);
            snprintf(e->name, sizeof e->name, "%s", w2);
            char *end;
            errno = 0;
            e->count = strtoll(w3, &end, 10);
            if (nw < 3 || *end || errno || e->count < 0) return ts_fail(err, TS_EINPUT, "%s: line %ld: bad element count '%s'", name, c.line, w3);
        } else if (!strcmp(w1, "property")) {
            if (!nelems) return ts_fail(err, TS_EINPUT, "%s: line %ld: property before any element", name, c.line);
            ply_elem *e = &elems[nelems - 1];
            if (e->nprops >= 32) return ts_fail(err, TS_EINPUT, "%s: line %ld: too many properties", name, c.line);
            ply_prop *p = &e->props[e->nprops++];
            if (!strcmp(w2, "list")) {
                p->count_type = ply_type_of(w3);
                p->type = ply_type_of(w4);
                snprintf(p->name, sizeof p->name, "%s", w5);
                if (nw < 5 || p->count_type == PT_NONE || p->count_type == PT_F32 || p->count_type == PT_F64 || p->type == PT_NONE)
                    return ts_fail(err, TS_EINPUT, "%s: line %ld: bad list property", name, c.line);
            } else {
                p->type = ply_type_of(w2);
                snprintf(p->name, sizeof p->name, "%s", w3);
                if (nw < 3 || p->type == PT_NONE) return ts_fail(err, TS_EINPUT, "%s: line %ld: unknown property type '%s'", name, c.line, w2);
            }
        } else {
            return ts_fail(err, TS_EINPUT, "%s: line %ld: unexpected header line '%.40s'", name, c.line, line);
        }
    }
    if (!ended) return ts_fail(err, TS_EINPUT, "%s: no end_header", name);
    if (fmt < 0) return ts_fail(err, TS_EINPUT, "%s: no format line", name);
    size_t body = (size_t)(c.end - c.p);
    /* counts must fit the rest of the file: at least 1 byte (ASCII: 2) per value */
    for (int i = 0; i < nelems; i++) {
        long long min = 0;
        for (int k = 0; k < elems[i].nprops; k++)
            min += elems[i].props[k].count_type ? (long long)ply_size(elems[i].props[k].count_type) : (long long)ply_size(elems[i].props[k].type);
        if (fmt == 0) min = elems[i].nprops ? elems[i].nprops * 2 : 1; /* every ASCII item is a line */
        if (min > 0 && elems[i].count > (long long)body / min + 1)
            return ts_fail(err, TS_EINPUT, "%s: element %s claims %lld items, more than the %zu-byte body can hold", name, elems[i].name, elems[i].count, body);
    }
    int32_t *poly = malloc(MAX_POLY * sizeof *poly);
    if (!poly) return ts_fail(err, TS_EINTERNAL, "out of memory");
    const unsigned char *bp = (const unsigned char *)c.p, *be = (const unsigned char *)c.end;
    int rc = TS_OK;
    long long nv_total = 0;
    for (int i = 0; i < nelems && !rc; i++) {
        ply_elem *e = &elems[i];
        int is_v = !strcmp(e->name, "vertex"), is_f = !strcmp(e->name, "face");
        int ix = -1, iy = -1, iz = -1, ii = -1;
        for (int k = 0; k < e->nprops; k++) {
            if (!strcmp(e->props[k].name, "x")) ix = k;
            if (!strcmp(e->props[k].name, "y")) iy = k;
            if (!strcmp(e->props[k].name, "z")) iz = k;
            if (e->props[k].count_type && (!strcmp(e->props[k].name, "vertex_indices") || !strcmp(e->props[k].name, "vertex_index"))) ii = k;
        }
        if (is_v && (ix < 0 || iy < 0 || iz < 0)) { rc = ts_fail(err, TS_EINPUT, "%s: vertex element lacks x, y or z", name); break; }
        if (is_f && ii < 0) { rc = ts_fail(err, TS_EINPUT, "%s: face element lacks vertex_indices", name); break; }
        if (is_v) nv_total = e->count;
        if (e->nprops == 0 && fmt != 0) continue; /* binary items without properties occupy no bytes */
        for (long long item = 0; item < e->count && !rc; item++) {
            double xyz[3] = {0, 0, 0};
            size_t n = 0;
            char tline[65536];
            const char *s = NULL;
            if (fmt == 0) {
                if (!next_line(&c, tline, sizeof tline, &too_long)) { rc = ts_fail(err, TS_EINPUT, "%s: truncated in element %s item %lld", name, e->name, item); break; }
                s = tline;
            }
            for (int k = 0; k < e->nprops && !rc; k++) {
                ply_prop *p = &e->props[k];
                double v;
                long long cnt = 1;
                if (p->count_type) {
                    double cv;
                    if (fmt == 0 ? parse_double(&s, &cv) : ply_bin(&bp, be, p->count_type, fmt == 2, &cv)) goto trunc;
                    cnt = (long long)cv;
                    if (cnt < 0 || cnt > MAX_POLY) { rc = ts_fail(err, TS_EINPUT, "%s: %s %lld: list length %lld", name, e->name, item, cnt); break; }
                }
                for (long long j = 0; j < cnt; j++) {
                    if (fmt == 0 ? parse_double(&s, &v) : ply_bin(&bp, be, p->type, fmt == 2, &v)) goto trunc;
                    if (k == ix) xyz[0] = v;
                    if (k == iy) xyz[1] = v;
                    if (k == iz) xyz[2] = v;
                    if (k == ii && is_f) {
                        if (v < 0 || v >= (double)nv_total || v != floor(v)) {
                            rc = ts_fail(err, TS_EINPUT, "%s: face %lld: vertex index %.0f out of range (%lld vertices)", name, item, v, nv_total);
                            break;
                        }
                        poly[n++] = (int32_t)v;
                    }
                }
                continue;
            trunc:
                rc = fmt == 0 ? ts_fail(err, TS_EINPUT, "%s: line %ld: element %s item %lld has too few values", name, c.line, e->name, item)
                              : ts_fail(err, TS_EINPUT, "%s: byte offset %zu: truncated in element %s item %lld", name,
                                        (size_t)((const char *)bp - data), e->name, item);
            }
            if (rc) break;
            if (is_v) rc = add_vertex(m, xyz[0], xyz[1], xyz[2], name, "vertex", (long)item, err);
            if (is_f) {
                if (n < 3) { rc = ts_fail(err, TS_EINPUT, "%s: face %lld has %zu vertices, needs at least 3", name, item, n); break; }
                rc = add_polygon(m, poly, n, name, err);
            }
        }
    }
    free(poly);
    return rc;
}

/* ------------------------------------------------------------------- STL */

static int read_stl(mesh *m, const char *name, const char *data, size_t len, ts_err *err) {
    int binary = 1;
    if (len >= 84) {
        uint32_t n;
        memcpy(&n, data + 80, 4);
        if ((uint64_t)84 + 50ull * n == len) {
            for (uint32_t t = 0; t < n; t++) {
                const char *p = data + 84 + 50ull * t + 12;
                int32_t id[3];
                for (int k = 0; k < 3; k++) {
                    float xyz[3];
                    memcpy(xyz, p + 12 * k, 12);
                    int rc = add_vertex(m, xyz[0], xyz[1], xyz[2], name, "triangle", (long)t, err);
                    if (rc) return rc;
                    id[k] = (int32_t)m->nv - 1;
                }
                mesh_tri(m, id[0], id[1], id[2]);
            }
            return m->oom ? ts_fail(err, TS_EINTERNAL, "out of memory") : TS_OK;
        }
    }
    if (len >= 5 && !strncmp(data, "solid", 5)) binary = 0;
    if (binary) return ts_fail(err, TS_EINPUT, "%s: not an STL file (binary size does not match its triangle count, no 'solid' header)", name);
    text_cursor c = {data, data + len, 0};
    char line[4096];
    int too_long, nvert = 0;
    int32_t id[3];
    while (next_line(&c, line, sizeof line, &too_long)) {
        const char *s = line;
        while (isspace((unsigned char)*s)) s++;
        if (!strncmp(s, "vertex", 6)) {
            s += 6;
            double x, y, z;
            if (parse_double(&s, &x) || parse_double(&s, &y) || parse_double(&s, &z))
                return ts_fail(err, TS_EINPUT, "%s: line %ld: a vertex needs three numbers", name, c.line);
            if (nvert >= 3) return ts_fail(err, TS_EINPUT, "%s: line %ld: more than 3 vertices in a facet", name, c.line);
            int rc = add_vertex(m, x, y, z, name, "line", c.line, err);
            if (rc) return rc;
            id[nvert++] = (int32_t)m->nv - 1;
        } else if (!strncmp(s, "endloop", 7)) {
            if (nvert != 3) return ts_fail(err, TS_EINPUT, "%s: line %ld: a facet needs 3 vertices, it has %d", name, c.line, nvert);
            mesh_tri(m, id[0], id[1], id[2]);
            nvert = 0;
        }
    }
    if (nvert) return ts_fail(err, TS_EINPUT, "%s: truncated inside a facet", name);
    return m->oom ? ts_fail(err, TS_EINTERNAL, "out of memory") : TS_OK;
}

/* ------------------------------------------------------------------- entry */

int mesh_read_mem(mesh *m, mesh_format fmt, const char *name, const char *data, size_t len, ts_err *err) {
    mesh_init(m);
    int rc;
    switch (fmt) {
    case MESH_FMT_OBJ: rc = read_obj(m, name, data, len, err); break;
    case MESH_FMT_OFF: rc = read_off(m, name, data, len, err); break;
    case MESH_FMT_PLY: rc = read_ply(m, name, data, len, err); break;
    case MESH_FMT_STL: rc = read_stl(m, name, data, len, err); break;
    default: rc = ts_fail(err, TS_EINPUT, "%s: unknown mesh format (expected .obj, .off, .ply or .stl)", name);
    }
    if (!rc && (m->nv == 0 || m->nf == 0)) rc = ts_fail(err, TS_EINPUT, "%s: no %s", name, m->nv ? "faces" : "vertices");
    if (rc) mesh_free(m);
    return rc;
}

int mesh_read(mesh *m, const char *path, ts_err *err) {
    mesh_init(m);
    mesh_format fmt = mesh_format_of(path);
    if (fmt == MESH_FMT_UNKNOWN) return ts_fail(err, TS_EINPUT, "%s: unknown mesh format (expected .obj, .off, .ply or .stl)", path);
    char *data;
    size_t len;
    int rc = fs_read_all(path, MAX_MESH_FILE, &data, &len, err);
    if (rc) return rc;
    rc = mesh_read_mem(m, fmt, path, data, len, err);
    free(data);
    return rc;
}

int mesh_read_ply(mesh *m, const char *path, ts_err *err) {
    mesh_init(m);
    char *data;
    size_t len;
    int rc = fs_read_all(path, MAX_MESH_FILE, &data, &len, err);
    if (rc) return rc;
    rc = mesh_read_mem(m, MESH_FMT_PLY, path, data, len, err);
    free(data);
    return rc;
}

int mesh_write_obj(const mesh *m, const char *path, ts_err *err) {
    fs_atomic a;
    int rc = fs_atomic_open(&a, path, err);
    if (rc) return rc;
    fprintf(a.f, "# trishift mesh: %zu vertices, %zu triangles\n", m->nv, m->nf);
    for (size_t i = 0; i < m->nv; i++) fprintf(a.f, "v %.9g %.9g %.9g\n", m->v[3 * i], m->v[3 * i + 1], m->v[3 * i + 2]);
    for (size_t t = 0; t < m->nf; t++) fprintf(a.f, "f %d %d %d\n", m->f[3 * t] + 1, m->f[3 * t + 1] + 1, m->f[3 * t + 2] + 1);
    return fs_atomic_commit(&a, err);
}
