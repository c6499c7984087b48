// `rgbd reconstruct DATASET --out DIR`: the worker's pipeline, in-process, on a dataset on disk.
#include <fstream>
#include <iostream>

#include "client/cli/commands.h"
#include "worker/pipeline/pipeline.h"

namespace rgbd::cli {

void RegisterReconstruct(CLI::App& app) {
  struct Args {
    std::string dataset, out, format = "auto", calibration, config, odometry_target;
    int every = 1, max_frames = 0, threads = 0;
    double depth_min = -1, depth_max = -1, voxel = -1, fps = 30.0;
    bool no_rgb = false, json = false, quiet = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* cmd = app.add_subcommand(
      "reconstruct", "Run the reconstruction pipeline offline on a dataset and write the job's artifacts "
                     "(mesh.drc, mesh.ply, mesh_depth_only.drc, trajectory.txt, trajectory_rgb.txt, report.json)");
  cmd->add_option("DATASET", args->dataset, "Dataset folder (TUM, Redwood or 7-Scenes layout)")->required();
  cmd->add_option("--out", args->out, "Output folder for the artifacts (created)")->required();
  cmd->add_option("--format", args->format, "Dataset layout: auto, tum, redwood, 7scenes (default auto)")
      ->check(CLI::IsMember({"auto", "tum", "redwood", "7scenes"}));
  cmd->add_option("--every", args->every, "Use every N-th frame (default 1)")->check(CLI::PositiveNumber);
  cmd->add_option("--max-frames", args->max_frames, "Use at most N frames after --every (default: all)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--fps", args->fps, "Frame rate of layouts without timestamps (default 30)")->check(CLI::PositiveNumber);
  cmd->add_option("--config", args->config, "Pipeline options as a JSON file (keys of docs/pipeline.md); flags override it");
  cmd->add_option("--calibration", args->calibration, "Calibration file (from `rgbd calibrate`) instead of the dataset's");
  cmd->add_option("--depth-min", args->depth_min, "Ignore depth nearer than M metres (default 0.1)");
  cmd->add_option("--depth-max", args->depth_max, "Ignore depth beyond M metres (default 4.0; the range-extension experiment)");
  cmd->add_option("--voxel", args->voxel, "TSDF voxel size in metres (default 0.01)");
  cmd->add_option("--threads", args->threads, "Worker threads (default: all cores)")->check(CLI::NonNegativeNumber);
  cmd->add_option("--odometry-target", args->odometry_target,
                  "What each frame is aligned to: model (TSDF ray-cast, default), keyframe or frame")
      ->check(CLI::IsMember({"model", "keyframe", "frame"}));
  cmd->add_flag("--no-rgb", args->no_rgb, "Run the depth side alone (no RGB stages)");
  cmd->add_flag("--json", args->json, "Print report.json on stdout when done");
  cmd->add_flag("--quiet", args->quiet, "No progress on stderr");
  cmd->callback([args] {
    auto fail = [](const std::string& message) {
      std::cerr << "rgbd reconstruct: " << message << "\n";
      ExitCode() = 1;
    };
    DatasetOptions dataset_options;
    auto format = ParseDatasetFormat(args->format);
    if (!format.ok()) return fail(std::string(format.status().message()));
    dataset_options.format = *format;
    dataset_options.every = args->every;
    dataset_options.max_frames = args->max_frames;
    dataset_options.fps = args->fps;
    dataset_options.calibration_file = args->calibration;
    auto dataset = Dataset::Open(args->dataset, dataset_options);
    if (!dataset.ok()) return fail(std::string(dataset.status().message()));

    nlohmann::json config = nlohmann::json::object();
    if (!args->config.empty()) {
      std::ifstream in(args->config);
      if (!in) return fail("cannot open " + args->config);
      try {
        in >> config;
      } catch (const nlohmann::json::exception& e) {
        return fail(args->config + ": " + e.what());
      }
    }
    if (args->depth_min >= 0) config["depth_min"] = args->depth_min;
    if (args->depth_max >= 0) config["depth_max"] = args->depth_max;
    if (args->voxel > 0) config["voxel_size"] = args->voxel;
    if (args->threads > 0) config["threads"] = args->threads;
    if (args->no_rgb) config["no_rgb"] = true;
    if (!args->odometry_target.empty()) config["odometry_target"] = args->odometry_target;
    auto options = PipelineOptions::FromJson(config);
    if (!options.ok()) return fail(std::string(options.status().message()));

    DatasetFrameSource source(std::move(*dataset));
    std::string last_stage;
    int last_percent = -1;
    const bool quiet = args->quiet;
    auto progress = [&](const std::string& stage, double, double overall) {
      const int percent = static_cast<int>(overall * 100);
      if (!quiet && (stage != last_stage || percent / 10 != last_percent / 10)) {
        std::cerr << "[" << percent << "%] " << stage << "\n";
        last_stage = stage;
        last_percent = percent;
      }
      return true;
    };
    auto result = RunPipeline(source, *options, args->out, progress);
    if (!result.ok()) return fail(std::string(result.status().message()));
    if (args->json) {
      std::cout << result->report.dump() << "\n";
    } else {
      std::cout << "wrote " << args->out << ": " << result->report["frames"] << " frames, "
                << result->report["mesh"]["vertices"] << " vertices, " << result->report["wall_seconds"].get<double>()
                << " s, peak RSS " << result->report["peak_rss_mb"].get<double>() << " MB\n";
    }
  });
}

}  // namespace rgbd::cli
