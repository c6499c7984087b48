// `rgbd eval --gt GROUNDTRUTH --est TRAJECTORY [--json]`: the TUM benchmark's ATE and RPE.
// `rgbd eval --mesh OUT_DIR --dataset DATASET [--beyond M] [--json]`: a job's enhanced mesh held
// against the dataset's own depth beyond the cut (worker/evaluation/range_evaluation.h).
#include <iostream>

#include "client/cli/commands.h"
#include "common/dataset/trajectory_io.h"
#include "common/eval/trajectory_eval.h"
#ifdef RGBD_HAVE_EVALUATION
#include "worker/evaluation/range_evaluation.h"
#endif

namespace rgbd::cli {
namespace {

struct EvalArgs {
  std::string gt, est;
  bool json = false;
  bool scale = false;
  double max_dt = 0.02;
  double delta = 1.0;
  // --mesh
  std::string mesh, dataset, format = "auto", calibration;
  double beyond = 0.0;
  int frames = 40;
  double fps = 30.0;
};

void Fail(const std::string& why, int code = 1) {
  std::cerr << "rgbd eval: " << why << "\n";
  ExitCode() = code;
}

void EvalTrajectory(const EvalArgs& args) {
  const auto gt = ReadTumTrajectory(args.gt);
  const auto est = gt.ok() ? ReadTumTrajectory(args.est) : gt;
  if (!gt.ok() || !est.ok()) return Fail(std::string((gt.ok() ? est.status() : gt.status()).message()));
  EvalOptions options;
  options.max_dt = args.max_dt;
  options.rpe_delta = args.delta;
  options.align_scale = args.scale;
  const auto result = EvaluateTrajectory(*gt, *est, options);
  if (!result.ok()) return Fail(std::string(result.status().message()));
  if (args.json) {
    std::cout << result->ToJson().dump() << "\n";
  } else {
    std::cout << result->ToText();
  }
}

void EvalMesh(const EvalArgs& args) {
#ifdef RGBD_HAVE_EVALUATION
  const auto format = ParseDatasetFormat(args.format);
  if (!format.ok()) return Fail(std::string(format.status().message()), 2);
  DatasetOptions dataset_options;
  dataset_options.format = *format;
  dataset_options.calibration_file = args.calibration;
  dataset_options.fps = args.fps;
  RangeEvalOptions options;
  options.beyond_m = args.beyond;  // <= 0: the job's depth_max
  options.max_frames = args.frames;
  if (args.frames < 1) return Fail("--frames must be >= 1", 2);
  const auto result = EvaluateJobOutput(args.mesh, args.dataset, dataset_options, options);
  if (!result.ok()) return Fail(std::string(result.status().message()));
  if (args.json) {
    std::cout << result->ToJson().dump() << "\n";
  } else {
    std::cout << result->ToText();
  }
#else
  (void)args;
  Fail("this build has no mesh evaluation (worker/evaluation)");
#endif
}

}  // namespace

void RegisterEval(CLI::App& app) {
  auto args = std::make_shared<EvalArgs>();
  CLI::App* cmd = app.add_subcommand(
      "eval",
      "Trajectory: absolute trajectory error (ATE) and relative pose error (RPE) of a TUM trajectory against ground "
      "truth, as the TUM RGB-D benchmark computes them (association within 0.02 s, one rigid alignment). Mesh "
      "(--mesh): a job's enhanced mesh against the dataset's own depth beyond the depth cut, which the job did not "
      "use: the vertices the RGB side added, their error along the ray, completeness within 5 cm, range reached");
  cmd->add_option("--gt", args->gt, "Ground-truth trajectory, TUM format (timestamp tx ty tz qx qy qz qw)");
  cmd->add_option("--est", args->est, "Estimated trajectory, TUM format, world_from_camera");
  cmd->add_flag("--json", args->json,
                "Print one JSON object: {pairs, ate: {rmse, mean, median, max, ...}, rpe_1s: {...}}; with --mesh "
                "{extra_vertices, seen_beyond_cut, error_signed_median_m, error_abs_median_m, error_abs_p90_m, "
                "within_3_sigma, completeness_5cm, max_range_m, ...}");
  cmd->add_flag("--scale", args->scale, "Align with a similarity (scale too), for up-to-scale trajectories");
  cmd->add_option("--max-dt", args->max_dt, "Association window in seconds (default 0.02)");
  cmd->add_option("--delta", args->delta, "RPE interval in seconds (default 1)");
  cmd->add_option("--mesh", args->mesh,
                  "A job's output folder (mesh.ply or mesh.drc, mesh_depth_only.drc, trajectory.txt, report.json): "
                  "evaluate its enhanced mesh beyond the depth cut instead of a trajectory");
  cmd->add_option("--dataset", args->dataset, "With --mesh: the dataset the job reconstructed (its full depth)");
  cmd->add_option("--beyond", args->beyond,
                  "With --mesh: the depth cut M in metres; sensor depth beyond it is the reference (default: the "
                  "job's depth_max from report.json)");
  cmd->add_option("--format", args->format, "With --mesh: dataset layout, auto, tum, redwood, 7scenes (default auto)");
  cmd->add_option("--calibration", args->calibration, "With --mesh: the calibration file the job used, if any");
  cmd->add_option("--fps", args->fps, "With --mesh: frame rate of layouts without timestamps (default 30)");
  cmd->add_option("--frames", args->frames, "With --mesh: frames sampled over the sequence (default 40)");
  cmd->callback([args] {
    if (!args->mesh.empty()) {
      if (args->dataset.empty()) return Fail("--mesh needs --dataset", 2);
      return EvalMesh(*args);
    }
    if (args->gt.empty() || args->est.empty()) return Fail("give --gt and --est (or --mesh and --dataset)", 2);
    EvalTrajectory(*args);
  });
}

}  // namespace rgbd::cli
