#include "worker/optimization/front_end_cache.h"

#include <cstdio>
#include <fstream>

#include "absl/strings/str_cat.h"

namespace rgbd {

absl::Status SaveFrontEndCache(const std::string& path, const RgbFrontEndResult& r) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path));
  const PinholeCamera& c = r.camera;
  std::fprintf(f, "camera %d %d %.17g %.17g %.17g %.17g\nframes %zu\nkey_frames %zu", c.width, c.height, c.fx, c.fy,
               c.cx, c.cy, r.frames.size(), r.key_frames.size());
  for (int k : r.key_frames) std::fprintf(f, " %d", k);
  std::fprintf(f, "\nposes %zu %d\n", r.world_from_camera.size(), r.poses_retimed ? 1 : 0);
  for (const Rigid3d& pose : r.world_from_camera) {
    const Eigen::Quaterniond q(pose.rotation());
    std::fprintf(f, "%.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", pose.translation().x(), pose.translation().y(),
                 pose.translation().z(), q.x(), q.y(), q.z(), q.w());
  }
  std::fprintf(f, "tracks %zu\n", r.tracks.size());
  for (const Track& t : r.tracks) {
    std::fprintf(f, "%d %d %.17g %.17g %.17g %zu\n", t.has_point ? 1 : 0, t.point_from_depth ? 1 : 0,
                 t.point_in_world.x(), t.point_in_world.y(), t.point_in_world.z(), t.observations.size());
    for (const TrackObservation& o : t.observations) {
      std::fprintf(f, "%d %d %.17g %.17g %d %.17g %.17g %.17g\n", o.frame, o.keypoint, o.pixel.x(), o.pixel.y(),
                   o.has_point ? 1 : 0, o.point_in_world.x(), o.point_in_world.y(), o.point_in_world.z());
    }
  }
  if (std::fclose(f) != 0) return absl::DataLossError(absl::StrCat("cannot write ", path));
  return absl::OkStatus();
}

absl::StatusOr<RgbFrontEndResult> LoadFrontEndCache(const std::string& path) {
  std::ifstream in(path);
  const absl::Status malformed = absl::InvalidArgumentError(absl::StrCat(path, " is not a front-end cache"));
  RgbFrontEndResult r;
  std::string word;
  size_t n = 0;
  PinholeCamera& c = r.camera;
  if (!(in >> word >> c.width >> c.height >> c.fx >> c.fy >> c.cx >> c.cy) || word != "camera") return malformed;
  if (!(in >> word >> n) || word != "frames") return malformed;
  r.frames.resize(n);
  if (!(in >> word >> n) || word != "key_frames") return malformed;
  r.key_frames.resize(n);
  for (int& k : r.key_frames) in >> k;
  if (!(in >> word >> n) || word != "poses") return malformed;
  int retimed = 0;
  in >> retimed;
  r.poses_retimed = retimed != 0;
  r.world_from_camera.resize(n);
  for (Rigid3d& pose : r.world_from_camera) {
    Eigen::Vector3d t;
    Eigen::Quaterniond q;
    in >> t.x() >> t.y() >> t.z() >> q.x() >> q.y() >> q.z() >> q.w();
    pose = MakeRigid3d(q.normalized(), t);
  }
  if (!(in >> word >> n) || word != "tracks") return malformed;
  r.tracks.resize(n);
  for (Track& t : r.tracks) {
    int has = 0, from_depth = 0;
    size_t m = 0;
    in >> has >> from_depth >> t.point_in_world.x() >> t.point_in_world.y() >> t.point_in_world.z() >> m;
    t.has_point = has != 0;
    t.point_from_depth = from_depth != 0;
    if (!in) return malformed;
    t.observations.resize(m);
    for (TrackObservation& o : t.observations) {
      in >> o.frame >> o.keypoint >> o.pixel.x() >> o.pixel.y() >> has >> o.point_in_world.x() >>
          o.point_in_world.y() >> o.point_in_world.z();
      o.has_point = has != 0;
    }
  }
  if (!in) return malformed;
  for (int k : r.key_frames) {
    if (k < 0 || k >= static_cast<int>(r.frames.size())) return malformed;
    r.frames[k].is_key_frame = true;
  }
  return r;
}

}  // namespace rgbd
