#include "tests/testing/synthetic_scene.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include <opencv2/imgproc.hpp>

namespace rgbd::testing {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Slab test for a ray against an axis-aligned box. Returns the entry and exit distances.
bool IntersectBox(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, const Eigen::Vector3d& lo,
                  const Eigen::Vector3d& hi, double* t_near, double* t_far) {
  double t0 = -kInf, t1 = kInf;
  for (int axis = 0; axis < 3; ++axis) {
    if (std::abs(direction[axis]) < 1e-15) {
      if (origin[axis] < lo[axis] || origin[axis] > hi[axis]) return false;
      continue;
    }
    double a = (lo[axis] - origin[axis]) / direction[axis];
    double b = (hi[axis] - origin[axis]) / direction[axis];
    if (a > b) std::swap(a, b);
    t0 = std::max(t0, a);
    t1 = std::min(t1, b);
  }
  if (t0 > t1) return false;
  *t_near = t0;
  *t_far = t1;
  return true;
}

// Integer hash of a lattice cell, for the procedural texture.
uint32_t HashCell(int64_t x, int64_t y, int64_t z) {
  uint64_t h = static_cast<uint64_t>(x) * 0x9E3779B97F4A7C15ull ^ static_cast<uint64_t>(y) * 0xC2B2AE3D27D4EB4Full ^
               static_cast<uint64_t>(z) * 0x165667B19E3779F9ull;
  h ^= h >> 29;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 32;
  return static_cast<uint32_t>(h);
}

double DistanceToBoxSurface(const Eigen::Vector3d& p, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  const Eigen::Vector3d center = 0.5 * (lo + hi), half = 0.5 * (hi - lo);
  const Eigen::Vector3d q = (p - center).cwiseAbs() - half;
  const double outside = q.cwiseMax(0.0).norm();
  const double inside = std::min(q.maxCoeff(), 0.0);
  return std::abs(outside + inside);
}

}  // namespace

SyntheticScene::SyntheticScene(SyntheticSceneOptions options) : options_(std::move(options)) {}

RgbdCalibration SyntheticScene::calibration() const {
  RgbdCalibration calibration;
  calibration.color = options_.camera;
  calibration.depth = options_.camera;
  calibration.depth_units_per_metre = options_.depth_units_per_metre;
  calibration.depth_registered_to_color = true;
  calibration.source = "dataset";
  calibration.source_detail = "the synthetic scene's exact camera";
  return calibration;
}

double SyntheticScene::CastRay(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) const {
  double best = -1.0;
  double t_near, t_far;
  // The room is seen from inside: the exit distance.
  if (IntersectBox(origin, direction, options_.room_min, options_.room_max, &t_near, &t_far) && t_far > 0) {
    best = t_far;
  }
  for (const SyntheticBox& box : options_.boxes) {
    if (IntersectBox(origin, direction, box.min_corner, box.max_corner, &t_near, &t_far) && t_near > 1e-9 &&
        (best < 0 || t_near < best)) {
      best = t_near;
    }
  }
  return best;
}

double SyntheticScene::DistanceToSurface(const Eigen::Vector3d& point) const {
  double best = DistanceToBoxSurface(point, options_.room_min, options_.room_max);
  for (const SyntheticBox& box : options_.boxes) {
    best = std::min(best, DistanceToBoxSurface(point, box.min_corner, box.max_corner));
  }
  return best;
}

Eigen::Vector3d SyntheticScene::TextureAt(const Eigen::Vector3d& point) const {
  // Two octaves of hashed cells blended smoothly: rich in corners for SIFT and in gradients for a
  // photometric term, identical from every viewpoint.
  Eigen::Vector3d colour = Eigen::Vector3d::Zero();
  double amplitude = 1.0, total = 0.0;
  double scale = options_.texture_scale;
  for (int octave = 0; octave < options_.texture_octaves; ++octave) {
    const Eigen::Vector3d cell = point / scale;
    const int64_t cx = static_cast<int64_t>(std::floor(cell.x()));
    const int64_t cy = static_cast<int64_t>(std::floor(cell.y()));
    const int64_t cz = static_cast<int64_t>(std::floor(cell.z()));
    const uint32_t h = HashCell(cx + 1000 * octave, cy, cz);
    colour += amplitude * Eigen::Vector3d(h & 0xFF, (h >> 8) & 0xFF, (h >> 16) & 0xFF);
    total += amplitude;
    amplitude *= 0.5;
    scale *= 0.37;
  }
  return colour / total;
}

RgbdFrame SyntheticScene::Render(const Rigid3d& world_from_camera, int frame_index, double timestamp) const {
  const PinholeCamera& camera = options_.camera;
  RgbdFrame frame;
  frame.index = frame_index;
  frame.color_timestamp = frame.depth_timestamp = timestamp;
  frame.color = cv::Mat(camera.height, camera.width, CV_8UC3, cv::Scalar(0, 0, 0));
  frame.depth = cv::Mat(camera.height, camera.width, CV_16UC1, cv::Scalar(0));
  std::mt19937_64 rng(options_.seed * 1000003ull + static_cast<uint64_t>(frame_index));
  std::normal_distribution<double> gaussian(0.0, 1.0);
  const Eigen::Vector3d origin = world_from_camera.translation();
  for (int v = 0; v < camera.height; ++v) {
    auto* colour_row = frame.color.ptr<cv::Vec3b>(v);
    auto* depth_row = frame.depth.ptr<uint16_t>(v);
    for (int u = 0; u < camera.width; ++u) {
      const Eigen::Vector3d ray_in_camera = camera.Unproject({u, v}, 1.0);  // z = 1
      const Eigen::Vector3d direction = (world_from_camera.linear() * ray_in_camera).normalized();
      const double distance = CastRay(origin, direction);
      if (distance <= 0) continue;
      const Eigen::Vector3d hit = origin + distance * direction;
      const Eigen::Vector3d bgr = TextureAt(hit);
      colour_row[u] = cv::Vec3b(static_cast<uint8_t>(bgr.x()), static_cast<uint8_t>(bgr.y()),
                                static_cast<uint8_t>(bgr.z()));
      double z = distance / ray_in_camera.norm();  // depth along the optical axis
      if (options_.max_depth > 0 && z > options_.max_depth) continue;
      if (options_.depth_noise_sigma_at_1m > 0) z += options_.depth_noise_sigma_at_1m * z * z * gaussian(rng);
      const double raw = std::round(z * options_.depth_units_per_metre);
      if (raw > 0 && raw < 65535) depth_row[u] = static_cast<uint16_t>(raw);
    }
  }
  if (options_.hole_fraction > 0) {
    // Round blobs of missing depth, radius 5-25 px, until the share is reached.
    const double target = options_.hole_fraction * camera.width * camera.height;
    std::uniform_int_distribution<int> pick_u(0, camera.width - 1), pick_v(0, camera.height - 1), pick_r(5, 25);
    double removed = 0;
    while (removed < target) {
      const int r = pick_r(rng);
      cv::circle(frame.depth, cv::Point(pick_u(rng), pick_v(rng)), r, cv::Scalar(0), cv::FILLED);
      removed += M_PI * r * r;
    }
  }
  return frame;
}

std::vector<Rigid3d> CircularTrajectory(int frames, double radius, double turns) {
  std::vector<Rigid3d> poses;
  poses.reserve(frames);
  const Eigen::Vector3d center(0.0, 0.0, 1.4);
  for (int i = 0; i < frames; ++i) {
    const double s = frames > 1 ? static_cast<double>(i) / (frames - 1) : 0.0;
    const double angle = 2.0 * M_PI * turns * s;
    const Eigen::Vector3d position = center + radius * Eigen::Vector3d(std::cos(angle), std::sin(angle), 0.0) +
                                     Eigen::Vector3d(0, 0, 0.05 * std::sin(6.0 * angle));
    // Look outward (away from the centre), slightly down, with a small roll wobble.
    const Eigen::Vector3d forward =
        Eigen::Vector3d(std::cos(angle + 0.3), std::sin(angle + 0.3), -0.25 + 0.05 * std::cos(4 * angle)).normalized();
    const Eigen::Vector3d up_world = Eigen::Vector3d::UnitZ();
    const Eigen::Vector3d right = forward.cross(up_world).normalized();
    const Eigen::Vector3d down = forward.cross(right).normalized();
    Rigid3d world_from_camera = Rigid3d::Identity();
    world_from_camera.linear().col(0) = right;
    world_from_camera.linear().col(1) = down;
    world_from_camera.linear().col(2) = forward;
    world_from_camera.linear() =
        world_from_camera.linear() * Eigen::AngleAxisd(0.03 * std::sin(5 * angle), Eigen::Vector3d::UnitZ()).toRotationMatrix();
    world_from_camera.translation() = position;
    poses.push_back(world_from_camera);
  }
  return poses;
}

}  // namespace rgbd::testing
