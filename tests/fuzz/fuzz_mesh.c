/* libFuzzer target for one mesh reader, chosen at build time with
 * -DFUZZ_FORMAT=MESH_FMT_OBJ (or OFF, PLY, STL). `make fuzz` builds one
 * binary per reader and runs each for a bounded time on the good corpus. */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

#include "geom/meshio.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    mesh m;
    ts_err e = {0};
    if (mesh_read_mem(&m, FUZZ_FORMAT, "fuzz", (const char *)data, size, &e) == TS_OK) {
        for (size_t i = 0; i < 3 * m.nf; i++)
            if (m.f[i] < 0 || (size_t)m.f[i] >= m.nv) abort(); /* a reader let a bad index through */
        mesh_free(&m);
    }
    return 0;
}
