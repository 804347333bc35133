/* shards.h — `shards: N`: a step split into N share steps (and a head,
 * for stages that take one) whose merge keeps the unsharded step's name and
 * key. Private to pipeline_load, which calls these after --set. */
#ifndef TS_SHARDS_H
#define TS_SHARDS_H

#include "pipeline.h"

/* The heads and shares of every step with
 * `shards: N` appended to p->steps (after --set), then their inputs wired. */
int pipeline_expand_shards(pipeline *p, ts_err *err);
int pipeline_wire_shards(pipeline *p, ts_err *err);

#endif
