/* validate.h — checks a YAML tree against a small schema language
 * (schemas/pipeline.schema.yaml documents it); errors carry file:line:col. */
#ifndef TS_VALIDATE_H
#define TS_VALIDATE_H

#include "core/err.h"
#include "core/ytree.h"

int validate_node(const ytnode *schema, const ytnode *node, const char *path, ts_err *err);
int valid_name(const char *s);

#endif
