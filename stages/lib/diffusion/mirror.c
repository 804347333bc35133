#include "diffusion/mirror.h"

#include <string.h>

#include "nn/triplane.h"

static int planes_of(const unet *u) { return u->cfg.cross ? 3 : 1; }
/* channels per plane: cross-plane images are planes of C, concat ones 3C */
static int channels_of(const unet *u) { return u->cfg.in_channels * planes_of(u) / 3; }

size_t dd_mirror_work_size(const unet *u, int B, int R) { return 2 * (size_t)B * 3 * channels_of(u) * R * R + 2 * (size_t)B; }

int dd_mirror_averaged_forward(unet *u, const float *x, int B, int R, const float *t, float *out, float *work) {
    int C = channels_of(u);
    size_t per = 3 * (size_t)C * R * R, n = (size_t)B * per;
    float *both = work, *tt = work + 2 * n; /* [x ; M x] and their timesteps */
    memcpy(both, x, n * sizeof *both);
    for (int b = 0; b < B; b++) triplane_mirror_x(both + n + (size_t)b * per, x + (size_t)b * per, C, R);
    memcpy(tt, t, (size_t)B * sizeof *tt);
    memcpy(tt + B, t, (size_t)B * sizeof *tt);
    t4 in = {both, 2 * B * planes_of(u), u->cfg.in_channels, R, R};
    t4 y = unet_forward(u, in, tt, NULL);
    if (!y.d) return -1;
    /* both's first half is free now: M u(M x) goes there, then the average into out */
    for (int b = 0; b < B; b++) triplane_mirror_x(both + (size_t)b * per, y.d + n + (size_t)b * per, C, R);
    for (size_t i = 0; i < n; i++) out[i] = 0.5f * (y.d[i] + both[i]);
    return 0;
}
