/* contract.h — the stage contract's command line, written once: the table
 * of its flags (which the stages' parser, stage.c, dispatches on) and the
 * builder the runner makes a stage's argv with, so a flag the runner writes
 * is by construction one the stages read (test_core round-trips them). */
#ifndef TS_CONTRACT_H
#define TS_CONTRACT_H

#include <stddef.h>

#include "core/strvec.h"

typedef enum {
    CF_IN,          /* --in NAME=PATH (repeatable for a list input) */
    CF_OUT,         /* --out NAME=PATH */
    CF_PARAM,       /* --param NAME=VALUE */
    CF_PARAMS,      /* --params FILE.yaml */
    CF_WORK,        /* --work DIR: scratch that survives an interruption */
    CF_RESUME,      /* --resume */
    CF_THREADS,     /* --threads N */
    CF_RANKS,       /* --ranks N (data-parallel stages) */
    CF_SHARD,       /* --shard head/N | I/N | merge/N */
    CF_SHARD_HEAD,  /* --shard-head NAME=PATH: the head job's output */
    CF_SHARD_PART,  /* --shard-part NAME=PATH: one share's output, in share order */
    CF_IN_STEP,     /* --in-step NAME=KEY/STEP: what made an input (stages with `input_steps: true`), in --in order */
    CF_METRICS,     /* --metrics FILE.yaml */
    CF_PROGRESS,    /* --progress auto|bar|lines|none */
    CF_HELP,        /* --help, -h */
    CF_COUNT
} contract_flag;

typedef struct {
    const char *name;
    contract_flag flag;
    int takes_value;
} contract_opt;

/* the option an argument names (--help and -h both), or NULL */
const contract_opt *contract_find(const char *arg);
const char *contract_name(contract_flag f);

/* --shard's value: "head/N", "I/N" or "merge/N" */
typedef enum { CONTRACT_SHARD_HEAD, CONTRACT_SHARD_PART, CONTRACT_SHARD_MERGE } contract_shard;
int contract_shard_value(char *out, size_t cap, contract_shard role, int i, int n);

/* argv builders: FLAG VALUE, FLAG NAME=VALUE, or the bare flag */
void contract_push(strvec *argv, contract_flag f, const char *value);
void contract_push_kv(strvec *argv, contract_flag f, const char *name, const char *value);
void contract_push_int(strvec *argv, contract_flag f, long value);
void contract_push_flag(strvec *argv, contract_flag f);

#endif
