#include "worker/runner/default_pipeline.h"

namespace rgbd::runner {

HookedJobPipelineFn DefaultJobPipeline(int threads) {
  return [threads](FrameSource& source, const std::string& options_json, const std::string& output_dir,
                   const JobHooks& hooks) -> absl::StatusOr<nlohmann::json> {
#ifdef RGBD_RUNNER_HAVE_PIPELINE
    const nlohmann::json json = nlohmann::json::parse(options_json.empty() ? "{}" : options_json, nullptr, false);
    if (json.is_discarded() || !json.is_object()) {
      return absl::InvalidArgumentError("the job's pipeline options are not a JSON object");
    }
    absl::StatusOr<PipelineOptions> options = PipelineOptions::FromJson(json);
    if (!options.ok()) return options.status();
    if (threads > 0) options->threads = threads;
    // A live job previews by default; the job's own options may say otherwise.
    if (hooks.live && !json.contains("preview_interval_s")) options->preview_interval_s = hooks.preview_interval_s;
    std::string why;
    if (!options->Check(&why)) return absl::InvalidArgumentError("pipeline options: " + why);
    absl::StatusOr<PipelineResult> result = RunPipeline(source, *options, output_dir, hooks);
    if (!result.ok()) return result.status();
    return result->report;
#else
    (void)source, (void)options_json, (void)output_dir, (void)hooks, (void)threads;
    return absl::UnimplementedError("this rgbd-worker was built without the pipeline (rgbd_pipeline)");
#endif
  };
}

}  // namespace rgbd::runner
