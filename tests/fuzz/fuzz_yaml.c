/* libFuzzer target for the YAML tree loader behind pipelines and schemas. */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "core/schema.h"
#include "core/ytree.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    ytdoc d;
    ts_err e = {0};
    if (yt_load_string(&d, "fuzz", (const char *)data, size, &e) == TS_OK) yt_free(&d);
    /* the same bytes as a stage schema (NUL-terminated copy) */
    char *text = malloc(size + 1);
    if (!text) return 0;
    memcpy(text, data, size);
    text[size] = 0;
    stage_schema s;
    ts_err_clear(&e);
    if (schema_load_string(&s, "fuzz", text, &e) == TS_OK) schema_free(&s);
    free(text);
    return 0;
}
