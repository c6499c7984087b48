#include "worker/optimization/joint_optimization.h"

#include <ceres/ceres.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <memory>
#include <unordered_set>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "worker/optimization/cost_functions.h"

namespace rgbd {
namespace {

// Covariance of a depth point in its camera frame: sigma_z along the optical axis, sigma_lateral
// across it (a good approximation of the ray direction for the narrow Kinect field of view).
Eigen::Matrix3d PointCovariance(const Eigen::Vector3d& point, const JointOptimizationOptions& options) {
  const double z = std::max(point.z(), 1e-3);
  const double sigma_z = std::max(options.depth_noise_coefficient * z * z, options.min_depth_sigma_m);
  const double sigma_lateral = std::max(z * options.pixel_sigma_px / options.focal_length_px, 1e-5);
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  covariance(0, 0) = covariance(1, 1) = sigma_lateral * sigma_lateral;
  covariance(2, 2) = sigma_z * sigma_z;
  return covariance;
}

Eigen::Matrix<double, 6, 6> EdgeSqrtInformation(const OdometryEdge& edge, double scale) {
  Eigen::Matrix<double, 6, 6> sqrt_information = Eigen::Matrix<double, 6, 6>::Zero();
  const double sigma_t = std::max(edge.sigma_translation_m * scale, 1e-9);
  const double sigma_r = std::max(edge.sigma_rotation_rad * scale, 1e-9);
  for (int k = 0; k < 3; ++k) {
    sqrt_information(k, k) = 1.0 / sigma_t;
    sqrt_information(k + 3, k + 3) = 1.0 / sigma_r;
  }
  return sqrt_information;
}

ceres::LossFunction* MakeLoss(PointPairLoss loss, double scale) {
  switch (loss) {
    case PointPairLoss::kHuber:
      return new ceres::HuberLoss(scale);
    case PointPairLoss::kCauchy:
      return new ceres::CauchyLoss(scale);
    case PointPairLoss::kNone:
      break;
  }
  return nullptr;
}

struct PointPair {
  int frame_a = 0;
  int frame_b = 0;
  Eigen::Vector3d point_in_a;
  Eigen::Vector3d point_in_b;
  Eigen::Matrix3d sqrt_information;
};

}  // namespace

bool JointOptimizationOptions::Check(std::string* why) const {
  auto fail = [why](const std::string& message) {
    if (why != nullptr) *why = message;
    return false;
  };
  if (!(depth_noise_coefficient > 0)) return fail("depth_noise_coefficient must be > 0");
  if (!(min_depth_sigma_m > 0)) return fail("min_depth_sigma_m must be > 0");
  if (!(pixel_sigma_px > 0)) return fail("pixel_sigma_px must be > 0");
  if (!(focal_length_px > 0)) return fail("focal_length_px must be > 0");
  if (max_pair_offset < 1) return fail("max_pair_offset must be >= 1");
  if (!(loss_scale > 0)) return fail("loss_scale must be > 0");
  if (!(loop_loss_scale > 0)) return fail("loop_loss_scale must be > 0");
  if (!(loop_rejection_threshold > 0)) return fail("loop_rejection_threshold must be > 0");
  if (max_loop_rejection_rounds < 0) return fail("max_loop_rejection_rounds must be >= 0");
  if (!(odometry_sigma_scale > 0)) return fail("odometry_sigma_scale must be > 0");
  if (max_iterations < 1) return fail("max_iterations must be >= 1");
  if (num_threads < 1) return fail("num_threads must be >= 1");
  if (!(function_tolerance > 0)) return fail("function_tolerance must be > 0");
  for (size_t k = 1; k < problem_frames.size(); ++k) {
    if (problem_frames[k] <= problem_frames[k - 1]) return fail("problem_frames must be strictly ascending");
  }
  return true;
}

std::string JointOptimizationSummary::BriefReport() const {
  return absl::StrFormat(
      "joint optimization: %d of %d frames, %d residual blocks (%d point, %d odometry, %d loop), %d solves, %d "
      "iterations, cost %.6g -> %.6g, loops %d accepted / %d rejected, %s, %.3f s",
      num_problem_frames, num_frames, num_residual_blocks, num_point_residuals, num_odometry_residuals,
      num_loop_residuals, num_solves, num_iterations, initial_cost, final_cost, loops_accepted, loops_rejected,
      converged ? "converged" : "not converged", seconds);
}

Eigen::Matrix3d PointPairSqrtInformation(const Eigen::Vector3d& point_in_a,
                                         const Eigen::Matrix3d& world_from_a_rotation,
                                         const Eigen::Vector3d& point_in_b,
                                         const Eigen::Matrix3d& world_from_b_rotation,
                                         const JointOptimizationOptions& options) {
  const Eigen::Matrix3d covariance =
      world_from_a_rotation * PointCovariance(point_in_a, options) * world_from_a_rotation.transpose() +
      world_from_b_rotation * PointCovariance(point_in_b, options) * world_from_b_rotation.transpose();
  // Information = covariance^-1 = L^T L with L = (chol(covariance) lower)^-1.
  const Eigen::Matrix3d lower = covariance.llt().matrixL();
  return lower.inverse();
}

std::vector<OdometryEdge> ConsecutiveOdometryEdges(const std::vector<Rigid3d>& world_from_camera,
                                                   double sigma_translation_m, double sigma_rotation_rad) {
  std::vector<OdometryEdge> edges;
  for (size_t k = 1; k < world_from_camera.size(); ++k) {
    OdometryEdge edge;
    edge.frame_a = static_cast<int>(k - 1);
    edge.frame_b = static_cast<int>(k);
    edge.a_from_b = world_from_camera[k - 1].inverse() * world_from_camera[k];
    edge.sigma_translation_m = sigma_translation_m;
    edge.sigma_rotation_rad = sigma_rotation_rad;
    edges.push_back(edge);
  }
  return edges;
}

absl::StatusOr<JointOptimizationResult> OptimizeTrajectory(const std::vector<Rigid3d>& initial_world_from_camera,
                                                           const std::vector<Track>& tracks,
                                                           const std::vector<OdometryEdge>& odometry_edges,
                                                           const std::vector<LoopEdge>& loop_edges,
                                                           const JointOptimizationOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(absl::StrCat("joint optimization options: ", why));
  const int num_frames = static_cast<int>(initial_world_from_camera.size());
  if (num_frames == 0) return absl::InvalidArgumentError("joint optimization: no poses");
  auto in_range = [num_frames](int frame) { return frame >= 0 && frame < num_frames; };

  // Problem frames and their slots.
  std::vector<int> problem_frames = options.problem_frames;
  if (problem_frames.empty()) {
    for (int k = 0; k < num_frames; ++k) problem_frames.push_back(k);
  }
  for (int frame : problem_frames) {
    if (!in_range(frame)) return absl::InvalidArgumentError(absl::StrCat("problem frame ", frame, " out of range"));
  }
  std::vector<int> slot_of(num_frames, -1);
  for (size_t s = 0; s < problem_frames.size(); ++s) slot_of[problem_frames[s]] = static_cast<int>(s);

  // Eq. 12 pairs from the tracks.
  std::vector<PointPair> track_pairs;
  for (const Track& track : tracks) {
    std::vector<const TrackObservation*> observations;
    for (const TrackObservation& observation : track.observations) {
      if (!in_range(observation.frame)) {
        return absl::InvalidArgumentError(absl::StrCat("track observation frame ", observation.frame, " out of range"));
      }
      if (observation.has_point && slot_of[observation.frame] >= 0) observations.push_back(&observation);
    }
    std::sort(observations.begin(), observations.end(),
              [](const TrackObservation* a, const TrackObservation* b) { return a->frame < b->frame; });
    for (size_t i = 0; i < observations.size(); ++i) {
      for (size_t j = i + 1; j < observations.size() && j <= i + options.max_pair_offset; ++j) {
        const Rigid3d& world_from_a = initial_world_from_camera[observations[i]->frame];
        const Rigid3d& world_from_b = initial_world_from_camera[observations[j]->frame];
        if (observations[i]->frame == observations[j]->frame) continue;
        PointPair pair;
        pair.frame_a = observations[i]->frame;
        pair.frame_b = observations[j]->frame;
        pair.point_in_a = world_from_a.inverse() * observations[i]->point_in_world;
        pair.point_in_b = world_from_b.inverse() * observations[j]->point_in_world;
        if (pair.point_in_a.z() <= 0 || pair.point_in_b.z() <= 0) continue;
        pair.sqrt_information = PointPairSqrtInformation(pair.point_in_a, world_from_a.rotation(), pair.point_in_b,
                                                         world_from_b.rotation(), options);
        track_pairs.push_back(pair);
      }
    }
  }

  // Odometry edges among the problem frames; consecutive problem frames without a direct edge get
  // one composed from the initial poses, its sigmas grown with the square root of the gap.
  std::vector<OdometryEdge> edges;
  double default_sigma_t = 0.01, default_sigma_r = 0.01;
  if (!odometry_edges.empty()) {
    std::vector<double> sigmas_t, sigmas_r;
    for (const OdometryEdge& edge : odometry_edges) {
      if (!in_range(edge.frame_a) || !in_range(edge.frame_b) || edge.frame_a == edge.frame_b) {
        return absl::InvalidArgumentError(
            absl::StrCat("odometry edge ", edge.frame_a, " -> ", edge.frame_b, " names a frame out of range"));
      }
      sigmas_t.push_back(edge.sigma_translation_m);
      sigmas_r.push_back(edge.sigma_rotation_rad);
      if (slot_of[edge.frame_a] >= 0 && slot_of[edge.frame_b] >= 0) edges.push_back(edge);
    }
    std::nth_element(sigmas_t.begin(), sigmas_t.begin() + sigmas_t.size() / 2, sigmas_t.end());
    std::nth_element(sigmas_r.begin(), sigmas_r.begin() + sigmas_r.size() / 2, sigmas_r.end());
    default_sigma_t = sigmas_t[sigmas_t.size() / 2];
    default_sigma_r = sigmas_r[sigmas_r.size() / 2];
  }
  auto PairKey = [](int a, int b) { return (static_cast<int64_t>(std::min(a, b)) << 32) | std::max(a, b); };
  std::unordered_set<int64_t> connected;
  for (const OdometryEdge& edge : edges) connected.insert(PairKey(edge.frame_a, edge.frame_b));
  for (size_t s = 1; s < problem_frames.size(); ++s) {
    const int a = problem_frames[s - 1], b = problem_frames[s];
    // No odometry at all: the points alone constrain the poses.
    if (odometry_edges.empty() || connected.count(PairKey(a, b)) > 0) continue;
    OdometryEdge edge;
    edge.frame_a = a;
    edge.frame_b = b;
    edge.a_from_b = initial_world_from_camera[a].inverse() * initial_world_from_camera[b];
    edge.sigma_translation_m = default_sigma_t * std::sqrt(static_cast<double>(b - a));
    edge.sigma_rotation_rad = default_sigma_r * std::sqrt(static_cast<double>(b - a));
    edges.push_back(edge);
  }

  // Loop edges' pairs.
  std::vector<std::vector<PointPair>> loop_pairs(loop_edges.size());
  std::vector<bool> loop_active(loop_edges.size(), false);
  JointOptimizationResult result;
  result.loop_accepted.assign(loop_edges.size(), false);
  for (size_t l = 0; l < loop_edges.size(); ++l) {
    const LoopEdge& loop = loop_edges[l];
    if (!in_range(loop.frame_a) || !in_range(loop.frame_b) || loop.points_in_a.size() != loop.points_in_b.size()) {
      return absl::InvalidArgumentError(absl::StrCat("loop edge ", l, " is malformed"));
    }
    if (slot_of[loop.frame_a] < 0 || slot_of[loop.frame_b] < 0 || loop.frame_a == loop.frame_b) continue;
    const Eigen::Matrix3d& rotation_a = initial_world_from_camera[loop.frame_a].rotation();
    const Eigen::Matrix3d& rotation_b = initial_world_from_camera[loop.frame_b].rotation();
    for (size_t i = 0; i < loop.points_in_a.size(); ++i) {
      if (loop.points_in_a[i].z() <= 0 || loop.points_in_b[i].z() <= 0) continue;
      PointPair pair;
      pair.frame_a = loop.frame_a;
      pair.frame_b = loop.frame_b;
      pair.point_in_a = loop.points_in_a[i];
      pair.point_in_b = loop.points_in_b[i];
      pair.sqrt_information =
          PointPairSqrtInformation(pair.point_in_a, rotation_a, pair.point_in_b, rotation_b, options);
      loop_pairs[l].push_back(pair);
    }
    loop_active[l] = !loop_pairs[l].empty();
  }

  std::unique_ptr<ceres::LossFunction> point_loss(MakeLoss(options.loss, options.loss_scale));
  std::unique_ptr<ceres::LossFunction> loop_loss(MakeLoss(options.loss, options.loop_loss_scale));
  JointOptimizationSummary& summary = result.summary;
  summary.num_frames = num_frames;
  summary.num_problem_frames = static_cast<int>(problem_frames.size());

  std::vector<PoseBlock> blocks;
  for (int round = 0;; ++round) {
    blocks.clear();
    for (int frame : problem_frames) blocks.push_back(ToBlock(initial_world_from_camera[frame]));
    ceres::Problem::Options problem_options;
    problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    ceres::Problem problem(problem_options);
    ceres::EigenQuaternionManifold quaternion_manifold;
    for (PoseBlock& block : blocks) {
      problem.AddParameterBlock(block.rotation, 4, &quaternion_manifold);
      problem.AddParameterBlock(block.translation, 3);
    }
    auto add_pair = [&](const PointPair& pair, ceres::LossFunction* loss) {
      PoseBlock& a = blocks[slot_of[pair.frame_a]];
      PoseBlock& b = blocks[slot_of[pair.frame_b]];
      problem.AddResidualBlock(PointMatchError::Create(pair.point_in_a, pair.point_in_b, pair.sqrt_information), loss,
                               a.rotation, a.translation, b.rotation, b.translation);
    };
    summary.num_point_residuals = static_cast<int>(track_pairs.size());
    for (const PointPair& pair : track_pairs) add_pair(pair, point_loss.get());
    summary.num_odometry_residuals = static_cast<int>(edges.size());
    for (const OdometryEdge& edge : edges) {
      PoseBlock& a = blocks[slot_of[edge.frame_a]];
      PoseBlock& b = blocks[slot_of[edge.frame_b]];
      problem.AddResidualBlock(
          RelativePoseError::Create(edge.a_from_b, EdgeSqrtInformation(edge, options.odometry_sigma_scale)), nullptr,
          a.rotation, a.translation, b.rotation, b.translation);
    }
    summary.num_loop_residuals = 0;
    for (size_t l = 0; l < loop_edges.size(); ++l) {
      if (!loop_active[l]) continue;
      for (const PointPair& pair : loop_pairs[l]) add_pair(pair, loop_loss.get());
      summary.num_loop_residuals += static_cast<int>(loop_pairs[l].size());
    }
    if (options.gauge == GaugeFixing::kFixFirstFrame) {
      problem.SetParameterBlockConstant(blocks[0].rotation);
      problem.SetParameterBlockConstant(blocks[0].translation);
    }
    summary.num_residual_blocks = problem.NumResidualBlocks();

    ceres::Solver::Options solver_options;
    solver_options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    solver_options.max_num_iterations = options.max_iterations;
    solver_options.num_threads = options.num_threads;
    solver_options.function_tolerance = options.function_tolerance;
    solver_options.logging_type = ceres::SILENT;
    ceres::Solver::Summary solver_summary;
    if (problem.NumResidualBlocks() > 0) ceres::Solve(solver_options, &problem, &solver_summary);
    if (summary.num_solves == 0) summary.initial_cost = solver_summary.initial_cost;
    summary.final_cost = solver_summary.final_cost;
    summary.num_iterations += static_cast<int>(solver_summary.iterations.size());
    summary.converged = solver_summary.termination_type == ceres::CONVERGENCE;
    ++summary.num_solves;

    // Loop verification against the solved poses: median whitened residual per active loop.
    std::vector<double> loop_error(loop_edges.size(), 0.0);
    double worst = 0.0;
    for (size_t l = 0; l < loop_edges.size(); ++l) {
      if (!loop_active[l]) continue;
      const Rigid3d world_from_a = FromBlock(blocks[slot_of[loop_edges[l].frame_a]]);
      const Rigid3d world_from_b = FromBlock(blocks[slot_of[loop_edges[l].frame_b]]);
      std::vector<double> errors;
      for (const PointPair& pair : loop_pairs[l]) {
        errors.push_back(
            (pair.sqrt_information * (world_from_a * pair.point_in_a - world_from_b * pair.point_in_b)).norm());
      }
      std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
      loop_error[l] = errors[errors.size() / 2];
      worst = std::max(worst, loop_error[l]);
    }
    bool rejected_any = false;
    if (round < options.max_loop_rejection_rounds) {
      for (size_t l = 0; l < loop_edges.size(); ++l) {
        // Only the clearly worst edges go in one round: a false loop that dragged the map can make
        // true loops look bad too; they recover once it is gone.
        if (loop_active[l] && loop_error[l] > options.loop_rejection_threshold && loop_error[l] >= 0.5 * worst) {
          loop_active[l] = false;
          rejected_any = true;
        }
      }
    }
    if (!rejected_any) break;
  }

  summary.loops_accepted = 0;
  summary.loops_rejected = 0;
  for (size_t l = 0; l < loop_edges.size(); ++l) {
    result.loop_accepted[l] = loop_active[l];
    (loop_active[l] ? summary.loops_accepted : summary.loops_rejected) += 1;
  }

  // Every frame's pose: problem frames from the solve, the others composed onto the nearest
  // problem frame before them (or the first one).
  result.world_from_camera.resize(num_frames);
  int anchor = -1;
  for (int frame = 0; frame < num_frames; ++frame) {
    if (slot_of[frame] >= 0) {
      anchor = frame;
      result.world_from_camera[frame] = FromBlock(blocks[slot_of[frame]]);
      continue;
    }
    const int reference = anchor >= 0 ? anchor : problem_frames.front();
    result.world_from_camera[frame] =
        Orthonormalized(FromBlock(blocks[slot_of[reference]]) * initial_world_from_camera[reference].inverse() *
                        initial_world_from_camera[frame]);
  }
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace rgbd
