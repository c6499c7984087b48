#include "worker/meshing/decimate.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <queue>
#include <sstream>
#include <thread>
#include <unordered_map>
#include <vector>

namespace rgbd {

bool DecimationOptions::Check(std::string* why) const {
  std::ostringstream error;
  if (!(max_error >= 0.0)) error << "max_error must be >= 0; ";
  if (threads < 0) error << "threads must be >= 0; ";
  if (min_triangles_per_part == 0) error << "min_triangles_per_part must be > 0; ";
  if (!(max_normal_change_deg > 0.0 && max_normal_change_deg <= 180.0)) {
    error << "max_normal_change_deg must be in (0, 180]; ";
  }
  if (why != nullptr) *why = error.str();
  return error.str().empty();
}

namespace {

using Quadric = Eigen::Matrix4d;

double QuadricCost(const Quadric& q, const Eigen::Vector3d& p) {
  const Eigen::Vector4d h(p.x(), p.y(), p.z(), 1.0);
  return std::max(0.0, h.dot(q * h));
}

Quadric PlaneQuadric(const Eigen::Vector3d& normal, const Eigen::Vector3d& point) {
  const Eigen::Vector4d plane(normal.x(), normal.y(), normal.z(), -normal.dot(point));
  return plane * plane.transpose();
}

uint64_t EdgeKey(uint32_t a, uint32_t b) {
  if (a > b) std::swap(a, b);
  return (static_cast<uint64_t>(a) << 32) | b;
}

// The best placement of one edge collapse.
struct Candidate {
  double key;  // heap order: cost plus a small edge-length term that prefers
               // short edges among equal costs (planar regions), which keeps the
               // valences and triangles even
  double cost;
  uint32_t a, b;
  Eigen::Vector3d position;
};

// A heap entry (16 bytes): the candidate is re-evaluated when it is popped, so
// the heap only needs the order and the stamps that tell whether an end point
// changed since the push.
struct HeapEntry {
  float key;
  uint32_t a, b;
  uint16_t stamp_a, stamp_b;
  bool operator>(const HeapEntry& other) const { return key > other.key; }
};

class Decimator {
 public:
  // `locked` (may be null): per vertex, 1 = the vertex may neither move nor be
  // removed (the seam between parts decimated in parallel).
  Decimator(TriangleMesh* mesh, const DecimationOptions& options, const std::vector<uint8_t>* locked = nullptr)
      : mesh_(*mesh), options_(options), locked_(locked) {
    const size_t n = mesh_.num_vertices();
    positions_.resize(n);
    for (size_t v = 0; v < n; ++v) positions_[v] = mesh_.positions[v].cast<double>();
    quadrics_.assign(n, Quadric::Zero());
    vertex_faces_.resize(n);
    vertex_alive_.assign(n, 1);
    boundary_.assign(n, 0);
    stamps_.assign(n, 0);
    faces_ = mesh_.triangles;
    face_alive_.assign(faces_.size(), 1);
    cos_limit_ = std::cos(options_.max_normal_change_deg * M_PI / 180.0);
    max_cost_ = options_.max_error * options_.max_error;
  }

  // Decimates; with `compact` the unreferenced vertices are dropped, otherwise
  // the vertex indices stay those of the input (the parallel merge relies on
  // them).
  DecimationReport Run(bool compact = true) {
    DecimationReport report;
    report.vertices_before = mesh_.num_vertices();
    report.triangles_before = mesh_.num_triangles();
    Initialise();
    size_t alive_faces = faces_.size();
    const double max_cost = max_cost_;
    while (!heap_.empty()) {
      if (options_.target_triangles > 0 && alive_faces <= options_.target_triangles) break;
      const HeapEntry entry = heap_.top();
      heap_.pop();
      if (!vertex_alive_[entry.a] || !vertex_alive_[entry.b]) continue;
      if (stamps_[entry.a] != entry.stamp_a || stamps_[entry.b] != entry.stamp_b) continue;
      const Candidate candidate = Evaluate(entry.a, entry.b);
      if (candidate.cost > max_cost) continue;  // over the bound; may return once its ends move
      const int removed = TryCollapse(candidate);
      if (removed < 0) continue;
      alive_faces -= removed;
      ++report.collapses;
      report.max_collapse_error = std::max(report.max_collapse_error, std::sqrt(candidate.cost));
    }
    WriteBack(compact);
    report.vertices_after = mesh_.num_vertices();
    report.triangles_after = mesh_.num_triangles();
    return report;
  }

 private:
  bool IsLocked(uint32_t v) const { return locked_ != nullptr && (*locked_)[v] != 0; }

  Eigen::Vector3d FaceNormal(const std::array<uint32_t, 3>& f, double* area2) const {
    const Eigen::Vector3d n = (positions_[f[1]] - positions_[f[0]]).cross(positions_[f[2]] - positions_[f[0]]);
    *area2 = n.norm();
    return *area2 > 0.0 ? Eigen::Vector3d(n / *area2) : Eigen::Vector3d::Zero();
  }

  void Initialise() {
    std::vector<uint64_t> edge_keys;
    edge_keys.reserve(faces_.size() * 3);
    {
      std::vector<uint32_t> counts(vertex_faces_.size(), 0);
      for (const auto& face : faces_) {
        for (const uint32_t v : face) ++counts[v];
      }
      for (size_t v = 0; v < counts.size(); ++v) vertex_faces_[v].reserve(counts[v] + 2);
    }
    for (uint32_t f = 0; f < faces_.size(); ++f) {
      const auto& face = faces_[f];
      for (int k = 0; k < 3; ++k) {
        vertex_faces_[face[k]].push_back(f);
        edge_keys.push_back(EdgeKey(face[k], face[(k + 1) % 3]));
      }
      double area2;
      const Eigen::Vector3d normal = FaceNormal(face, &area2);
      if (area2 <= 0.0) continue;
      const Quadric q = PlaneQuadric(normal, positions_[face[0]]);
      for (int k = 0; k < 3; ++k) quadrics_[face[k]] += q;
    }
    std::sort(edge_keys.begin(), edge_keys.end());
    auto face_count = [&](uint64_t key) {
      const auto range = std::equal_range(edge_keys.begin(), edge_keys.end(), key);
      return range.second - range.first;
    };
    // Boundary edges: constraint planes through the edge, perpendicular to its
    // face.
    for (uint32_t f = 0; f < faces_.size(); ++f) {
      const auto& face = faces_[f];
      for (int k = 0; k < 3; ++k) {
        const uint32_t a = face[k], b = face[(k + 1) % 3];
        if (face_count(EdgeKey(a, b)) != 1) continue;
        boundary_[a] = boundary_[b] = 1;
        if (!options_.preserve_boundary) continue;
        double area2;
        const Eigen::Vector3d normal = FaceNormal(face, &area2);
        const Eigen::Vector3d edge = positions_[b] - positions_[a];
        const Eigen::Vector3d side = edge.cross(normal);
        if (area2 <= 0.0 || side.norm() <= 0.0) continue;
        const Quadric q = PlaneQuadric(side.normalized(), positions_[a]);
        quadrics_[a] += q;
        quadrics_[b] += q;
      }
    }
    edge_keys.erase(std::unique(edge_keys.begin(), edge_keys.end()), edge_keys.end());
    std::vector<HeapEntry> entries;
    entries.reserve(edge_keys.size());
    for (const uint64_t key : edge_keys) {
      const uint32_t a = static_cast<uint32_t>(key >> 32), b = static_cast<uint32_t>(key & 0xffffffffu);
      if (IsLocked(a) || IsLocked(b)) continue;
      const Candidate candidate = Evaluate(a, b);
      if (candidate.cost > max_cost_) continue;  // re-queued when an end point moves
      entries.push_back(Entry(candidate));
    }
    heap_ = decltype(heap_)(std::greater<HeapEntry>(), std::move(entries));
  }

  HeapEntry Entry(const Candidate& c) const {
    return HeapEntry{static_cast<float>(c.key), c.a, c.b, stamps_[c.a], stamps_[c.b]};
  }

  // Queues the edge unless its collapse is over the bound (it is re-queued
  // whenever one of its end points changes, the only event that can change its
  // cost).
  void Push(uint32_t a, uint32_t b) {
    if (IsLocked(a) || IsLocked(b)) return;
    const Candidate candidate = Evaluate(a, b);
    if (candidate.cost <= max_cost_) heap_.push(Entry(candidate));
  }

  Candidate Evaluate(uint32_t a, uint32_t b) const {
    const Quadric q = quadrics_[a] + quadrics_[b];
    const Eigen::Vector3d& pa = positions_[a];
    const Eigen::Vector3d& pb = positions_[b];
    const Eigen::Vector3d mid = 0.5 * (pa + pb);
    Candidate best{0.0, QuadricCost(q, mid), a, b, mid};
    for (const Eigen::Vector3d& p : {pa, pb}) {
      const double cost = QuadricCost(q, p);
      if (cost < best.cost) {
        best.cost = cost;
        best.position = p;
      }
    }
    // The quadric's minimiser, when well conditioned and near the edge. A is
    // symmetric positive semi-definite: det(A) = l0 l1 l2 > 1e-9 trace(A)^3 (>=
    // 1e-9 l2^3) implies l0 > 1e-9 l2.
    const Eigen::Matrix3d A = q.topLeftCorner<3, 3>();
    const double trace = A.trace();
    const Eigen::Matrix3d cofactors = [&] {
      Eigen::Matrix3d c;
      c.col(0) = A.col(1).cross(A.col(2));
      c.col(1) = A.col(2).cross(A.col(0));
      c.col(2) = A.col(0).cross(A.col(1));
      return c;
    }();
    const double det = A.col(0).dot(cofactors.col(0));
    if (trace > 0.0 && det > 1e-9 * trace * trace * trace) {
      // A^-1 = cofactors^T / det (A symmetric, so the cofactor matrix is too).
      const Eigen::Vector3d p = cofactors.transpose() * (-q.topRightCorner<3, 1>()) / det;
      if (p.allFinite() && (p - mid).norm() <= (pb - pa).norm()) {
        const double cost = QuadricCost(q, p);
        if (cost < best.cost) {
          best.cost = cost;
          best.position = p;
        }
      }
    }
    constexpr double kLengthWeight = 1e-4;
    best.key = best.cost + kLengthWeight * (pb - pa).squaredNorm();
    return best;
  }

  void Neighbours(uint32_t v, std::vector<uint32_t>* out) const {
    out->clear();
    for (const uint32_t f : vertex_faces_[v]) {
      if (!face_alive_[f]) continue;
      for (const uint32_t w : faces_[f]) {
        if (w != v) out->push_back(w);
      }
    }
    std::sort(out->begin(), out->end());
    out->erase(std::unique(out->begin(), out->end()), out->end());
  }

  // Collapses b into a at the candidate's position; returns the number of faces
  // removed, or -1 when the collapse is not allowed.
  int TryCollapse(const Candidate& c) {
    const uint32_t a = c.a, b = c.b;
    // Link condition: the common neighbours of a and b are exactly the apexes
    // of their shared faces.
    Neighbours(a, &scratch_a_);
    Neighbours(b, &scratch_b_);
    common_.clear();
    std::set_intersection(scratch_a_.begin(), scratch_a_.end(), scratch_b_.begin(), scratch_b_.end(),
                          std::back_inserter(common_));
    int shared_faces = 0;
    for (const uint32_t f : vertex_faces_[a]) {
      if (!face_alive_[f]) continue;
      const auto& face = faces_[f];
      if (face[0] == b || face[1] == b || face[2] == b) ++shared_faces;
    }
    if (shared_faces == 0 || static_cast<int>(common_.size()) != shared_faces) return -1;
    // An interior edge between two boundary vertices would pinch the surface.
    if (boundary_[a] && boundary_[b] && shared_faces != 1) return -1;
    // No face may flip or degenerate.
    for (const uint32_t v : {a, b}) {
      for (const uint32_t f : vertex_faces_[v]) {
        if (!face_alive_[f]) continue;
        std::array<uint32_t, 3> face = faces_[f];
        if ((face[0] == a || face[1] == a || face[2] == a) && (face[0] == b || face[1] == b || face[2] == b)) {
          continue;  // removed by the collapse
        }
        double area_before, area_after;
        const Eigen::Vector3d before = FaceNormal(face, &area_before);
        const Eigen::Vector3d saved = positions_[v];
        positions_[v] = c.position;
        const Eigen::Vector3d after = FaceNormal(face, &area_after);
        positions_[v] = saved;
        if (area_after <= 1e-14) return -1;
        if (area_before > 0.0 && before.dot(after) < cos_limit_) return -1;
      }
    }
    // Attributes at the new position: interpolate along the edge.
    const Eigen::Vector3d edge = positions_[b] - positions_[a];
    const double length2 = edge.squaredNorm();
    const double s = length2 > 0.0 ? std::clamp((c.position - positions_[a]).dot(edge) / length2, 0.0, 1.0) : 0.0;
    if (mesh_.has_colors()) {
      for (int k = 0; k < 3; ++k) {
        mesh_.colors[a][k] = static_cast<uint8_t>(std::lround((1.0 - s) * mesh_.colors[a][k] + s * mesh_.colors[b][k]));
      }
    }
    if (mesh_.has_normals()) {
      const Eigen::Vector3f n =
          (1.0f - static_cast<float>(s)) * mesh_.normals[a] + static_cast<float>(s) * mesh_.normals[b];
      if (n.norm() > 1e-6f) mesh_.normals[a] = n.normalized();
    }
    positions_[a] = c.position;
    quadrics_[a] += quadrics_[b];
    boundary_[a] = boundary_[a] || boundary_[b];
    int removed = 0;
    for (const uint32_t f : vertex_faces_[b]) {
      if (!face_alive_[f]) continue;
      auto& face = faces_[f];
      if (face[0] == a || face[1] == a || face[2] == a) {
        face_alive_[f] = 0;
        ++removed;
        continue;
      }
      for (uint32_t& w : face) {
        if (w == b) w = a;
      }
      vertex_faces_[a].push_back(f);
    }
    vertex_faces_[b].clear();
    vertex_alive_[b] = 0;
    ++stamps_[a];
    ++stamps_[b];
    // Drop dead faces from a's list and re-queue its edges.
    auto& list = vertex_faces_[a];
    list.erase(std::remove_if(list.begin(), list.end(), [&](uint32_t f) { return !face_alive_[f]; }), list.end());
    Neighbours(a, &scratch_a_);
    for (const uint32_t w : scratch_a_) Push(a, w);
    return removed;
  }

  void WriteBack(bool compact) {
    for (size_t v = 0; v < positions_.size(); ++v) mesh_.positions[v] = positions_[v].cast<float>();
    mesh_.triangles.clear();
    for (size_t f = 0; f < faces_.size(); ++f) {
      if (face_alive_[f]) mesh_.triangles.push_back(faces_[f]);
    }
    if (compact) RemoveUnreferencedVertices(&mesh_);
  }

  TriangleMesh& mesh_;
  const DecimationOptions& options_;
  const std::vector<uint8_t>* locked_;
  std::vector<Eigen::Vector3d> positions_;
  std::vector<Quadric> quadrics_;
  std::vector<std::vector<uint32_t>> vertex_faces_;
  std::vector<uint8_t> vertex_alive_, boundary_;
  std::vector<uint16_t> stamps_;  // wrap-around is harmless: popped candidates are re-evaluated
  std::vector<std::array<uint32_t, 3>> faces_;
  std::vector<uint8_t> face_alive_;
  double cos_limit_ = 0.0;
  double max_cost_ = 0.0;
  std::priority_queue<HeapEntry, std::vector<HeapEntry>, std::greater<HeapEntry>> heap_;
  std::vector<uint32_t> scratch_a_, scratch_b_, common_;
};

// Parallel decimation: the faces are cut into `parts` slabs of equal face count
// along the mesh's longest axis (by centroid); each slab is decimated on its
// own thread with the vertices it shares with another slab locked, so the slabs
// still meet exactly (no cracks) and the error bound holds everywhere. The
// price is a strip of undecimated triangles along each cut.
DecimationReport DecimateInParts(TriangleMesh* mesh, const DecimationOptions& options, int parts) {
  TriangleMesh& whole = *mesh;
  const size_t num_faces = whole.num_triangles();
  const Eigen::Vector3f extent = whole.BoundsMax() - whole.BoundsMin();
  int axis = 0;
  extent.maxCoeff(&axis);
  std::vector<float> centroid(num_faces);
  for (size_t f = 0; f < num_faces; ++f) {
    const auto& t = whole.triangles[f];
    centroid[f] = whole.positions[t[0]][axis] + whole.positions[t[1]][axis] + whole.positions[t[2]][axis];
  }
  std::vector<float> sorted = centroid;
  std::vector<float> cuts;  // parts - 1 thresholds
  for (int p = 1; p < parts; ++p) {
    const size_t k = num_faces * p / parts;
    std::nth_element(sorted.begin(), sorted.begin() + k, sorted.end());
    cuts.push_back(sorted[k]);
  }
  std::vector<uint8_t> part_of(num_faces);
  for (size_t f = 0; f < num_faces; ++f) {
    part_of[f] = static_cast<uint8_t>(std::upper_bound(cuts.begin(), cuts.end(), centroid[f]) - cuts.begin());
  }
  // A vertex used by faces of two parts is locked.
  constexpr uint8_t kNone = 0xff;
  std::vector<uint8_t> vertex_part(whole.num_vertices(), kNone), shared(whole.num_vertices(), 0);
  for (size_t f = 0; f < num_faces; ++f) {
    for (const uint32_t v : whole.triangles[f]) {
      if (vertex_part[v] == kNone) {
        vertex_part[v] = part_of[f];
      } else if (vertex_part[v] != part_of[f]) {
        shared[v] = 1;
      }
    }
  }
  // Sub-meshes with local indices.
  struct Part {
    TriangleMesh mesh;
    std::vector<uint32_t> global;  // local vertex -> vertex of the whole mesh
    std::vector<uint8_t> locked;
    DecimationReport report;
  };
  std::vector<Part> sub(parts);
  std::vector<std::vector<uint32_t>> faces_of(parts);
  for (uint32_t f = 0; f < num_faces; ++f) faces_of[part_of[f]].push_back(f);
  std::vector<uint32_t> local(whole.num_vertices());
  std::vector<int> local_part(whole.num_vertices(),
                              -1);  // the part `local` refers to
  for (int p = 0; p < parts; ++p) {
    Part& part = sub[p];
    part.mesh.triangles.reserve(faces_of[p].size());
    for (const uint32_t f : faces_of[p]) {
      std::array<uint32_t, 3> face;
      for (int k = 0; k < 3; ++k) {
        const uint32_t v = whole.triangles[f][k];
        if (local_part[v] != p) {  // first use of v in this part
          local_part[v] = p;
          local[v] = static_cast<uint32_t>(part.global.size());
          part.global.push_back(v);
          part.locked.push_back(shared[v]);
          part.mesh.positions.push_back(whole.positions[v]);
          if (whole.has_normals()) part.mesh.normals.push_back(whole.normals[v]);
          if (whole.has_colors()) part.mesh.colors.push_back(whole.colors[v]);
        }
        face[k] = local[v];
      }
      part.mesh.triangles.push_back(face);
    }
  }
  std::vector<std::thread> workers;
  for (int p = 0; p < parts; ++p) {
    workers.emplace_back([&, p] {
      Part& part = sub[p];
      Decimator decimator(&part.mesh, options, &part.locked);
      part.report = decimator.Run(/*compact=*/false);
    });
  }
  for (std::thread& worker : workers) worker.join();

  DecimationReport report;
  report.vertices_before = whole.num_vertices();
  report.triangles_before = num_faces;
  whole.triangles.clear();
  for (const Part& part : sub) {
    for (uint32_t l = 0; l < part.global.size(); ++l) {
      if (part.locked[l]) continue;  // unchanged, and owned by several parts
      const uint32_t g = part.global[l];
      whole.positions[g] = part.mesh.positions[l];
      if (whole.has_normals()) whole.normals[g] = part.mesh.normals[l];
      if (whole.has_colors()) whole.colors[g] = part.mesh.colors[l];
    }
    for (const auto& face : part.mesh.triangles) {
      whole.triangles.push_back({part.global[face[0]], part.global[face[1]], part.global[face[2]]});
    }
    report.collapses += part.report.collapses;
    report.max_collapse_error = std::max(report.max_collapse_error, part.report.max_collapse_error);
  }
  RemoveUnreferencedVertices(&whole);
  report.vertices_after = whole.num_vertices();
  report.triangles_after = whole.num_triangles();
  return report;
}

}  // namespace

DecimationReport Decimate(TriangleMesh* mesh, const DecimationOptions& options) {
  if (mesh->num_triangles() == 0) {
    DecimationReport report;
    report.vertices_before = report.vertices_after = mesh->num_vertices();
    return report;
  }
  const int threads =
      options.threads > 0 ? options.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  // A triangle target is global: only the serial path can honour it exactly.
  const int parts = options.target_triangles > 0
                        ? 1
                        : std::clamp(static_cast<int>(mesh->num_triangles() / options.min_triangles_per_part), 1,
                                     std::min(threads, 64));
  if (parts > 1) return DecimateInParts(mesh, options, parts);
  Decimator decimator(mesh, options);
  return decimator.Run();
}

}  // namespace rgbd
