/* ytree.h — a YAML document as a small tree of nodes that remember where
 * they came from (file:line:column), parsed with libyaml.
 *
 * Aliases, multiple documents and tags are refused: pipeline and schema
 * files are plain data, and refusing aliases rules out expansion bombs. */
#ifndef TS_YTREE_H
#define TS_YTREE_H

#include <stddef.h>

#include "core/err.h"

typedef enum { YT_SCALAR, YT_MAP, YT_SEQ } yt_kind;

typedef struct ytnode {
    yt_kind kind;
    int line, col;         /* 1-based */
    const char *file;      /* owned by the document */
    char *str;             /* scalar text */
    int plain;             /* scalar was unquoted */
    size_t n;              /* map pairs or sequence items */
    struct ytnode **keys;  /* map: scalar keys */
    struct ytnode **items; /* map: values; seq: items */
} ytnode;

typedef struct {
    ytnode *root;  /* NULL for an empty document */
    char *file;
} ytdoc;

int yt_load_file(ytdoc *doc, const char *path, ts_err *err);
int yt_load_string(ytdoc *doc, const char *name, const char *text, size_t len, ts_err *err);
void yt_free(ytdoc *doc);

ytnode *yt_get(const ytnode *map, const char *key);   /* NULL if absent or not a map */
const char *yt_kind_name(yt_kind k);

/* "file:line:col" prefix for messages. */
#define YT_POS_FMT "%s:%d:%d"
#define YT_POS(n) (n)->file, (n)->line, (n)->col

#endif
