#include "worker/features/rolling_shutter.h"

#include <Eigen/Geometry>
#include <algorithm>

namespace rgbd {

void CameraTwist(const std::vector<StampedPose>& poses, int i, Eigen::Vector3d* angular_velocity,
                 Eigen::Vector3d* velocity) {
  angular_velocity->setZero();
  velocity->setZero();
  const int n = static_cast<int>(poses.size());
  if (i < 0 || i >= n) return;
  const int a = std::max(i - 1, 0), b = std::min(i + 1, n - 1);
  const double dt = poses[b].timestamp - poses[a].timestamp;
  if (a == b || !(dt > 0)) return;
  const Rigid3d motion = poses[a].world_from_camera.inverse() * poses[b].world_from_camera;  // in frame a
  const Eigen::AngleAxisd turn(motion.rotation());
  // Expressed in frame i's axes (frames a and i differ by a fraction of a degree at most).
  const Eigen::Matrix3d i_from_a =
      poses[i].world_from_camera.rotation().transpose() * poses[a].world_from_camera.rotation();
  *angular_velocity = i_from_a * (turn.angle() * turn.axis()) / dt;
  *velocity = i_from_a * motion.translation() / dt;
}

CameraTwists TwistsOf(const std::vector<StampedPose>& poses) {
  CameraTwists twists;
  twists.angular_velocity.resize(poses.size());
  twists.velocity.resize(poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    CameraTwist(poses, static_cast<int>(i), &twists.angular_velocity[i], &twists.velocity[i]);
  }
  return twists;
}

Eigen::Vector2d UnrollPixel(const Eigen::Vector2d& pixel, const PinholeCamera& camera, double readout_s,
                            const Eigen::Vector3d& angular_velocity, const Eigen::Vector3d& velocity, double depth_m) {
  const double s = (pixel.y() - camera.cy) / std::max(camera.height, 1) * readout_s;
  if (s == 0.0) return pixel;
  const Eigen::Vector3d turn = s * angular_velocity;
  const double angle = turn.norm();
  const bool translates = depth_m > 0.0 && velocity.squaredNorm() > 0.0;
  if (!(angle > 0.0) && !translates) return pixel;
  const Eigen::Vector3d ray_row((pixel.x() - camera.cx) / camera.fx, (pixel.y() - camera.cy) / camera.fy, 1.0);
  Eigen::Vector3d p = angle > 0.0 ? Eigen::Vector3d(Eigen::AngleAxisd(angle, turn / angle) * ray_row) : ray_row;
  if (translates && p.z() > 1e-9) p = p * (depth_m / p.z()) + s * velocity;
  if (!(p.z() > 1e-9)) return pixel;  // cannot happen for the sub-degree turns of a readout
  return {camera.fx * p.x() / p.z() + camera.cx, camera.fy * p.y() / p.z() + camera.cy};
}

void UnrollTracks(const PinholeCamera& camera, double readout_s, const CameraTwists& twists,
                  const std::vector<Rigid3d>& world_from_camera, std::vector<Track>* tracks) {
  if (!(readout_s > 0.0)) return;
  const int num_frames = static_cast<int>(std::min(twists.angular_velocity.size(), twists.velocity.size()));
  for (Track& track : *tracks) {
    for (TrackObservation& o : track.observations) {
      if (o.frame < 0 || o.frame >= num_frames) continue;
      double depth = 0.0;
      const bool has_pose = o.frame < static_cast<int>(world_from_camera.size());
      if (has_pose && (o.has_point || track.has_point)) {
        depth = (world_from_camera[o.frame].inverse() * (o.has_point ? o.point_in_world : track.point_in_world)).z();
      }
      o.pixel =
          UnrollPixel(o.pixel, camera, readout_s, twists.angular_velocity[o.frame], twists.velocity[o.frame], depth);
    }
  }
}

}  // namespace rgbd
