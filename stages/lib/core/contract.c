#include "core/contract.h"

#include <stdio.h>
#include <string.h>

static const contract_opt OPTS[] = {
    {"--in", CF_IN, 1},           {"--out", CF_OUT, 1},         {"--param", CF_PARAM, 1},       {"--params", CF_PARAMS, 1},
    {"--work", CF_WORK, 1},       {"--resume", CF_RESUME, 0},   {"--threads", CF_THREADS, 1},   {"--ranks", CF_RANKS, 1},
    {"--shard", CF_SHARD, 1},     {"--shard-head", CF_SHARD_HEAD, 1}, {"--shard-part", CF_SHARD_PART, 1}, {"--in-step", CF_IN_STEP, 1}, {"--metrics", CF_METRICS, 1},
    {"--progress", CF_PROGRESS, 1}, {"--help", CF_HELP, 0},     {"-h", CF_HELP, 0},
};

const contract_opt *contract_find(const char *arg) {
    for (size_t i = 0; i < sizeof OPTS / sizeof *OPTS; i++)
        if (!strcmp(arg, OPTS[i].name)) return &OPTS[i];
    return NULL;
}

const char *contract_name(contract_flag f) {
    for (size_t i = 0; i < sizeof OPTS / sizeof *OPTS; i++)
        if (OPTS[i].flag == f) return OPTS[i].name;
    return "?";
}

int contract_shard_value(char *out, size_t cap, contract_shard role, int i, int n) {
    if (role == CONTRACT_SHARD_HEAD) return snprintf(out, cap, "head/%d", n);
    if (role == CONTRACT_SHARD_MERGE) return snprintf(out, cap, "merge/%d", n);
    return snprintf(out, cap, "%d/%d", i, n);
}

void contract_push(strvec *argv, contract_flag f, const char *value) {
    strvec_push(argv, contract_name(f));
    strvec_push(argv, value);
}

void contract_push_kv(strvec *argv, contract_flag f, const char *name, const char *value) {
    strvec_push(argv, contract_name(f));
    strvec_pushf(argv, "%s=%s", name, value);
}

void contract_push_int(strvec *argv, contract_flag f, long value) {
    strvec_push(argv, contract_name(f));
    strvec_pushf(argv, "%ld", value);
}

void contract_push_flag(strvec *argv, contract_flag f) { strvec_push(argv, contract_name(f)); }
