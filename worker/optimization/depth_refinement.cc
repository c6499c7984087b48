#include "worker/optimization/depth_refinement.h"

#include <ceres/ceres.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <memory>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "worker/features/rolling_shutter.h"
#include "worker/optimization/cost_functions.h"

namespace rgbd {
namespace {

// Metres in front of a camera below which a landmark is not observed there (see its use).
constexpr double kMinLandmarkDepth = 0.05;

// Passes each Levenberg-Marquardt iteration on to RefinementOptions::on_iteration, counting on
// from the iterations of the solves before, and aborts the solve when it answers false.
class IterationReporter : public ceres::IterationCallback {
 public:
  IterationReporter(const std::function<bool(int)>& callback, int before) : callback_(callback), before_(before) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& iteration) override {
    if (!callback_ || callback_(before_ + iteration.iteration)) return ceres::SOLVER_CONTINUE;
    stopped_ = true;
    return ceres::SOLVER_ABORT;
  }
  bool stopped() const { return stopped_; }

 private:
  const std::function<bool(int)>& callback_;
  const int before_;
  bool stopped_ = false;
};

// One track observation in the problem.
struct Observation {
  int frame = 0;
  int landmark = 0;
  Eigen::Vector2d pixel{0, 0};
  bool has_depth = false;
  double depth_z = 0.0;  // measured depth along the optical axis of the depth-instant camera
  bool reprojection_active = true;
  bool depth_active = true;
  ceres::ResidualBlockId reprojection_block = nullptr;
  ceres::ResidualBlockId depth_block = nullptr;
};

double Median(std::vector<double> values) {
  if (values.empty()) return 0.0;
  std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
  return values[values.size() / 2];
}

// The whitened residual norm of one block at the current parameters.
double BlockNorm(const ceres::Problem& problem, ceres::ResidualBlockId block) {
  double cost = 0.0;
  double residuals[3] = {0.0, 0.0, 0.0};  // the largest block here (PointMatchError) has 3
  if (!problem.EvaluateResidualBlock(block, /*apply_loss_function=*/false, &cost, residuals, nullptr)) {
    return std::numeric_limits<double>::infinity();
  }
  return std::sqrt(2.0 * cost);
}

}  // namespace

bool RefinementOptions::Check(std::string* why) const {
  auto fail = [why](const std::string& message) {
    if (why != nullptr) *why = message;
    return false;
  };
  if (!(pixel_sigma_px > 0)) return fail("pixel_sigma_px must be > 0");
  if (!(depth_noise_coefficient > 0)) return fail("depth_noise_coefficient must be > 0");
  if (!(min_depth_sigma_m > 0)) return fail("min_depth_sigma_m must be > 0");
  if (!(max_depth_m > 0)) return fail("max_depth_m must be > 0");
  if (!(loss_scale > 0)) return fail("loss_scale must be > 0");
  if (!use_depth && !use_reprojection) return fail("use_depth or use_reprojection must be set");
  if (min_track_views < 2) return fail("min_track_views must be >= 2");
  if (!(outlier_sigmas > 0)) return fail("outlier_sigmas must be > 0");
  if (outlier_rounds < 0) return fail("outlier_rounds must be >= 0");
  if (!(max_readout_s >= 0)) return fail("max_readout_s must be >= 0");
  if (color_row_readout_s < 0 || color_row_readout_s > max_readout_s) {
    return fail("color_row_readout_s must be in [0, max_readout_s]");
  }
  if (window_first_frame < 0) return fail("window_first_frame must be >= 0");
  if (!(loop_loss_scale > 0)) return fail("loop_loss_scale must be > 0");
  if (!(loop_switch_weight > 0)) return fail("loop_switch_weight must be > 0");
  if (max_iterations < 1) return fail("max_iterations must be >= 1");
  if (num_threads < 1) return fail("num_threads must be >= 1");
  return true;
}

nlohmann::json RefinementSummary::ToJson() const {
  return {{"method", "joint RGB-D refinement (reprojection + depth range + ICP priors + loop edges)"},
          {"frames", num_frames},
          {"free_frames", num_free_frames},
          {"landmarks", num_landmarks},
          {"reprojection_residuals", num_reprojection_residuals},
          {"depth_residuals", num_depth_residuals},
          {"odometry_residuals", num_odometry_residuals},
          {"odometry_information_priors", num_information_priors},
          {"loop_residuals", num_loop_residuals},
          {"loops_accepted", loops_accepted},
          {"loops_rejected", loops_rejected},
          {"residual_blocks", num_residual_blocks},
          {"observations_rejected", observations_rejected},
          {"solves", num_solves},
          {"iterations", num_iterations},
          {"initial_cost", initial_cost},
          {"final_cost", final_cost},
          {"converged", converged},
          {"readout_s", readout_s},
          {"median_reprojection_px_before", median_reprojection_px_before},
          {"median_reprojection_px_after", median_reprojection_px_after},
          {"seconds", seconds}};
}

std::string RefinementSummary::BriefReport() const {
  return absl::StrFormat(
      "refinement: %d of %d frames, %d landmarks, %d reprojection + %d depth + %d odometry + %d loop residuals, %d "
      "rejected, loops %d accepted / %d rejected, %d solves, %d iterations, cost %.6g -> %.6g, median reprojection "
      "%.2f -> %.2f px, %s, %.2f s",
      num_free_frames, num_frames, num_landmarks, num_reprojection_residuals, num_depth_residuals,
      num_odometry_residuals, num_loop_residuals, observations_rejected, loops_accepted, loops_rejected, num_solves,
      num_iterations, initial_cost, final_cost, median_reprojection_px_before, median_reprojection_px_after,
      converged ? "converged" : "not converged", seconds);
}

absl::StatusOr<TrajectoryRefinement> RefineDepthTrajectory(const RgbFrontEndResult& front_end,
                                                           const std::vector<StampedPose>& odometry,
                                                           const RgbdCalibration& calibration,
                                                           const RefinementOptions& options,
                                                           const std::vector<LoopEdge>& loops) {
  const auto start = std::chrono::steady_clock::now();
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(absl::StrCat("refinement options: ", why));
  const int num_frames = static_cast<int>(odometry.size());
  if (num_frames == 0) return absl::InvalidArgumentError("refinement: no poses");
  if (!front_end.world_from_camera.empty() && static_cast<int>(front_end.world_from_camera.size()) != num_frames) {
    return absl::InvalidArgumentError(absl::StrCat("refinement: ", front_end.world_from_camera.size(),
                                                   " front-end poses for ", num_frames, " odometry poses"));
  }
  const bool has_initial = !options.initial_world_from_depth.empty();
  if (has_initial && static_cast<int>(options.initial_world_from_depth.size()) != num_frames) {
    return absl::InvalidArgumentError(absl::StrCat("refinement: ", options.initial_world_from_depth.size(),
                                                   " initial poses for ", num_frames, " odometry poses"));
  }
  const Rigid3d depth_from_color = calibration.color_from_depth.inverse();

  // Fixed per frame: the colour camera at the colour instant relative to the depth camera at the
  // depth instant, from the initial poses (the front end's re-timed colour poses).
  std::vector<Rigid3d> depth_from_color_time(num_frames, depth_from_color);
  for (int i = 0; i < num_frames && !front_end.world_from_camera.empty(); ++i) {
    depth_from_color_time[i] = odometry[i].world_from_camera.inverse() * front_end.world_from_camera[i];
  }
  const int first_free = options.gauge == GaugeFixing::kFixFirstFrame ? std::max(1, options.window_first_frame)
                                                                      : options.window_first_frame;
  // The colour camera's twist per frame (initial colour poses at the colour instants), for the
  // rolling shutter.
  std::vector<StampedPose> initial_color(num_frames);
  for (int i = 0; i < num_frames; ++i) {
    initial_color[i] = {odometry[i].timestamp, odometry[i].world_from_camera * depth_from_color_time[i]};
  }
  std::vector<Eigen::Vector3d> angular_velocity(num_frames), velocity(num_frames);
  for (int i = 0; i < num_frames; ++i) CameraTwist(initial_color, i, &angular_velocity[i], &velocity[i]);
  double readout = options.color_row_readout_s;
  const PinholeCamera& camera = front_end.camera;

  // Landmarks and observations.
  std::vector<Eigen::Vector3d> landmarks;
  std::vector<Observation> observations;
  for (const Track& track : front_end.tracks) {
    if (!track.has_point) continue;
    std::vector<Observation> track_observations;
    bool in_window = false;
    for (const TrackObservation& o : track.observations) {
      if (o.frame < 0 || o.frame >= num_frames) {
        return absl::InvalidArgumentError(absl::StrCat("refinement: track observation frame ", o.frame));
      }
      Observation observation;
      observation.frame = o.frame;
      observation.landmark = static_cast<int>(landmarks.size());
      observation.pixel = o.pixel;
      if (o.has_point) {
        // The depth point in the colour camera at the depth instant (eq. 10 inverted through the
        // pose the front end used).
        const Eigen::Vector3d p = (odometry[o.frame].world_from_camera * depth_from_color).inverse() * o.point_in_world;
        observation.has_depth = p.z() > 0 && p.z() <= options.max_depth_m;
        observation.depth_z = p.z();
      }
      observation.reprojection_active = options.use_reprojection;
      observation.depth_active = options.use_depth && observation.has_depth;
      if (!observation.reprojection_active && !observation.depth_active) continue;
      in_window |= o.frame >= first_free;
      track_observations.push_back(observation);
    }
    if (!in_window || static_cast<int>(track_observations.size()) < options.min_track_views) continue;
    if (has_initial) {
      // Each depth point moved by its own frame's correction (initial * odometry^-1), then averaged
      // as the front end averaged them; a track without depth points follows its last frame's.
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      int count = 0;
      for (const TrackObservation& o : track.observations) {
        if (!o.has_point) continue;
        sum += options.initial_world_from_depth[o.frame] *
               (odometry[o.frame].world_from_camera.inverse() * o.point_in_world);
        ++count;
      }
      const int f = track_observations.back().frame;
      landmarks.push_back(count > 0
                              ? Eigen::Vector3d(sum / count)
                              : Eigen::Vector3d(options.initial_world_from_depth[f] *
                                                (odometry[f].world_from_camera.inverse() * track.point_in_world)));
    } else {
      landmarks.push_back(track.point_in_world);
    }
    // A landmark at or behind one of its cameras' image planes cannot be projected there (the
    // reprojection cost fails, and with it the whole solve at its start point). It happens with
    // two-view tracks between frames at identical poses, e.g. a duplicated depth frame (7-Scenes
    // chess repeats some): the rays meet at the camera centre.
    const Eigen::Vector3d& landmark = landmarks.back();
    std::erase_if(track_observations, [&](const Observation& o) {
      const Rigid3d& world_from_depth =
          has_initial ? options.initial_world_from_depth[o.frame] : odometry[o.frame].world_from_camera;
      return !(((world_from_depth * depth_from_color_time[o.frame]).inverse() * landmark).z() > kMinLandmarkDepth);
    });
    if (static_cast<int>(track_observations.size()) < options.min_track_views) {
      landmarks.pop_back();
      continue;
    }
    observations.insert(observations.end(), track_observations.begin(), track_observations.end());
  }

  // Loop edges: their point pairs moved into the depth cameras (the pose blocks' frames), whitened
  // with the depth noise of both points at the initial rotations. A loop between two held frames
  // constrains nothing and is left out.
  JointOptimizationOptions noise;
  noise.depth_noise_coefficient = options.depth_noise_coefficient;
  noise.min_depth_sigma_m = options.min_depth_sigma_m;
  noise.pixel_sigma_px = options.pixel_sigma_px;
  noise.focal_length_px = front_end.camera.fx;
  struct LoopPair {
    Eigen::Vector3d in_a, in_b;  // depth camera frames
    Eigen::Matrix3d sqrt_information;
  };
  std::vector<std::vector<LoopPair>> loop_pairs(loops.size());
  std::vector<bool> loop_active(loops.size(), false);
  for (size_t l = 0; l < loops.size(); ++l) {
    const LoopEdge& loop = loops[l];
    if (loop.frame_a < 0 || loop.frame_a >= num_frames || loop.frame_b < 0 || loop.frame_b >= num_frames ||
        loop.frame_a == loop.frame_b || loop.points_in_a.size() != loop.points_in_b.size()) {
      return absl::InvalidArgumentError(absl::StrCat("refinement: loop edge ", l, " is malformed"));
    }
    if (loop.frame_a < first_free && loop.frame_b < first_free) continue;
    const Eigen::Matrix3d rotation_a =
        odometry[loop.frame_a].world_from_camera.rotation() * depth_from_color.rotation();
    const Eigen::Matrix3d rotation_b =
        odometry[loop.frame_b].world_from_camera.rotation() * depth_from_color.rotation();
    for (size_t k = 0; k < loop.points_in_a.size(); ++k) {
      if (!(loop.points_in_a[k].z() > 0) || !(loop.points_in_b[k].z() > 0)) continue;
      loop_pairs[l].push_back(
          {depth_from_color * loop.points_in_a[k], depth_from_color * loop.points_in_b[k],
           PointPairSqrtInformation(loop.points_in_a[k], rotation_a, loop.points_in_b[k], rotation_b, noise)});
    }
    loop_active[l] = !loop_pairs[l].empty();
  }
  std::unique_ptr<ceres::LossFunction> loop_loss(new ceres::HuberLoss(options.loop_loss_scale));

  std::vector<PoseBlock> poses;
  for (int i = 0; i < num_frames; ++i) {
    poses.push_back(ToBlock(has_initial ? options.initial_world_from_depth[i] : odometry[i].world_from_camera));
  }
  int summary_information_frames = 0;
  std::unique_ptr<ceres::LossFunction> loss;
  if (options.loss == FeatureLoss::kCauchy) {
    loss = std::make_unique<ceres::CauchyLoss>(options.loss_scale);
  } else {
    loss = std::make_unique<ceres::HuberLoss>(options.loss_scale);
  }
  const bool with_odometry = options.odometry_sigma_translation_m > 0 && options.odometry_sigma_rotation_deg > 0;
  Eigen::Matrix<double, 6, 6> odometry_sqrt_information = Eigen::Matrix<double, 6, 6>::Zero();
  if (with_odometry) {
    for (int k = 0; k < 3; ++k) {
      odometry_sqrt_information(k, k) = 1.0 / options.odometry_sigma_translation_m;
      odometry_sqrt_information(k + 3, k + 3) = 1.0 / (options.odometry_sigma_rotation_deg * M_PI / 180.0);
    }
  }

  // Per frame: the given information's upper Cholesky factor U (U^T U = information), or the fixed
  // sigmas'.
  std::vector<Eigen::Matrix<double, 6, 6>> prior_sqrt_information(num_frames, odometry_sqrt_information);
  if (!options.odometry_information.empty()) {
    if (static_cast<int>(options.odometry_information.size()) != num_frames) {
      return absl::InvalidArgumentError(absl::StrCat("refinement: ", options.odometry_information.size(),
                                                     " odometry information matrices for ", num_frames, " frames"));
    }
    for (int i = 1; i < num_frames; ++i) {
      const Eigen::Matrix<double, 6, 6>& information = options.odometry_information[i];
      if (information.isZero(0.0) || !information.allFinite()) continue;
      const Eigen::LLT<Eigen::Matrix<double, 6, 6>> llt(0.5 * (information + information.transpose()));
      if (llt.info() == Eigen::Success) prior_sqrt_information[i] = llt.matrixU();
      summary_information_frames += llt.info() == Eigen::Success ? 1 : 0;
    }
  }

  TrajectoryRefinement result;
  RefinementSummary& summary = result.summary;
  summary.num_information_priors = summary_information_frames;
  summary.num_frames = num_frames;
  summary.num_free_frames = std::max(0, num_frames - first_free);
  summary.num_landmarks = static_cast<int>(landmarks.size());
  std::vector<double> switches(loops.size(), 1.0);
  for (int round = 0; round <= options.outlier_rounds; ++round) {
    ceres::Problem::Options problem_options;
    problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    ceres::Problem problem(problem_options);
    ceres::EigenQuaternionManifold quaternion_manifold;
    for (PoseBlock& pose : poses) {
      problem.AddParameterBlock(pose.rotation, 4, &quaternion_manifold);
      problem.AddParameterBlock(pose.translation, 3);
    }
    for (Eigen::Vector3d& landmark : landmarks) problem.AddParameterBlock(landmark.data(), 3);
    problem.AddParameterBlock(&readout, 1);
    summary.num_reprojection_residuals = summary.num_depth_residuals = 0;
    for (Observation& o : observations) {
      PoseBlock& pose = poses[o.frame];
      double* landmark = landmarks[o.landmark].data();
      o.reprojection_block = o.depth_block = nullptr;
      if (o.reprojection_active) {
        o.reprojection_block = problem.AddResidualBlock(
            new ColorReprojectionCost(o.pixel, depth_from_color_time[o.frame], camera, options.pixel_sigma_px,
                                      (o.pixel.y() - camera.cy) / std::max(camera.height, 1), angular_velocity[o.frame],
                                      velocity[o.frame]),
            loss.get(), pose.rotation, pose.translation, landmark, &readout);
        ++summary.num_reprojection_residuals;
      }
      if (o.depth_active) {
        const double sigma_z =
            std::max(options.depth_noise_coefficient * o.depth_z * o.depth_z, options.min_depth_sigma_m);
        o.depth_block = problem.AddResidualBlock(DepthRangeError::Create(o.depth_z, depth_from_color, sigma_z),
                                                 loss.get(), pose.rotation, pose.translation, landmark);
        ++summary.num_depth_residuals;
      }
    }
    summary.num_loop_residuals = 0;
    for (size_t l = 0; l < loops.size(); ++l) {
      if (!loop_active[l]) continue;
      PoseBlock& a = poses[loops[l].frame_a];
      PoseBlock& b = poses[loops[l].frame_b];
      problem.AddParameterBlock(&switches[l], 1);
      problem.SetParameterLowerBound(&switches[l], 0, 0.0);
      problem.SetParameterUpperBound(&switches[l], 0, 1.0);
      for (const LoopPair& pair : loop_pairs[l]) {
        problem.AddResidualBlock(SwitchedPointMatchError::Create(pair.in_a, pair.in_b, pair.sqrt_information),
                                 loop_loss.get(), a.rotation, a.translation, b.rotation, b.translation, &switches[l]);
      }
      problem.AddResidualBlock(
          SwitchPriorError::Create(options.loop_switch_weight * static_cast<double>(loop_pairs[l].size())), nullptr,
          &switches[l]);
      summary.num_loop_residuals += static_cast<int>(loop_pairs[l].size());
    }
    summary.num_odometry_residuals = 0;
    // Edge i ties frame i - 1 to frame i: from the first free frame on, and never before frame 1 (a
    // free gauge has first_free 0, and there is no frame -1).
    for (int i = std::max(first_free, 1); with_odometry && i < num_frames; ++i) {
      const Rigid3d measured = odometry[i - 1].world_from_camera.inverse() * odometry[i].world_from_camera;
      problem.AddResidualBlock(RelativePoseError::Create(measured, prior_sqrt_information[i]), nullptr,
                               poses[i - 1].rotation, poses[i - 1].translation, poses[i].rotation,
                               poses[i].translation);
      ++summary.num_odometry_residuals;
    }
    for (int i = 0; i < first_free && i < num_frames; ++i) {
      problem.SetParameterBlockConstant(poses[i].rotation);
      problem.SetParameterBlockConstant(poses[i].translation);
    }
    if (options.estimate_readout && summary.num_reprojection_residuals > 0) {
      problem.SetParameterLowerBound(&readout, 0, 0.0);
      problem.SetParameterUpperBound(&readout, 0, options.max_readout_s);
    } else {
      problem.SetParameterBlockConstant(&readout);
    }
    summary.num_residual_blocks = problem.NumResidualBlocks();

    auto median_reprojection = [&]() {
      std::vector<double> errors;
      for (const Observation& o : observations) {
        if (o.reprojection_block != nullptr)
          errors.push_back(BlockNorm(problem, o.reprojection_block) * options.pixel_sigma_px);
      }
      return Median(errors);
    };
    if (round == 0) summary.median_reprojection_px_before = median_reprojection();

    ceres::Solver::Options solver_options;
    solver_options.linear_solver_type = ceres::SPARSE_SCHUR;
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (Eigen::Vector3d& landmark : landmarks) ordering->AddElementToGroup(landmark.data(), 0);
    for (PoseBlock& pose : poses) {
      ordering->AddElementToGroup(pose.rotation, 1);
      ordering->AddElementToGroup(pose.translation, 1);
    }
    ordering->AddElementToGroup(&readout, 1);
    for (size_t l = 0; l < loops.size(); ++l) {
      if (loop_active[l]) ordering->AddElementToGroup(&switches[l], 1);
    }
    solver_options.linear_solver_ordering = ordering;
    solver_options.max_num_iterations = options.max_iterations;
    solver_options.num_threads = options.num_threads;
    solver_options.logging_type = ceres::SILENT;
    IterationReporter reporter(options.on_iteration, summary.num_iterations);
    if (options.on_iteration) solver_options.callbacks.push_back(&reporter);
    ceres::Solver::Summary solver_summary;
    if (problem.NumResidualBlocks() > 0) ceres::Solve(solver_options, &problem, &solver_summary);
    if (reporter.stopped()) return absl::CancelledError("refinement: canceled");
    if (summary.num_solves == 0) summary.initial_cost = solver_summary.initial_cost;
    summary.final_cost = solver_summary.final_cost;
    summary.num_iterations += static_cast<int>(solver_summary.iterations.size());
    summary.converged = solver_summary.termination_type == ceres::CONVERGENCE;
    ++summary.num_solves;
    summary.median_reprojection_px_after = median_reprojection();
    // A solve that failed did not move from its start: its residuals say nothing about outliers.
    if (solver_summary.termination_type == ceres::FAILURE) break;

    // Outliers (wrong matches that passed Algorithm 1, depth read across an edge): dropped, then
    // the problem is solved again from where it is.
    if (round == options.outlier_rounds) break;
    int dropped = 0;
    for (Observation& o : observations) {
      if (o.reprojection_block != nullptr && BlockNorm(problem, o.reprojection_block) > options.outlier_sigmas) {
        o.reprojection_active = false;
        ++dropped;
      }
      if (o.depth_block != nullptr && BlockNorm(problem, o.depth_block) > options.outlier_sigmas) {
        o.depth_active = false;
        ++dropped;
      }
    }
    summary.observations_rejected += dropped;
    if (dropped == 0) break;
  }

  for (int i = 0; i < num_frames; ++i) {
    const Rigid3d world_from_depth = FromBlock(poses[i]);
    result.world_from_depth.push_back({odometry[i].timestamp, world_from_depth});
    result.world_from_color.push_back(world_from_depth * depth_from_color_time[i]);
  }
  result.loop_accepted.assign(loops.size(), false);
  result.loop_switches.assign(loops.size(), 0.0);
  for (size_t l = 0; l < loops.size(); ++l) {
    if (!loop_active[l]) continue;
    result.loop_switches[l] = switches[l];
    result.loop_accepted[l] = switches[l] >= 0.5;
    ++(result.loop_accepted[l] ? summary.loops_accepted : summary.loops_rejected);
  }
  summary.readout_s = readout;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

absl::StatusOr<TrajectoryRefinement> RefineSlidingWindow(const RgbFrontEndResult& front_end,
                                                         const std::vector<StampedPose>& odometry,
                                                         const RgbdCalibration& calibration, int window_key_frames,
                                                         RefinementOptions options) {
  if (window_key_frames < 1) return absl::InvalidArgumentError("refinement: window_key_frames must be >= 1");
  const std::vector<int>& keys = front_end.key_frames;
  options.window_first_frame =
      static_cast<int>(keys.size()) <= window_key_frames ? 0 : keys[keys.size() - window_key_frames];
  return RefineDepthTrajectory(front_end, odometry, calibration, options);
}

std::vector<Eigen::Matrix<double, 6, 6>> IcpPriorInformation(
    const std::vector<StampedPose>& odometry, const std::vector<Eigen::Matrix<double, 6, 6>>& icp_hessian,
    const std::vector<Rigid3d>& target_from_source, const RefinementOptions& options) {
  using Matrix6d = Eigen::Matrix<double, 6, 6>;
  const size_t n = odometry.size();
  std::vector<Matrix6d> information(n, Matrix6d::Zero());
  if (icp_hessian.size() != n || target_from_source.size() != n) return information;
  auto skew = [](const Eigen::Vector3d& v) {
    Eigen::Matrix3d m;
    m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
    return m;
  };
  std::vector<double> strengths;
  Matrix6d fixed_sqrt_inverse = Matrix6d::Zero();  // F^-1/2, F the fixed sigmas' information
  const double sigma_r = options.odometry_sigma_rotation_deg * M_PI / 180.0;
  for (int k = 0; k < 3; ++k) {
    fixed_sqrt_inverse(k, k) = options.odometry_sigma_translation_m;
    fixed_sqrt_inverse(k + 3, k + 3) = sigma_r;
  }
  for (size_t i = 1; i < n; ++i) {
    const Matrix6d& hessian = icp_hessian[i];
    if (hessian.isZero(0.0) || !hessian.allFinite()) continue;
    const Rigid3d& world_from_previous = odometry[i - 1].world_from_camera;
    const Rigid3d& world_from_current = odometry[i].world_from_camera;
    const Rigid3d world_from_target = world_from_current * target_from_source[i].inverse();
    const Rigid3d x = world_from_previous.inverse() * world_from_target;
    const Rigid3d previous_from_current = world_from_previous.inverse() * world_from_current;
    Matrix6d adjoint = Matrix6d::Zero();  // (omega, v) -> (omega, v) in frame i-1
    adjoint.topLeftCorner<3, 3>() = x.rotation();
    adjoint.bottomLeftCorner<3, 3>() = skew(x.translation()) * x.rotation();
    adjoint.bottomRightCorner<3, 3>() = x.rotation();
    Matrix6d a = Matrix6d::Zero();  // (omega, v) in frame i-1 -> (translation error, rotation error)
    a.topLeftCorner<3, 3>() = -skew(previous_from_current.translation());
    a.topRightCorner<3, 3>() = Eigen::Matrix3d::Identity();
    a.bottomLeftCorner<3, 3>() = previous_from_current.rotation().transpose();
    const Matrix6d m_inverse = (a * adjoint).inverse();
    if (!m_inverse.allFinite()) continue;
    information[i] = m_inverse.transpose() * hessian * m_inverse;
    information[i] = 0.5 * (information[i] + information[i].transpose());
    strengths.push_back((fixed_sqrt_inverse * information[i] * fixed_sqrt_inverse).trace() / 6.0);
  }
  if (strengths.empty()) return information;
  std::nth_element(strengths.begin(), strengths.begin() + strengths.size() / 2, strengths.end());
  const double median = strengths[strengths.size() / 2];
  if (!(median > 0)) return std::vector<Matrix6d>(n, Matrix6d::Zero());
  for (Matrix6d& m : information) m /= median;
  return information;
}

AdjacentKeyFrameError MeanAdjacentKeyFrameError(const std::vector<int>& key_frames,
                                                const std::vector<Rigid3d>& estimate, const std::vector<Rigid3d>& truth,
                                                const std::vector<bool>& has_truth) {
  AdjacentKeyFrameError error;
  for (size_t k = 1; k < key_frames.size(); ++k) {
    const int a = key_frames[k - 1], b = key_frames[k];
    if (!has_truth[a] || !has_truth[b]) continue;
    const Rigid3d estimated = estimate[a].inverse() * estimate[b];
    const Rigid3d actual = truth[a].inverse() * truth[b];
    const Rigid3d difference = actual.inverse() * estimated;
    error.translation_m += difference.translation().norm();
    error.rotation_deg += RotationAngleDeg(difference);
    ++error.pairs;
  }
  if (error.pairs > 0) {
    error.translation_m /= error.pairs;
    error.rotation_deg /= error.pairs;
  }
  return error;
}

}  // namespace rgbd
