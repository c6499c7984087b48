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

std::vector<Eigen::Vector3d> AngularVelocities(const std::vector<StampedPose>& poses) {
  std::vector<Eigen::Vector3d> angular_velocity(poses.size());
  Eigen::Vector3d velocity;
  for (size_t i = 0; i < poses.size(); ++i) CameraTwist(poses, static_cast<int>(i), &angular_velocity[i], &velocity);
  return angular_velocity;
}

Eigen::Vector2d UnrollPixel(const Eigen::Vector2d& pixel, const PinholeCamera& camera, double readout_s,
                            const Eigen::Vector3d& angular_velocity) {
  const double s = (pixel.y() - camera.cy) / std::max(camera.height, 1) * readout_s;
  const Eigen::Vector3d turn = s * angular_velocity;
  const double angle = turn.norm();
  if (!(angle > 0.0)) return pixel;
  const Eigen::Vector3d ray_row((pixel.x() - camera.cx) / camera.fx, (pixel.y() - camera.cy) / camera.fy, 1.0);
  const Eigen::Vector3d ray = Eigen::AngleAxisd(angle, turn / angle) * ray_row;
  if (!(ray.z() > 1e-9)) return pixel;  // cannot happen for the sub-degree turns of a readout
  return {camera.fx * ray.x() / ray.z() + camera.cx, camera.fy * ray.y() / ray.z() + camera.cy};
}

void UnrollTracks(const PinholeCamera& camera, double readout_s, const std::vector<Eigen::Vector3d>& angular_velocity,
                  std::vector<Track>* tracks) {
  if (!(readout_s > 0.0)) return;
  for (Track& track : *tracks) {
    for (TrackObservation& o : track.observations) {
      if (o.frame < 0 || o.frame >= static_cast<int>(angular_velocity.size())) continue;
      o.pixel = UnrollPixel(o.pixel, camera, readout_s, angular_velocity[o.frame]);
    }
  }
}

}  // namespace rgbd
