// bonxai_seq: insert a sequence of scans, each from its own sensor origin, into one
// Bonxai::ProbabilisticMap, and report the insertion time, occupied/free cell counts and
// memory as one JSON line, in the shape of ../shared/peers/bonxai_bench.cpp (the one-frame
// driver) plus "scans".
//
// usage: bonxai_seq FILE.scans [--res 0.1] [--maxrange 1000] [--count-rays]
//
// --count-rays inserts nothing and prints {"scans": S, "points": P, "rays": R}: R is the number
// of rays Bonxai casts, one per distinct endpoint cell of each scan (ProbabilisticMap::
// addHitPoint queues a cell's ray for its first point in a scan only), points within the
// maximum range counted as hits.
//
// FILE.scans is what `cargo run -p rmap-io --example export_scans -- FILE.scans INPUT...`
// writes: the points rmap's readers give (metres, world frame, poses applied), so Bonxai gets
// exactly what `rmap insert INPUT...` inserts. Little-endian: "RMAPSCN1", then per scan a
// u64 point count n, the origin as 3 f64 and n points of 3 f64, to the end of the file.
//
// The scans are read one at a time into one reused buffer (rmap streams its scans the same
// way, so the peak memory of both is the map plus one scan). Timing: std::chrono::steady_clock
// around each ProbabilisticMap::insertPointCloud() call alone (hits, then the rays), summed;
// reading, counting and memUsage() are excluded.
//
// Bonxai marks a cell "updated in this scan" with a counter that cycles 1, 2, 3 (CellT::update_id,
// ProbabilisticMap::_update_count): a cell last updated exactly three scans before the current
// one looks already updated and is skipped. Up to three scans every update is applied; more
// scans are refused rather than timed on a map Bonxai gets wrong.
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <unordered_set>
#include <vector>

#include "bonxai_map/probabilistic_map.hpp"

namespace {

constexpr size_t kMaxScans = 3;

[[noreturn]] void fail(const std::string& msg) {
  std::fprintf(stderr, "bonxai_seq: %s\n", msg.c_str());
  std::exit(1);
}

// Reads exactly `n` bytes or reports where the file ended.
void read_exact(std::FILE* f, void* dst, size_t n, const std::string& path, const char* what) {
  if (std::fread(dst, 1, n, f) != n) {
    fail(path + ": truncated at byte " + std::to_string(std::ftell(f)) + " (in " + what + ")");
  }
}

double le_f64(const unsigned char* b) {
  uint64_t u = 0;
  for (int i = 7; i >= 0; --i) u = (u << 8) | b[i];
  double d;
  std::memcpy(&d, &u, 8);
  return d;
}

uint64_t le_u64(const unsigned char* b) {
  uint64_t u = 0;
  for (int i = 7; i >= 0; --i) u = (u << 8) | b[i];
  return u;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s FILE.scans [--res R] [--maxrange M]\n", argv[0]);
    return 2;
  }
  const std::string path = argv[1];
  double res = 0.1, maxrange = 1000.0;
  bool count_rays = false;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--count-rays") {
      count_rays = true;
      continue;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "missing value for %s\n", a.c_str());
      return 2;
    }
    if (a == "--res") res = std::stod(argv[++i]);
    else if (a == "--maxrange") maxrange = std::stod(argv[++i]);
    else {
      std::fprintf(stderr, "unknown option %s\n", a.c_str());
      return 2;
    }
  }

  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) fail("cannot open " + path);
  char magic[8];
  read_exact(f, magic, 8, path, "the header");
  if (std::memcmp(magic, "RMAPSCN1", 8) != 0) fail(path + ": not an RMAPSCN1 file");

  Bonxai::ProbabilisticMap map(res);  // default Options: OctoMap's 0.7/0.4/0.12/0.97/0.5
  std::vector<Eigen::Vector3d> points;
  std::vector<unsigned char> raw;
  size_t scans = 0, total = 0, rays = 0;
  double insert_s = 0, load_s = 0;
  for (;;) {
    const auto t_load0 = std::chrono::steady_clock::now();
    unsigned char head[32];
    const size_t got = std::fread(head, 1, 32, f);
    if (got == 0 && std::feof(f)) break;
    if (got != 32) fail(path + ": truncated at byte " + std::to_string(std::ftell(f)) + " (in a scan header)");
    if (++scans > kMaxScans) {
      fail(path + ": more than " + std::to_string(kMaxScans) +
           " scans (Bonxai's per-scan update counter cycles after 3)");
    }
    const uint64_t n = le_u64(head);
    const Eigen::Vector3d origin(le_f64(head + 8), le_f64(head + 16), le_f64(head + 24));
    raw.resize(n * 24);
    read_exact(f, raw.data(), raw.size(), path, "a scan's points");
    points.clear();
    points.reserve(n);
    for (uint64_t i = 0; i < n; ++i) {
      const unsigned char* p = raw.data() + 24 * i;
      points.emplace_back(le_f64(p), le_f64(p + 8), le_f64(p + 16));
    }
    total += n;
    if (count_rays) {
      // Bonxai's keys (VoxelGrid::posToCoord), packed 21 bits an axis (±104 km at 0.1 m).
      // A hit and a miss (a point beyond the range, cut to it) share the "updated" mark.
      std::unordered_set<uint64_t> ends;
      const double max_sqr = maxrange * maxrange;
      for (const auto& p : points) {
        const Eigen::Vector3d v = p - origin;
        const Eigen::Vector3d end = v.squaredNorm() < max_sqr ? p : Eigen::Vector3d(origin + v / v.norm() * maxrange);
        const Bonxai::CoordT c = map.grid().posToCoord(end.x(), end.y(), end.z());
        ends.insert((uint64_t(uint32_t(c.x) & 0x1fffff) << 42) |
                    (uint64_t(uint32_t(c.y) & 0x1fffff) << 21) | (uint32_t(c.z) & 0x1fffff));
      }
      rays += ends.size();
      continue;
    }
    const auto t0 = std::chrono::steady_clock::now();
    load_s += std::chrono::duration<double>(t0 - t_load0).count();
    map.insertPointCloud(points, origin, maxrange);
    insert_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  std::fclose(f);
  if (scans == 0) fail(path + ": no scans");
  if (count_rays) {
    std::printf("{\"scans\": %zu, \"points\": %zu, \"rays\": %zu}\n", scans, total, rays);
    return 0;
  }

  std::vector<Bonxai::CoordT> occ, fre;
  map.getOccupiedVoxels(occ);
  map.getFreeVoxels(fre);
  const size_t active = map.grid().activeCellsCount();
  const size_t mem = map.grid().memUsage();

  std::printf(
      "{\"tool\": \"bonxai\", \"scans\": %zu, \"points\": %zu, \"res\": %g, \"maxrange\": %g, "
      "\"load_s\": %.6f, \"insert_s\": %.6f, \"occupied\": %zu, \"free\": %zu, "
      "\"active_cells\": %zu, \"memory_bytes\": %zu}\n",
      scans, total, res, maxrange, load_s, insert_s, occ.size(), fre.size(), active, mem);
  return 0;
}
