/* modelcfg.h — a UNet's flags between a stage's params, the YAML `config`
 * attribute stored with its weights (model.h5, classifier.h5) and back, so
 * a later stage rebuilds exactly the model that was trained. Besides the
 * flags the config names what the weights belong to: the plane size, the
 * domain(s) and the fingerprint of the planes' normalization and decoder. */
#ifndef TS_NN_MODELCFG_H
#define TS_NN_MODELCFG_H

#include <limits.h>
#include <stddef.h>

#include "core/err.h"
#include "core/stage.h"
#include "nn/dist.h"
#include "nn/planeset.h"
#include "nn/unet.h"

#define MODELCFG_MAX_DOMAINS 16

typedef struct {
    unet_config u;
    int C, R, T;                  /* plane channels and resolution, diffusion steps */
    int cross;                    /* plane_mode crossplane */
    int prediction;               /* a diffusion model's target: DD_PRED_EPS, _X0 or _V (diffusion/schedule.h) */
    double sigma_data;            /* v's data deviation (the schedule's sigma_data): 1 unless the config says */
    int attention_res[UNET_MAX_LEVELS], n_attention_res; /* as given: resolutions, not factors */
    char domains[MODELCFG_MAX_DOMAINS][64];
    int ndomains;                 /* 1 for a diffusion model, the classes of a classifier */
    char classes[MODELCFG_MAX_DOMAINS][64];
    int nclasses;                 /* a class-conditional diffusion model: the domains it is conditioned on (its UNet's num_classes is nclasses + 1: the null label last) */
    char fingerprint[65];         /* planes_fingerprint */
    long long steps;
    int self_condition;           /* a diffusion model that also reads its previous x0 estimate (diffusion/selfcond.h): twice the input channels */
} modelcfg;

/* The UNet flags of a stage (model_channels, channel_mult, num_res_blocks,
 * attention_resolutions, num_head_channels, dropout, use_scale_shift_norm,
 * resblock_updown, plane_mode, diffusion_steps) for planes of C x R x R;
 * a classifier (encoder) when classes > 0. */
int modelcfg_from_stage(modelcfg *m, const stage_ctx *S, int C, int R, int classes, ts_err *err);
/* Self-conditioning on or off: the UNet's input channels follow. */
int modelcfg_set_self_condition(modelcfg *m, int on, ts_err *err);
/* The config as YAML (the `config` attribute). */
void modelcfg_yaml(const modelcfg *m, char *out, size_t cap);
/* Reads the config attribute of a model or classifier file. */
int modelcfg_load(modelcfg *m, const char *h5path, ts_err *err);
/* Builds the UNet of a model file with its EMA weights (the ones that sample and guide). */
int modelcfg_build_ema(unet *u, modelcfg *m, const char *h5path, ts_err *err);

/* sha256 (hex) over a planes file's normalization statistics and decoder
 * weights: two plane sets share it exactly when a model of one reads the
 * other's planes the same way. */
int planes_fingerprint(const char *planes_h5, char hex[65], ts_err *err);
/* An `extra` input's shapes (extra_dir/planes.h5) after ps's own, read from
 * in_path: planes normalized with the same statistics and decoded by the same
 * decoder (fingerprint, in_path's), or refused naming both files. For a stage
 * that trains on more shapes than its planes input holds. */
int planes_append_extra(planeset *ps, const char *in_path, const char *fingerprint, const char *extra_dir, ts_err *err);

/* A model's training begun, as train and classify both start it once its
 * config is complete: the UNet built (built = 1) and reset with the seed, the
 * threads set, the config's YAML, and the resumable output folder prepared on
 * every rank (part, ckpt, resumed). */
typedef struct {
    char part[PATH_MAX], ckpt[PATH_MAX + 32], cfg[4096];
    int resumed, built;
} model_training;
int modelcfg_training_begin(const modelcfg *mc, unet *u, uint64_t seed, int threads, const ts_dist *dist, const char *out, int resume, model_training *t,
                            ts_err *err);

#endif
