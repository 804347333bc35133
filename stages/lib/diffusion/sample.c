#include "diffusion/sample.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int dd_sampler_timesteps(const dd_sampler *s, int from, int *out) {
    if (from < 0) return 0;
    if (s->sampler == DD_SAMPLER_DDIM) return dd_spaced_timesteps(from, s->ddim_steps, out);
    for (int i = 0; i <= from; i++) out[i] = from - i;
    return from + 1;
}

int dd_sample(const dd_sampler *s, float *x, int B, size_t per, int from, ts_rng *rngs, ts_err *err) {
    size_t n = (size_t)B * per;
    int *ts = malloc(((size_t)from + 2) * sizeof *ts);
    float *eps = malloc(n * sizeof *eps), *g = s->guide ? malloc(n * sizeof *g) : NULL, *out = malloc(n * sizeof *out);
    int rc = TS_OK;
    if (!ts || !eps || !out || (s->guide && !g)) rc = ts_fail(err, TS_EINTERNAL, "out of memory sampling %d triplanes", B);
    int nt = rc ? 0 : dd_sampler_timesteps(s, from, ts);
    const dd_schedule *sc = s->sched;
    for (int k = 0; k < nt && !rc; k++) {
        int t = ts[k], t_prev = k + 1 < nt ? ts[k + 1] : -1, active = 0;
        if (s->guide && (rc = s->guide(s->ctx, x, B, t, g, &active, err))) break;
        if (active && s->guidance_form == DD_GUIDE_PAPER)
            for (size_t i = 0; i < n; i++) x[i] -= g[i];
        if ((rc = s->eps(s->ctx, x, B, t, eps, err))) break;
        int shifted = active && s->guidance_form == DD_GUIDE_VARIANCE;
        if (s->sampler == DD_SAMPLER_DDIM) {
            /* condition_score: eps - sqrt(1 - abar) grad log p, with grad log p = -g */
            if (shifted)
                for (size_t i = 0; i < n; i++) eps[i] += (float)(sc->sqrt_1m_abar[t] * g[i]);
            for (int b = 0; b < B; b++)
                dd_ddim_step(sc, t, t_prev, x + b * per, eps + b * per, out + b * per, per, s->ddim_eta, &rngs[b]);
        } else {
            if (shifted)
                for (size_t i = 0; i < n; i++) g[i] = -g[i];
            for (int b = 0; b < B; b++)
                dd_ddpm_step(sc, t, x + b * per, eps + b * per, shifted ? g + b * per : NULL, out + b * per, per, s->var_kind, &rngs[b]);
        }
        memcpy(x, out, n * sizeof *x);
        if (s->after_step) s->after_step(s->ctx, x, B, t_prev);
        if (s->progress) progress_update(s->progress, ++*s->progress_done, s->progress_extra);
    }
    free(ts), free(eps), free(g), free(out);
    return rc;
}
