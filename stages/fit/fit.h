/* fit.h — the fit stage's own types and the functions its files share
 * (samples, objective, stage A, stage B, the noise probe, the output, shards). */
#ifndef TS_FIT_H
#define TS_FIT_H

#include <limits.h>
#include <stddef.h>
#include <pthread.h>
#include <stdint.h>

#include "core/rejects.h"
#include "core/rng.h"
#include "core/stage.h"
#include "core/tsv.h"
#include "nn/arena.h"
#include "nn/mlp.h"


#define FITS_HEADER "id\tdomain\tsplit\tstage\tloss\tiou"
#define EVAL_POINTS 20000

typedef struct {
    char id[128], domain[64], split[16], file[PATH_MAX + 8];
    float *pts, *occ;
    size_t n, nu, nh; /* points, uniform ones (first), held out (the last nh of the uniform ones) */
    int in_subset;
} shape;

typedef struct {
    int C, R, M, H, P, bce;
    double tv, l2, lr, lr_planes, init_std, feature_noise;
    int cosine; /* both stages' rates fall along a half cosine to 0 at their last step */
    long steps_a, steps_b, checkpoint_every, max_rejects;
    size_t subset;    /* stage A's shapes */
    double holdout;   /* the share of each shape's uniform points held out of the fit */
    uint64_t seed;
    size_t plane_len; /* 3 C R R */
} fit_cfg;

typedef struct {
    float *bp, *bo, *dy; /* batch points, occupancy, dloss/dout */
    size_t cap;
    float *noisy;        /* the planes plus feature noise (feature_noise > 0) */
} batch_buf;

/* samples.c */
int load_set(const char *dir, const tsv_table *only, shape **shapes, size_t *n, size_t *cap, rejects *rej, ts_err *err);

/* objective.c */
int batch_reserve(batch_buf *b, size_t n, ts_err *err);
void batch_free(batch_buf *b);
void draw_batch(const shape *s, size_t P, ts_rng *r, batch_buf *b);
int data_term(decoder *d, const float *planes, float *dplanes, batch_buf *b, size_t P, const fit_cfg *c, float scale, double *loss, ts_rng *r, ts_err *err);
double plane_regs(const float *p, float *g, const fit_cfg *c, float scale);
float scheduled_lr(const fit_cfg *c, float base, long step, long total);
void init_planes(float *p, const shape *s, const fit_cfg *c);
int score(decoder *d, const float *planes, const shape *s, const fit_cfg *c, batch_buf *b, double *loss, double *iou, ts_err *err);

/* stage_a.c */
int stage_a(stage_ctx *S, const fit_cfg *c, shape *sh, size_t *subset, size_t nsub, decoder *dec, nn_arena *a, const char *part, size_t *dec_total, ts_err *err);
int decoder_phase(stage_ctx *S, const fit_cfg *c, shape *sh, size_t n, int resumed, const char *part, decoder *dec, nn_arena *arena, size_t *dec_total, ts_err *err);

/* stage_b.c */
int stage_b_phase(stage_ctx *S, const fit_cfg *c, shape *sh, size_t n, const tsv_table *done, decoder *dec, const char *part, ts_err *err);

/* probe.c */
int noise_probe(stage_ctx *S, const fit_cfg *c, const shape *sh, size_t n, const char *part, decoder *dec, ts_err *err);

/* output.c */
void planes_path(char *out, size_t cap, const char *part, const char *id);
int record_shape(const char *part, const shape *s, const float *planes, const fit_cfg *c, const char *stage, double loss, double iou, pthread_mutex_t *mu, ts_err *err);
int load_decoder(const char *dir, fit_cfg *c, decoder *dec, nn_arena *a, ts_err *err);
int publish(stage_ctx *S, const fit_cfg *c, const char *part, const char *out, const shape *sh, size_t n, const decoder *dec, size_t dec_total, size_t rejected, ts_err *err);

/* shards.c */
int write_shape_order(const char *part, const shape *sh, size_t n, ts_err *err);
int read_head(const char *head, tsv_table *order, tsv_table *fits, ts_err *err);
int share_ids(const stage_ctx *S, const tsv_table *order, const tsv_table *fits, tsv_table *mine, ts_err *err);
int run_merge(stage_ctx *S, const fit_cfg *c0, const char *out, const char *part, ts_err *err);

#endif
