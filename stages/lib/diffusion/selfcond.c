#include "diffusion/selfcond.h"

#include <stdlib.h>
#include <string.h>

void dd_selfcond_concat(float *in, const float *x, const float *est, int images, size_t len) {
    for (int i = 0; i < images; i++) {
        memcpy(in + 2 * (size_t)i * len, x + (size_t)i * len, len * sizeof *in);
        if (est) memcpy(in + (2 * (size_t)i + 1) * len, est + (size_t)i * len, len * sizeof *in);
        else memset(in + (2 * (size_t)i + 1) * len, 0, len * sizeof *in);
    }
}

int dd_selfcond_init(dd_selfcond *s, int B, size_t per, int images_per) {
    memset(s, 0, sizeof *s);
    s->per = per, s->images_per = images_per;
    s->in = malloc(2 * (size_t)B * per * sizeof(float));
    s->held = calloc((size_t)B * per, sizeof(float));
    s->latest = calloc((size_t)B * per, sizeof(float));
    if (!s->in || !s->held || !s->latest) { dd_selfcond_free(s); return -1; }
    dd_selfcond_reset(s);
    return 0;
}

void dd_selfcond_free(dd_selfcond *s) {
    free(s->in), free(s->held), free(s->latest);
    s->in = s->held = s->latest = NULL;
}

void dd_selfcond_reset(dd_selfcond *s) { s->t_latest = s->t_held = -1, s->has_held = 0; }

const float *dd_selfcond_input(dd_selfcond *s, const float *x, int B, int t) {
    if (t != s->t_held) { /* a new step: it reads what the step before made */
        s->has_held = s->t_latest >= 0;
        if (s->has_held) memcpy(s->held, s->latest, (size_t)B * s->per * sizeof *s->held);
        s->t_held = t;
    }
    dd_selfcond_concat(s->in, x, s->has_held ? s->held : NULL, B * s->images_per, s->per / (size_t)s->images_per);
    return s->in;
}

void dd_selfcond_record(dd_selfcond *s, const float *x0_hat, int B, int t) {
    memcpy(s->latest, x0_hat, (size_t)B * s->per * sizeof *s->latest);
    s->t_latest = t;
}
