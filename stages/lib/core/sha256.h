/* sha256.h — FIPS 180-4 SHA-256, streaming, plus file and folder digests. */
#ifndef TS_SHA256_H
#define TS_SHA256_H

#include <stddef.h>
#include <stdint.h>

#include "core/err.h"

typedef struct {
    uint32_t h[8];
    uint64_t len;   /* bytes hashed so far */
    uint8_t buf[64];
    size_t nbuf;
} sha256_ctx;

void sha256_init(sha256_ctx *c);
void sha256_update(sha256_ctx *c, const void *data, size_t n);
void sha256_final(sha256_ctx *c, uint8_t out[32]);
/* Hex digest of a buffer; out must hold 65 bytes. */
void sha256_hex(const void *data, size_t n, char out[65]);
void sha256_to_hex(const uint8_t d[32], char out[65]);
/* Length-prefixed field, so that ("ab","c") and ("a","bc") hash apart. */
void sha256_field(sha256_ctx *c, const char *s);

int sha256_file(const char *path, char out[65], ts_err *err);

#endif
