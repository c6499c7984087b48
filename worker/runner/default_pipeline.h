// The pipeline a worker runs for a job: PipelineOptions::FromJson over the job's options, the
// worker's --threads, then RunPipeline (worker/pipeline/pipeline.h). Built without rgbd_pipeline,
// it fails every job with kUnimplemented (as retryable=false) instead of crashing the worker.
#pragma once

#include "worker/runner/runner.h"

namespace rgbd::runner {

// `threads` > 0 overrides the job's thread count.
HookedJobPipelineFn DefaultJobPipeline(int threads);

}  // namespace rgbd::runner
