#include "furniture.h"

#include <math.h>

/* Chair <-> table: the table's top is the seat enlarged, its top surface
 * higher; legs keep their style (a sled becomes a trestle). */
#define SEAT_TO_TOP_SIZE 1.6
#define SEAT_TO_TOP_HEIGHT 1.7

/* Height of a table's top over its longest top side. */
static const double TALL_RATIO[2] = {0.85, 1.5};
static const double SHORT_RATIO[2] = {0.25, 0.5};

const char *domain_name(furniture_domain d) {
    static const char *names[] = {"armchair", "armless_chair", "table_tall", "table_short"};
    return names[d];
}

int domain_is_chair(furniture_domain d) { return d == DOM_ARMCHAIR || d == DOM_ARMLESS; }

furniture_domain domain_counterpart(furniture_domain d) {
    switch (d) {
    case DOM_ARMCHAIR: return DOM_ARMLESS;
    case DOM_ARMLESS: return DOM_ARMCHAIR;
    case DOM_TABLE_TALL: return DOM_TABLE_SHORT;
    default: return DOM_TABLE_TALL;
    }
}

static double table_height(const furniture *f, furniture_domain d) {
    const double *r = d == DOM_TABLE_TALL ? TALL_RATIO : SHORT_RATIO;
    double side = f->w > f->d ? f->w : f->d;
    return side * (r[0] + (r[1] - r[0]) * f->u_height);
}

void furniture_draw(furniture *f, furniture_domain d, ts_rng *r) {
    /* The same draws in the same order for every domain, so that the stream
     * position never depends on the domain; the domain then picks sizes. */
    f->top_style = rng_int(r, 0, 1);
    double cw = rng_range(r, 0.40, 0.60), cd = rng_range(r, 0.40, 0.55), ct = rng_range(r, 0.03, 0.08);
    double ch = rng_range(r, 0.38, 0.50);
    double tw = rng_range(r, 0.60, 1.40), tdr = rng_range(r, 0.50, 1.00), tt = rng_range(r, 0.02, 0.06);
    f->leg_style = rng_int(r, 0, 2);
    f->leg_round = rng_int(r, 0, 1);
    f->star_arms = rng_int(r, 4, 5);
    double lr = rng_range(r, 0.015, 0.03), inset = rng_range(r, 0.0, 0.04);
    f->back_style = rng_int(r, 0, 2);
    f->slats = rng_int(r, 3, 6);
    f->back_h = rng_range(r, 0.30, 0.55);
    f->back_t = rng_range(r, 0.02, 0.05);
    f->back_tilt = rng_range(r, 0.0, 12.0) * M_PI / 180.0;
    f->arm_style = rng_int(r, ARMS_POST, ARMS_FLOATING);
    f->arm_h = rng_range(r, 0.18, 0.28);
    f->arm_w = rng_range(r, 0.04, 0.08);
    f->u_height = rng_uniform(r);
    if (domain_is_chair(d)) {
        f->w = cw; f->d = cd; f->t = ct; f->h = ch;
        f->leg_r = lr; f->inset = inset;
        if (d == DOM_ARMLESS) f->arm_style = ARMS_NONE;
    } else {
        f->w = tw;
        f->d = f->top_style == TOP_ROUND ? tw : tw * tdr;
        f->t = tt;
        f->leg_r = lr * 1.5; f->inset = inset * 2;
        f->arm_style = ARMS_NONE;
        f->h = table_height(f, d);
    }
}

void furniture_to_domain(const furniture *src, furniture_domain from, furniture_domain to, furniture *dst) {
    *dst = *src;
    int fc = domain_is_chair(from), tc = domain_is_chair(to);
    if (fc && !tc) {
        dst->w = src->w * SEAT_TO_TOP_SIZE;
        dst->d = src->d * SEAT_TO_TOP_SIZE;
        if (dst->top_style == TOP_ROUND) dst->d = dst->w;
        dst->h = src->h * SEAT_TO_TOP_HEIGHT;
        dst->leg_r = src->leg_r * 1.5;
        dst->inset = src->inset * 2;
    } else if (!fc && tc) {
        dst->w = src->w / SEAT_TO_TOP_SIZE;
        dst->d = src->d / SEAT_TO_TOP_SIZE;
        dst->h = src->h / SEAT_TO_TOP_HEIGHT;
        dst->leg_r = src->leg_r / 1.5;
        dst->inset = src->inset / 2;
    } else if (!fc && !tc) {
        dst->h = table_height(src, to);
    }
    if (to == DOM_ARMLESS || !tc) dst->arm_style = ARMS_NONE;
    else if (to == DOM_ARMCHAIR && dst->arm_style == ARMS_NONE) dst->arm_style = ARMS_POST;
}

/* A slanted box: from bottom centre b, going up by height hgt and back (−z)
 * by hgt·tan(tilt); half width hw across x, thickness th. */
static void slanted_box(mesh *m, const double b[3], double hgt, double tilt, double hw, double th) {
    double up[3] = {0, cos(tilt), -sin(tilt)};
    double half = 0.5 * hgt / cos(tilt);
    /* thickness runs perpendicular to `up` in the yz plane */
    frame3 fr = {{b[0] + up[0] * half, b[1] + up[1] * half, b[2] + up[2] * half},
                 {hw, 0, 0},
                 {up[0] * half, up[1] * half, up[2] * half},
                 {0, 0.5 * th * sin(tilt), 0.5 * th * cos(tilt)}};
    mesh_box_frame(m, &fr);
}

static void leg(mesh *m, const furniture *f, double x, double z, double y0, double y1, int seg) {
    if (f->leg_round) {
        double p0[3] = {x, y0, z}, p1[3] = {x, y1, z};
        mesh_cylinder(m, p0, p1, f->leg_r, seg);
    } else {
        mesh_box(m, x, 0.5 * (y0 + y1), z, f->leg_r, 0.5 * (y1 - y0), f->leg_r);
    }
}

static void build_legs(const furniture *f, int is_chair, int seg, mesh *m) {
    double under = f->h - f->t;            /* underside of seat/top */
    double reach = under + 0.5 * f->t;     /* legs overlap into it */
    double lx = 0.5 * f->w - f->inset - f->leg_r, lz = 0.5 * f->d - f->inset - f->leg_r;
    if (f->top_style == TOP_ROUND && !is_chair) { lx *= 0.70710678; lz *= 0.70710678; }
    if (f->leg_style == LEGS_FOUR) {
        for (int sx = -1; sx <= 1; sx += 2)
            for (int sz = -1; sz <= 1; sz += 2) leg(m, f, sx * lx, sz * lz, 0.0, reach, seg);
        return;
    }
    if (f->leg_style == LEGS_PEDESTAL) {
        double pr = is_chair ? 0.03 : 0.05 + 0.5 * f->leg_r;
        double base_y = is_chair ? 0.06 : 0.03;
        double c0[3] = {0, base_y, 0}, c1[3] = {0, reach, 0};
        mesh_cylinder(m, c0, c1, pr, seg);
        double spread = 0.45 * (f->w < f->d ? f->w : f->d);
        if (is_chair) {
            for (int i = 0; i < f->star_arms; i++) {
                double a = 2 * M_PI * (i + 0.5) / f->star_arms;
                double tip[3] = {spread * sin(a), 0.035, spread * cos(a)}, hub[3] = {0, 0.07, 0};
                mesh_beam(m, hub, tip, 0.035, 0.03);
                double f0[3] = {tip[0], 0.0, tip[2]}, f1[3] = {tip[0], 0.045, tip[2]};
                mesh_cylinder(m, f0, f1, 0.018, seg);
            }
        } else {
            double d0[3] = {0, 0, 0}, d1[3] = {0, base_y + 0.01, 0};
            mesh_cylinder(m, d0, d1, 0.7 * spread, seg);
        }
        return;
    }
    /* sled (chairs) / trestle (tables): a frame on each side along z */
    double th = 2 * f->leg_r;
    for (int sx = -1; sx <= 1; sx += 2) {
        double x = sx * lx;
        mesh_box(m, x, 0.5 * th, 0, 0.5 * th, 0.5 * th, 0.5 * f->d * (is_chair ? 1.0 : 0.85));
        if (is_chair) {
            for (int sz = -1; sz <= 1; sz += 2) {
                double p0[3] = {x, 0.0, sz * lz}, p1[3] = {x, reach, sz * (lz - 0.02)};
                mesh_beam(m, p0, p1, th, th);
            }
        } else {
            mesh_box(m, x, 0.5 * reach, 0, 0.5 * th, 0.5 * reach, 0.3 * f->d);
        }
    }
    if (!is_chair) mesh_box(m, 0, 0.3 * f->h, 0, lx, 0.5 * th, 0.5 * th);
}

static void build_back(const furniture *f, int seg, mesh *m) {
    (void)seg;
    double y0 = f->h - 0.5 * f->t, hgt = f->back_h + 0.5 * f->t;
    double z0 = -0.5 * f->d + 0.5 * f->back_t;
    double hw = 0.5 * f->w;
    if (f->back_style == BACK_SOLID) {
        double b[3] = {0, y0, z0};
        slanted_box(m, b, hgt, f->back_tilt, hw, f->back_t);
        return;
    }
    double pw = 0.5 * fmax(0.035, 1.2 * f->back_t); /* post half width */
    for (int sx = -1; sx <= 1; sx += 2) {
        double b[3] = {sx * (hw - pw), y0, z0};
        slanted_box(m, b, hgt, f->back_tilt, pw, f->back_t);
    }
    double rail = 0.06, slope = tan(f->back_tilt);
    /* top rail */
    double yt = y0 + hgt - rail;
    double bt[3] = {0, yt, z0 - (yt - y0) * slope};
    slanted_box(m, bt, rail, f->back_tilt, hw, f->back_t);
    if (f->back_style == BACK_FRAME) {
        double ym = y0 + 0.45 * hgt;
        double bm[3] = {0, ym, z0 - (ym - y0) * slope};
        slanted_box(m, bm, 0.5 * rail, f->back_tilt, hw, f->back_t);
        return;
    }
    for (int i = 0; i < f->slats; i++) {
        double x = -hw + 2 * pw + (2 * hw - 4 * pw) * (i + 0.5) / f->slats;
        double b[3] = {x, y0, z0};
        slanted_box(m, b, hgt - 0.5 * rail, f->back_tilt, 0.3 * pw, 0.6 * f->back_t);
    }
}

static void build_arms(const furniture *f, int seg, mesh *m) {
    (void)seg;
    double top = f->h + f->arm_h, pt = 0.03; /* plank thickness */
    double aw = f->arm_w, hw = 0.5 * f->w;
    double zback = -0.5 * f->d - f->arm_h * tan(f->back_tilt) + 0.5 * f->back_t;
    for (int sx = -1; sx <= 1; sx += 2) {
        double x = sx * (hw - 0.5 * aw + 0.01);
        if (f->arm_style == ARMS_PANEL) {
            double y0 = f->h - f->t, zf = 0.45 * f->d;
            mesh_box(m, x, 0.5 * (y0 + top), 0.5 * (zback + zf), 0.5 * aw, 0.5 * (top - y0), 0.5 * (zf - zback));
            continue;
        }
        double zf = f->arm_style == ARMS_FLOATING ? 0.3 * f->d : 0.5 * f->d;
        mesh_box(m, x, top - 0.5 * pt, 0.5 * (zback + zf), 0.5 * aw, 0.5 * pt, 0.5 * (zf - zback));
        if (f->arm_style == ARMS_POST) {
            double zp = zf - 0.5 * aw - 0.02;
            mesh_box(m, x, 0.5 * (f->h - 0.5 * f->t + top), zp, 0.35 * aw, 0.5 * (top - f->h + 0.5 * f->t), 0.35 * aw);
        }
    }
}

void furniture_build(const furniture *f, furniture_domain d, int seg, mesh *m) {
    int chair = domain_is_chair(d);
    double y0 = f->h - f->t;
    if (chair ? f->top_style == SEAT_ROUNDED : 0)
        mesh_rounded_slab(m, 0, 0, 0.5 * f->w, 0.5 * f->d, 0.25 * fmin(f->w, f->d), y0, f->h, seg / 4);
    else if (!chair && f->top_style == TOP_ROUND) {
        double p0[3] = {0, y0, 0}, p1[3] = {0, f->h, 0};
        mesh_cylinder(m, p0, p1, 0.5 * f->w, seg * 2);
    } else
        mesh_box(m, 0, y0 + 0.5 * f->t, 0, 0.5 * f->w, 0.5 * f->t, 0.5 * f->d);
    build_legs(f, chair, seg, m);
    if (chair) {
        build_back(f, seg, m);
        if (d == DOM_ARMCHAIR && f->arm_style != ARMS_NONE) build_arms(f, seg, m);
    }
}
