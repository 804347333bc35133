/* furniture.h — the generating parameters of one procedural furniture
 * shape and how a domain turns them into parts.
 *
 * Every shape draws the same full parameter set from its own RNG stream, so
 * a shape can be built in its own domain or in its counterpart's: an
 * armchair without its armrests, a tall table made short, a chair's seat
 * and legs as a table. Units before normalisation are metres, floor at y=0,
 * front towards +Z. */
#ifndef TS_FURNITURE_H
#define TS_FURNITURE_H

#include "core/rng.h"
#include "geom/mesh.h"

typedef enum { DOM_ARMCHAIR, DOM_ARMLESS, DOM_TABLE_TALL, DOM_TABLE_SHORT, DOM_COUNT } furniture_domain;

enum { SEAT_BOX, SEAT_ROUNDED };
enum { TOP_RECT, TOP_ROUND };
enum { LEGS_FOUR, LEGS_PEDESTAL, LEGS_SLED }; /* sled on chairs = trestle on tables */
enum { BACK_SOLID, BACK_SLATS, BACK_FRAME };
enum { ARMS_NONE, ARMS_POST, ARMS_PANEL, ARMS_FLOATING };

typedef struct {
    /* seat (chairs) or top (tables) */
    int top_style;
    double w, d, t, h;          /* width x, depth z, thickness, height of the top surface */
    /* legs */
    int leg_style, leg_round, star_arms;
    double leg_r, inset;
    /* backrest (chairs) */
    int back_style, slats;
    double back_h, back_t, back_tilt; /* tilt in radians, leaning back */
    /* armrests (armchairs) */
    int arm_style;
    double arm_h, arm_w;
    /* where in its domain's height distribution a table sits, in [0, 1) */
    double u_height;
} furniture;

const char *domain_name(furniture_domain d);
int domain_is_chair(furniture_domain d);
/* The domain whose feature differs: armchair <-> armless, tall <-> short. */
furniture_domain domain_counterpart(furniture_domain d);

/* Draws the parameters of a shape native to domain d. */
void furniture_draw(furniture *f, furniture_domain d, ts_rng *r);
/* The same shape moved to another domain (arms added or removed, height
 * changed, seat <-> top), following the mapping in furniture.c. */
void furniture_to_domain(const furniture *src, furniture_domain from, furniture_domain to, furniture *dst);
/* Appends the parts; `seg` sides for round parts. */
void furniture_build(const furniture *f, furniture_domain d, int seg, mesh *m);

#endif
