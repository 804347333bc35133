// vdb_shim.cpp — see vdb.h. C++ stays inside this file.
#include "io/vdb.h"

#include <openvdb/openvdb.h>
#include <openvdb/points/PointConversion.h>
#include <openvdb/points/PointCount.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/LevelSetUtil.h>
#include <openvdb/tools/MeshToVolume.h>
#include <openvdb/tools/PointIndexGrid.h>
#include <openvdb/tools/VolumeToMesh.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <mutex>
#include <vector>

using namespace openvdb;

static void init_once() {
    static std::once_flag once;
    std::call_once(once, [] { openvdb::initialize(); });
}

static int fail(char *msg, size_t cap, const char *what) {
    if (msg && cap) std::snprintf(msg, cap, "%s", what);
    return -1;
}

static void to_vdb(const float *v, size_t nv, const int32_t *f, size_t nf, std::vector<Vec3s> &pts, std::vector<Vec3I> &tris) {
    pts.resize(nv);
    for (size_t i = 0; i < nv; i++) pts[i] = Vec3s(v[3 * i], v[3 * i + 1], v[3 * i + 2]);
    tris.resize(nf);
    for (size_t t = 0; t < nf; t++) tris[t] = Vec3I(f[3 * t], f[3 * t + 1], f[3 * t + 2]);
}

// Signed volume of a polygon soup, to decide the winding.
static double soup_volume(const std::vector<Vec3s> &p, const std::vector<Vec3I> &tris) {
    double vol = 0;
    for (const Vec3I &t : tris) {
        Vec3d a = p[t[0]], b = p[t[1]], c = p[t[2]];
        vol += a.dot(b.cross(c));
    }
    return vol / 6.0;
}

static int export_mesh(const std::vector<Vec3s> &pts, const std::vector<Vec3I> &tris, const std::vector<Vec4I> &quads, vdb_mesh *out, char *msg,
                       size_t cap) {
    std::vector<Vec3I> all(tris);
    for (const Vec4I &q : quads) {
        all.push_back(Vec3I(q[0], q[1], q[2]));
        all.push_back(Vec3I(q[0], q[2], q[3]));
    }
    bool flip = soup_volume(pts, all) < 0; // OpenVDB winds faces inward for some grid classes
    out->nv = pts.size();
    out->nf = all.size();
    out->v = static_cast<float *>(std::malloc(out->nv * 3 * sizeof(float) + 1));
    out->f = static_cast<int32_t *>(std::malloc(out->nf * 3 * sizeof(int32_t) + 1));
    if (!out->v || !out->f) { vdb_mesh_free(out); return fail(msg, cap, "out of memory"); }
    for (size_t i = 0; i < pts.size(); i++)
        for (int k = 0; k < 3; k++) out->v[3 * i + k] = pts[i][k];
    for (size_t t = 0; t < all.size(); t++) {
        out->f[3 * t] = (int32_t)all[t][0];
        out->f[3 * t + 1] = (int32_t)all[t][flip ? 2 : 1];
        out->f[3 * t + 2] = (int32_t)all[t][flip ? 1 : 2];
    }
    return 0;
}

extern "C" int vdb_watertight(const float *v, size_t nv, const int32_t *f, size_t nf, double voxel, double offset, double adaptivity,
                              vdb_mesh *out, char *msg, size_t cap) {
    std::memset(out, 0, sizeof *out);
    try {
        init_once();
        std::vector<Vec3s> pts;
        std::vector<Vec3I> tris;
        std::vector<Vec4I> no_quads;
        to_vdb(v, nv, f, nf, pts, tris);
        math::Transform::Ptr xform = math::Transform::createLinearTransform(voxel);
        float r = (float)offset;
        float band = (float)(offset / voxel) + 3.0f;
        FloatGrid::Ptr udf = tools::meshToUnsignedDistanceField<FloatGrid>(*xform, pts, tris, no_quads, band);
        // shift: negative within r of the surface (a thick shell), positive beyond
        const float bg = udf->background();
        for (auto it = udf->tree().beginValueOn(); it; ++it) {
            float d = it.getValue() - r;
            if (d == 0.0f) d = 1e-6f * (float)voxel; // exact zeros make zero-area triangles
            it.setValue(d);
        }
        udf->tree().root().setBackground(bg - r, /*updateChildNodes=*/true);
        // the shell's interior regions and cavities it encloses: fill them
        BoolTree::Ptr enclosed = tools::extractEnclosedRegion(udf->tree(), 0.0f);
        FloatGrid::Accessor acc = udf->getAccessor();
        const float inside = -(bg - r);
        for (auto it = enclosed->cbeginValueOn(); it; ++it) {
            if (it.isVoxelValue()) {
                Coord c = it.getCoord();
                if (acc.getValue(c) > 0) acc.setValue(c, inside);
            } else {
                CoordBBox bb;
                it.getBoundingBox(bb);
                for (auto c = bb.begin(); c; ++c)
                    if (acc.getValue(*c) > 0) acc.setValue(*c, inside);
            }
        }
        std::vector<Vec3s> opts;
        std::vector<Vec3I> otris;
        std::vector<Vec4I> oquads;
        tools::volumeToMesh(*udf, opts, otris, oquads, 0.0, adaptivity, true);
        if (opts.empty()) return fail(msg, cap, "the iso-surface is empty (is the mesh degenerate?)");
        return export_mesh(opts, otris, oquads, out, msg, cap);
    } catch (const std::exception &e) {
        vdb_mesh_free(out);
        return fail(msg, cap, e.what());
    }
}

struct vdb_levelset {
    FloatGrid::Ptr grid;
    double band;
};

extern "C" vdb_levelset *vdb_levelset_new(const float *v, size_t nv, const int32_t *f, size_t nf, double voxel, double band_voxels, char *msg,
                                          size_t cap) {
    try {
        init_once();
        std::vector<Vec3s> pts;
        std::vector<Vec3I> tris;
        to_vdb(v, nv, f, nf, pts, tris);
        math::Transform::Ptr xform = math::Transform::createLinearTransform(voxel);
        std::vector<Vec4I> no_quads;
        FloatGrid::Ptr g = tools::meshToLevelSet<FloatGrid>(*xform, pts, tris, no_quads, (float)band_voxels);
        g->setName("sdf");
        g->setGridClass(GRID_LEVEL_SET);
        vdb_levelset *ls = new vdb_levelset;
        ls->grid = g;
        ls->band = band_voxels * voxel;
        return ls;
    } catch (const std::exception &e) {
        fail(msg, cap, e.what());
        return nullptr;
    }
}

extern "C" float vdb_levelset_value(const vdb_levelset *ls, const float p[3]) {
    // one sampler per thread: accessors cache and are not shared. A level set
    // freed and a new one made at its address (the next shape's) must not use
    // the old accessor: the freed grid's tree cleared it (getTree() null), so
    // it is kept only while it reads this level set's tree.
    thread_local const vdb_levelset *owner = nullptr;
    thread_local std::unique_ptr<FloatGrid::ConstAccessor> acc;
    if (owner != ls || !acc || acc->getTree() != &ls->grid->constTree()) {
        acc.reset(new FloatGrid::ConstAccessor(ls->grid->getConstAccessor()));
        owner = ls;
    }
    tools::GridSampler<FloatGrid::ConstAccessor, tools::BoxSampler> s(*acc, ls->grid->transform());
    return s.wsSample(Vec3d(p[0], p[1], p[2]));
}

extern "C" double vdb_levelset_band(const vdb_levelset *ls) { return ls->band; }

extern "C" void vdb_levelset_free(vdb_levelset *ls) { delete ls; }

// The header is: magic (8), file version (4), library major and minor (4+4),
// "has grid offsets" (1), then the UUID as 36 ASCII characters.
static int stamp_uuid(const char *path, const char *uuid, char *msg, size_t cap) {
    const long at = 21;
    FILE *f = std::fopen(path, "r+b");
    if (!f) return fail(msg, cap, "cannot reopen the file to stamp its UUID");
    char old[36];
    int ok = std::fseek(f, at, SEEK_SET) == 0 && std::fread(old, 1, 36, f) == 36 && old[8] == '-' && old[13] == '-' &&
             std::fseek(f, at, SEEK_SET) == 0 && std::fwrite(uuid, 1, 36, f) == 36;
    ok &= std::fclose(f) == 0;
    return ok ? 0 : fail(msg, cap, "unexpected .vdb header layout; cannot stamp the UUID");
}

extern "C" int vdb_write_samples(const char *path, const vdb_levelset *ls, const float *pts, const float *occ, size_t n, const char *const *meta_kv,
                                 size_t nmeta, const char *uuid, char *msg, size_t cap) {
    try {
        init_once();
        std::vector<Vec3R> pos(n);
        for (size_t i = 0; i < n; i++) pos[i] = Vec3R(pts[3 * i], pts[3 * i + 1], pts[3 * i + 2]);
        std::vector<float> o(occ, occ + n);
        points::PointAttributeVector<Vec3R> wrapper(pos);
        // voxel of the point grid: about 8 points per voxel on average in the cube
        double extent = 1.1, vs = extent / std::max(1.0, std::cbrt((double)n / 8.0));
        math::Transform::Ptr xform = math::Transform::createLinearTransform(vs);
        tools::PointIndexGrid::Ptr index = tools::createPointIndexGrid<tools::PointIndexGrid>(wrapper, *xform);
        points::PointDataGrid::Ptr grid = points::createPointDataGrid<points::NullCodec, points::PointDataGrid>(*index, wrapper, *xform);
        points::appendAttribute<float>(grid->tree(), "occ");
        points::PointAttributeVector<float> occw(o);
        points::populateAttribute<points::PointDataTree, tools::PointIndexTree, points::PointAttributeVector<float>>(grid->tree(), index->tree(),
                                                                                                                      "occ", occw);
        // the grid orders points by voxel; "id" keeps each point's place in the caller's order
        std::vector<int32_t> ids(n);
        for (size_t i = 0; i < n; i++) ids[i] = (int32_t)i;
        points::appendAttribute<int32_t>(grid->tree(), "id");
        points::PointAttributeVector<int32_t> idw(ids);
        points::populateAttribute<points::PointDataTree, tools::PointIndexTree, points::PointAttributeVector<int32_t>>(grid->tree(), index->tree(),
                                                                                                                        "id", idw);
        grid->setName("points");
        GridPtrVec grids;
        FloatGrid::Ptr sdf = ls->grid->deepCopy();
        sdf->setName("sdf");
        grids.push_back(sdf);
        grids.push_back(grid);
        io::File file(path);
        MetaMap meta;
        for (size_t i = 0; i + 1 < 2 * nmeta; i += 2) meta.insertMeta(meta_kv[i], StringMetadata(meta_kv[i + 1]));
        file.write(grids, meta);
        file.close();
        if (uuid && std::strlen(uuid) == 36) return stamp_uuid(path, uuid, msg, cap);
        return 0;
    } catch (const std::exception &e) {
        return fail(msg, cap, e.what());
    }
}

extern "C" int vdb_read_samples(const char *path, float **pts_out, float **occ_out, size_t *n_out, char *msg, size_t cap) {
    *pts_out = nullptr;
    *occ_out = nullptr;
    *n_out = 0;
    try {
        init_once();
        io::File file(path);
        file.open();
        GridBase::Ptr base = file.readGrid("points");
        file.close();
        points::PointDataGrid::Ptr grid = gridPtrCast<points::PointDataGrid>(base);
        if (!grid) return fail(msg, cap, "grid 'points' is not a point data grid");
        auto leaf0 = grid->tree().cbeginLeaf();
        if (!leaf0) return fail(msg, cap, "grid 'points' holds no points");
        if (leaf0->attributeSet().find("occ") == points::AttributeSet::INVALID_POS) return fail(msg, cap, "points have no 'occ' attribute");
        Index64 n = points::pointCount(grid->tree());
        float *P = static_cast<float *>(std::malloc(n * 3 * sizeof(float) + 1)), *O = static_cast<float *>(std::malloc(n * sizeof(float) + 1));
        if (!P || !O) { std::free(P); std::free(O); return fail(msg, cap, "out of memory"); }
        int has_id = leaf0->attributeSet().find("id") != points::AttributeSet::INVALID_POS;
        std::vector<unsigned char> seen(has_id ? n : 0, 0);
        size_t k = 0;
        for (auto leaf = grid->tree().cbeginLeaf(); leaf; ++leaf) {
            points::AttributeHandle<Vec3f> ph(leaf->constAttributeArray("P"));
            points::AttributeHandle<float> oh(leaf->constAttributeArray("occ"));
            std::unique_ptr<points::AttributeHandle<int32_t>> ih;
            if (has_id) ih.reset(new points::AttributeHandle<int32_t>(leaf->constAttributeArray("id")));
            for (auto idx = leaf->beginIndexOn(); idx; ++idx) {
                Vec3d w = grid->transform().indexToWorld(Vec3d(ph.get(*idx)) + idx.getCoord().asVec3d());
                if (k >= n) break;
                size_t at = k;
                if (has_id) {
                    int32_t id = ih->get(*idx);
                    if (id < 0 || (Index64)id >= n || seen[id]) { std::free(P); std::free(O); return fail(msg, cap, "point ids are not a permutation"); }
                    seen[id] = 1;
                    at = (size_t)id;
                }
                P[3 * at] = (float)w[0]; P[3 * at + 1] = (float)w[1]; P[3 * at + 2] = (float)w[2];
                O[at] = oh.get(*idx);
                k++;
            }
        }
        if (k != n) { std::free(P); std::free(O); return fail(msg, cap, "the grid counts more points than its leaves hold (damaged)"); }
        for (size_t i = 0; i < k; i++)
            if (!std::isfinite(P[3 * i]) || !std::isfinite(P[3 * i + 1]) || !std::isfinite(P[3 * i + 2]) || !std::isfinite(O[i])) {
                std::free(P);
                std::free(O);
                char what[96];
                std::snprintf(what, sizeof what, "point %zu is not finite (NaN or Inf)", i);
                return fail(msg, cap, what);
            }
        *pts_out = P;
        *occ_out = O;
        *n_out = k;
        return 0;
    } catch (const std::exception &e) {
        std::free(*pts_out);
        std::free(*occ_out);
        *pts_out = nullptr;
        *occ_out = nullptr;
        /* OpenVDB's own words for a cut-short file ("Grid type  is not registered") do not say so */
        std::string why = std::string("not a readable VDB samples file (empty, truncated or damaged?): ") + e.what();
        return fail(msg, cap, why.c_str());
    }
}

extern "C" void vdb_mesh_free(vdb_mesh *m) {
    std::free(m->v);
    std::free(m->f);
    std::memset(m, 0, sizeof *m);
}
