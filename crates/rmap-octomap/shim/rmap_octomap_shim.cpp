// rmap's own C shim over liboctomap's OcTree: a handful of extern "C" functions that take and
// return plain values, so the Rust side needs no C++ ABI knowledge. Every entry point catches
// C++ exceptions, because unwinding across the FFI boundary is undefined behaviour.
#include <octomap/OcTree.h>
#include <octomap/octomap.h>

#include <cstddef>
#include <cstdint>
#include <exception>
#include <new>
#include <string>

using octomap::OcTree;
using octomap::OcTreeKey;
using octomap::point3d;

extern "C" {

// Status codes shared with src/ffi.rs.
enum RmapOctoStatus : int32_t {
  RMAP_OCTO_OK = 0,
  RMAP_OCTO_NULL = 1,
  RMAP_OCTO_EXCEPTION = 2,
  RMAP_OCTO_IO = 3,
};

struct RmapOctoSensorModel {
  double prob_hit;
  double prob_miss;
  double clamp_min;
  double clamp_max;
  double occupancy_threshold;
};

// One finest-level cell: OctoMap key, centre and log-odds.
typedef void (*RmapOctoCellVisitor)(void* user, uint16_t kx, uint16_t ky, uint16_t kz, double cx,
                                    double cy, double cz, float log_odds);

OcTree* rmap_octo_create(double resolution, const RmapOctoSensorModel* model) {
  if (model == nullptr) return nullptr;
  try {
    OcTree* tree = new OcTree(resolution);
    tree->setProbHit(model->prob_hit);
    tree->setProbMiss(model->prob_miss);
    tree->setClampingThresMin(model->clamp_min);
    tree->setClampingThresMax(model->clamp_max);
    tree->setOccupancyThres(model->occupancy_threshold);
    return tree;
  } catch (...) {
    return nullptr;
  }
}

void rmap_octo_destroy(OcTree* tree) { delete tree; }

// xyz: n_points * 3 doubles (x0,y0,z0,x1,...), world frame; OctoMap stores them as floats.
// max_range < 0: unlimited.
int32_t rmap_octo_insert_point_cloud(OcTree* tree, const double* xyz, size_t n_points,
                                     double ox, double oy, double oz, double max_range,
                                     int32_t lazy_eval, int32_t discretize) {
  if (tree == nullptr || (xyz == nullptr && n_points > 0)) return RMAP_OCTO_NULL;
  try {
    octomap::Pointcloud cloud;
    cloud.reserve(n_points);
    for (size_t i = 0; i < n_points; ++i) {
      cloud.push_back(float(xyz[3 * i]), float(xyz[3 * i + 1]), float(xyz[3 * i + 2]));
    }
    tree->insertPointCloud(cloud, point3d(float(ox), float(oy), float(oz)), max_range,
                           lazy_eval != 0, discretize != 0);
    return RMAP_OCTO_OK;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

int32_t rmap_octo_update_inner_occupancy(OcTree* tree) {
  if (tree == nullptr) return RMAP_OCTO_NULL;
  try {
    tree->updateInnerOccupancy();
    return RMAP_OCTO_OK;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

int32_t rmap_octo_prune(OcTree* tree) {
  if (tree == nullptr) return RMAP_OCTO_NULL;
  try {
    tree->prune();
    return RMAP_OCTO_OK;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

// Counts finest-level cells: a pruned leaf at depth d stands for 8^(16-d) cells.
int32_t rmap_octo_count_cells(const OcTree* tree, uint64_t* occupied, uint64_t* free_cells,
                              uint64_t* leaf_nodes, uint64_t* all_nodes) {
  if (tree == nullptr || occupied == nullptr || free_cells == nullptr || leaf_nodes == nullptr ||
      all_nodes == nullptr)
    return RMAP_OCTO_NULL;
  try {
    const unsigned max_depth = tree->getTreeDepth();
    uint64_t occ = 0, fre = 0, leaves = 0;
    for (auto it = tree->begin_leafs(), end = tree->end_leafs(); it != end; ++it) {
      const unsigned shift = 3 * (max_depth - it.getDepth());
      const uint64_t cells = uint64_t(1) << shift;
      if (tree->isNodeOccupied(*it))
        occ += cells;
      else
        fre += cells;
      ++leaves;
    }
    *occupied = occ;
    *free_cells = fre;
    *leaf_nodes = leaves;
    *all_nodes = tree->size();
    return RMAP_OCTO_OK;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

// Visits every finest-level cell; pruned leaves are expanded into the cells they stand for.
int32_t rmap_octo_for_each_cell(const OcTree* tree, RmapOctoCellVisitor visit, void* user) {
  if (tree == nullptr || visit == nullptr) return RMAP_OCTO_NULL;
  try {
    const unsigned max_depth = tree->getTreeDepth();
    for (auto it = tree->begin_leafs(), end = tree->end_leafs(); it != end; ++it) {
      const float log_odds = it->getLogOdds();
      const OcTreeKey base = it.getIndexKey();
      const unsigned span = 1u << (max_depth - it.getDepth());
      for (unsigned dx = 0; dx < span; ++dx)
        for (unsigned dy = 0; dy < span; ++dy)
          for (unsigned dz = 0; dz < span; ++dz) {
            const uint16_t kx = uint16_t(base[0] + dx);
            const uint16_t ky = uint16_t(base[1] + dy);
            const uint16_t kz = uint16_t(base[2] + dz);
            visit(user, kx, ky, kz, tree->keyToCoord(kx), tree->keyToCoord(ky),
                  tree->keyToCoord(kz), log_odds);
          }
    }
    return RMAP_OCTO_OK;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

// Log-odds of the finest cell containing (x, y, z). *known = 0 when the cell is unknown.
int32_t rmap_octo_search(const OcTree* tree, double x, double y, double z, int32_t* known,
                         float* log_odds) {
  if (tree == nullptr || known == nullptr || log_odds == nullptr) return RMAP_OCTO_NULL;
  try {
    const octomap::OcTreeNode* node = tree->search(x, y, z);
    *known = node != nullptr ? 1 : 0;
    *log_odds = node != nullptr ? node->getLogOdds() : 0.0f;
    return RMAP_OCTO_OK;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

// OcTree::castRay. *hit = 1 when an occupied cell was hit; end receives the last cell's centre.
int32_t rmap_octo_cast_ray(const OcTree* tree, double ox, double oy, double oz, double dx,
                           double dy, double dz, int32_t ignore_unknown, double max_range,
                           int32_t* hit, double* end_xyz) {
  if (tree == nullptr || hit == nullptr || end_xyz == nullptr) return RMAP_OCTO_NULL;
  try {
    point3d end;
    const bool h = tree->castRay(point3d(float(ox), float(oy), float(oz)),
                                 point3d(float(dx), float(dy), float(dz)), end,
                                 ignore_unknown != 0, max_range);
    *hit = h ? 1 : 0;
    end_xyz[0] = end.x();
    end_xyz[1] = end.y();
    end_xyz[2] = end.z();
    return RMAP_OCTO_OK;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

size_t rmap_octo_memory_usage(const OcTree* tree) {
  return tree == nullptr ? 0 : tree->memoryUsage();
}

uint32_t rmap_octo_tree_depth(const OcTree* tree) {
  return tree == nullptr ? 0 : tree->getTreeDepth();
}

// Writes the maximum-likelihood binary tree (.bt) without changing the tree in memory.
int32_t rmap_octo_write_binary(const OcTree* tree, const char* path) {
  if (tree == nullptr || path == nullptr) return RMAP_OCTO_NULL;
  try {
    return tree->writeBinaryConst(std::string(path)) ? RMAP_OCTO_OK : RMAP_OCTO_IO;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

// OcTree::write: the full tree with log-odds (.ot).
int32_t rmap_octo_write_full(const OcTree* tree, const char* path) {
  if (tree == nullptr || path == nullptr) return RMAP_OCTO_NULL;
  try {
    return tree->write(std::string(path)) ? RMAP_OCTO_OK : RMAP_OCTO_IO;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

// OcTree::writeBinary (.bt): converts the tree to maximum likelihood and prunes it first.
int32_t rmap_octo_write_binary_ml(OcTree* tree, const char* path) {
  if (tree == nullptr || path == nullptr) return RMAP_OCTO_NULL;
  try {
    return tree->writeBinary(std::string(path)) ? RMAP_OCTO_OK : RMAP_OCTO_IO;
  } catch (...) {
    return RMAP_OCTO_EXCEPTION;
  }
}

}  // extern "C"
