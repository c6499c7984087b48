// `rgbd eval --gt GROUNDTRUTH --est TRAJECTORY [--json]`: the TUM benchmark's ATE and RPE.
#include <iostream>

#include "client/cli/commands.h"
#include "common/dataset/trajectory_io.h"
#include "common/eval/trajectory_eval.h"

namespace rgbd::cli {

void RegisterEval(CLI::App& app) {
  struct Args {
    std::string gt, est;
    bool json = false;
    bool scale = false;
    double max_dt = 0.02;
    double delta = 1.0;
  };
  auto args = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "eval", "Absolute trajectory error (ATE) and relative pose error (RPE) of a TUM trajectory against ground "
              "truth, as the TUM RGB-D benchmark computes them (association within 0.02 s, one rigid alignment)");
  cmd->add_option("--gt", args->gt, "Ground-truth trajectory, TUM format (timestamp tx ty tz qx qy qz qw)")->required();
  cmd->add_option("--est", args->est, "Estimated trajectory, TUM format, world_from_camera")->required();
  cmd->add_flag("--json", args->json, "Print one JSON object: {pairs, ate: {rmse, mean, median, max, ...}, rpe_1s: {...}}");
  cmd->add_flag("--scale", args->scale, "Align with a similarity (scale too), for up-to-scale trajectories");
  cmd->add_option("--max-dt", args->max_dt, "Association window in seconds (default 0.02)");
  cmd->add_option("--delta", args->delta, "RPE interval in seconds (default 1)");
  cmd->callback([args] {
    const auto gt = ReadTumTrajectory(args->gt);
    const auto est = gt.ok() ? ReadTumTrajectory(args->est) : gt;
    if (!gt.ok() || !est.ok()) {
      std::cerr << "rgbd eval: " << (gt.ok() ? est.status() : gt.status()).message() << "\n";
      ExitCode() = 1;
      return;
    }
    EvalOptions options;
    options.max_dt = args->max_dt;
    options.rpe_delta = args->delta;
    options.align_scale = args->scale;
    const auto result = EvaluateTrajectory(*gt, *est, options);
    if (!result.ok()) {
      std::cerr << "rgbd eval: " << result.status().message() << "\n";
      ExitCode() = 1;
      return;
    }
    if (args->json) {
      std::cout << result->ToJson().dump() << "\n";
    } else {
      std::cout << result->ToText();
    }
  });
}

}  // namespace rgbd::cli
