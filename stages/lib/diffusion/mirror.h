/* mirror.h — the diffusion model's prediction made exactly left-right
 * symmetric at sampling time.
 *
 * out = (u(x) + M u(M x)) / 2, M the triplane mirror x -> -x
 * (triplane_mirror_x). The chairs' distribution is mirror-invariant (train's
 * `mirror` augmentation teaches the model so, approximately), so the exact
 * denoiser is equivariant, M u*(M x) = u*(x); the average is the model's
 * projection onto equivariant functions: it is exactly equivariant, and for
 * inputs drawn mirror-invariantly its squared error against u* is at most
 * the model's own (the error of an average is at most the average error).
 * What it costs is a forward of 2B triplanes instead of B. */
#ifndef TS_DIFFUSION_MIRROR_H
#define TS_DIFFUSION_MIRROR_H

#include <stddef.h>

#include "nn/unet.h"

/* Floats of the work buffer for B triplanes of R x R through u. */
size_t dd_mirror_work_size(const unet *u, int B, int R);
/* out[B][3][C][R][R] = (u(x, t) + M u(M x, t)) / 2 for the triplanes x[B]
 * at timesteps t[B] (C from u's config); u reserved for 2B triplanes.
 * Returns 0, or -1 when the forward runs out of memory. */
int dd_mirror_averaged_forward(unet *u, const float *x, int B, int R, const float *t, float *out, float *work);

#endif
