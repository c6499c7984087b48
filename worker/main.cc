// rgbd-worker: leases jobs from an rgbd-server and runs the reconstruction pipeline on them
// (docs/CONTRACT.md, "Server and worker"; the loop is worker/runner/runner.h).
//
//   rgbd-worker --server HOST:PORT --token TOKEN [--threads N] [--scratch DIR]
//
// SIGTERM / SIGINT: no new lease; the running job gets --drain seconds to finish, then it is
// abandoned (failed as retryable, so another worker takes it). A second signal exits at once.
#include <csignal>
#include <cstdio>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "worker/runner/default_pipeline.h"
#include "worker/runner/runner.h"

namespace {

std::atomic<bool> g_stop{false};
std::atomic<int> g_signals{0};

void OnSignal(int) {
  g_stop.store(true);
  // A second signal leaves at once; the job's lease then expires and it runs again elsewhere.
  if (g_signals.fetch_add(1) >= 1) ::_exit(1);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"rgbd-worker: leases reconstruction jobs from an rgbd-server, runs the pipeline, uploads the results"};
  rgbd::runner::RunnerOptions options;
  int heartbeat_ms = 1000;
  app.add_option("--server", options.channel.server, "server gRPC address HOST:PORT")
      ->envname("RGBD_SERVER")
      ->required();
  app.add_option("--token", options.channel.token, "worker token (rgbd-server token create --role worker)")
      ->envname("RGBD_TOKEN")
      ->required();
  app.add_option("--tls-ca", options.channel.tls_ca_file, "PEM CA file; connects with TLS when given")
      ->check(CLI::ExistingFile);
  app.add_option("--threads", options.threads, "pipeline threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  app.add_option("--scratch", options.scratch_dir, "folder for the jobs' frames and outputs (default: system temp)");
  app.add_option("--worker-id", options.worker_id, "lease owner name (default: HOSTNAME-PID)")->envname("RGBD_WORKER_ID");
  app.add_option("--lease-wait-ms", options.lease_wait_ms, "long-poll of one lease request")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--heartbeat-ms", heartbeat_ms, "heartbeat period (capped at a third of the lease)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--drain", options.drain_seconds, "seconds a running job gets to finish after SIGTERM")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_flag("--keep-scratch", options.keep_scratch, "keep each job's scratch folder");
  app.add_option("--preview-interval", options.preview_interval_s,
                 "live jobs: seconds between previews unless the job sets preview_interval_s (0 = none)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  double live_idle_timeout_s = 120.0;
  app.add_option("--live-idle-timeout", live_idle_timeout_s,
                 "live jobs: seconds to wait for a disconnected capture client to resume (0 = forever)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  bool once = false;
  app.add_flag("--once", once, "run at most one job, then exit (0 if it succeeded)");
  CLI11_PARSE(app, argc, argv);
  options.heartbeat_period = std::chrono::milliseconds(heartbeat_ms);
  options.live_idle_timeout = std::chrono::milliseconds(static_cast<int64_t>(live_idle_timeout_s * 1000));

  const rgbd::runner::HookedJobPipelineFn pipeline = rgbd::runner::DefaultJobPipeline(options.threads);

  std::signal(SIGTERM, OnSignal);
  std::signal(SIGINT, OnSignal);
  rgbd::runner::Runner runner(options, pipeline);
  spdlog::info("rgbd-worker {} serving {}", runner.worker_id(), options.channel.server);

  absl::Status status;
  if (once) {
    auto report = runner.RunOnce(g_stop);
    if (!report.ok()) {
      status = report.status();
    } else if (report->has_value() && (*report)->outcome != rgbd::runner::JobOutcome::kSucceeded) {
      status = absl::AbortedError("job " + (*report)->job_id + " " + rgbd::runner::JobOutcomeName((*report)->outcome) +
                                  ": " + (*report)->error);
    }
  } else {
    status = runner.Run(g_stop);
  }
  if (!status.ok()) {
    std::fprintf(stderr, "rgbd-worker: %s\n", std::string(status.message()).c_str());
    return 1;
  }
  spdlog::info("rgbd-worker stopped after {} job(s)", runner.jobs_run());
  return 0;
}
