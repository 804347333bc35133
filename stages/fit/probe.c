/* The noise probe: the decoder's IoU on fitted planes with Gaussian noise added, the tolerance a sampler needs. */
#include "fit.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core/fsutil.h"

/* ------------------------------------------------------------ noise probe
 *
 * How much sampler error the decoder tolerates: each shape's held-out IoU
 * with Gaussian noise of sigma normalized units added to its planes, a
 * normalized unit being 3 std of the channel over the train split's planes
 * (what normalize's default k makes [-1, 1]). Metrics iou_noise_<sigma>. */

static const double PROBE_SIGMA[] = {0.02, 0.05, 0.1};
#define NPROBE (sizeof PROBE_SIGMA / sizeof *PROBE_SIGMA)

int noise_probe(stage_ctx *S, const fit_cfg *c, const shape *sh, size_t n, const char *part, decoder *dec, ts_err *err) {
    size_t len = c->plane_len, RR = (size_t)c->R * c->R;
    float *all = malloc((n + 1) * len * sizeof *all), *noisy = malloc(len * sizeof *noisy);
    double *sum = calloc((size_t)c->C, sizeof *sum), *sq = calloc((size_t)c->C, sizeof *sq), *unit = calloc((size_t)c->C, sizeof *unit);
    int rc = all && noisy && sum && sq && unit ? TS_OK : ts_fail(err, TS_EINTERNAL, "out of memory for the noise probe");
    size_t used = 0;
    for (size_t k = 0; k < n && !rc; k++) {
        char p[PATH_MAX + 300], *data = NULL;
        size_t got = 0;
        planes_path(p, sizeof p, part, sh[k].id);
        if ((rc = fs_read_all(p, len * sizeof(float) + 1, &data, &got, err))) break;
        if (got != len * sizeof(float)) rc = ts_fail(err, TS_EINTERNAL, "%s: %zu bytes, not %zu", p, got, len * sizeof(float));
        if (!rc) memcpy(all + k * len, data, len * sizeof(float));
        free(data);
        if (rc || strcmp(sh[k].split, "train")) continue;
        for (size_t q = 0; q < 3 * (size_t)c->C; q++)
            for (size_t i = 0; i < RR; i++) {
                double v = all[k * len + q * RR + i];
                sum[q % c->C] += v, sq[q % c->C] += v * v;
            }
        used++;
    }
    double cnt = 3.0 * (double)RR * (double)(used ? used : 1);
    for (int ch = 0; ch < c->C; ch++) unit[ch] = 3 * sqrt(fmax(0, sq[ch] / cnt - (sum[ch] / cnt) * (sum[ch] / cnt)));
    batch_buf b = {0};
    for (size_t j = 0; j < NPROBE && !rc && used; j++) {
        double total = 0;
        for (size_t k = 0; k < n && !rc; k++) {
            ts_rng r;
            rng_stream(&r, c->seed, hash64_str(sh[k].id) ^ (0x70726f6265ull + j));
            for (size_t q = 0; q < 3 * (size_t)c->C; q++)
                for (size_t i = 0; i < RR; i++)
                    noisy[q * RR + i] = all[k * len + q * RR + i] + (float)(PROBE_SIGMA[j] * unit[q % c->C] * rng_normal(&r));
            double loss, iou;
            rc = score(dec, noisy, &sh[k], c, &b, &loss, &iou, err);
            total += iou;
        }
        char name[48];
        snprintf(name, sizeof name, "iou_noise_%g", PROBE_SIGMA[j]);
        if (!rc) metrics_num(&S->metrics, name, total / (double)n);
        if (!rc) printf("fit: planes with noise %g (normalized units): mean IoU %.4f\n", PROBE_SIGMA[j], total / (double)n);
    }
    batch_free(&b);
    free(all), free(noisy), free(sum), free(sq), free(unit);
    return rc;
}

/* fits.tsv in the shapes' order, and the summary */
