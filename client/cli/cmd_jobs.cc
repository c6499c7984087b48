// `rgbd upload | status | watch | list | cancel | delete | fetch` (docs/CONTRACT.md, "Client"): thin
// commands over rgbd_client_sdk. Each takes --server (env RGBD_SERVER), --token (env RGBD_TOKEN),
// --tls-ca and --json; progress goes to stderr (a bar on a terminal, a plain line every few
// seconds otherwise), the result to stdout (one JSON object with --json). Every text that comes
// from the server (names, stages, errors, ids) is printed through TerminalSafe / OneLine /
// JsonForTerminal (terminal_text.h): a client names its sessions, an admin lists them.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>
#include <string>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "client/cli/commands.h"
#include "client/cli/terminal_text.h"
#include "client/sdk/channel.h"
#include "client/sdk/convert.h"
#include "client/sdk/jobs.h"
#include "client/sdk/upload.h"

namespace rgbd::cli {
namespace {

using Clock = std::chrono::steady_clock;

struct CommonFlags {
  std::string server;
  std::string token;
  std::string tls_ca;
  bool json = false;
};

void AddCommonFlags(CLI::App* command, CommonFlags* flags) {
  command->add_option("--server", flags->server, "server gRPC address HOST:PORT")->envname("RGBD_SERVER");
  command->add_option("--token", flags->token, "bearer token (rgbd-server token create)")->envname("RGBD_TOKEN");
  command->add_option("--tls-ca", flags->tls_ca, "PEM CA file; connects with TLS when given")->check(CLI::ExistingFile);
  command->add_flag("--json", flags->json, "print one JSON object on stdout instead of text");
}

int Fail(const std::string& command, const std::string& reason) {
  std::fprintf(stderr, "rgbd %s: %s\n", command.c_str(), OneLine(reason).c_str());
  return 1;
}

void PrintJson(const nlohmann::json& json) { std::printf("%s\n", JsonForTerminal(json).c_str()); }
int Fail(const std::string& command, const absl::Status& status) {
  return Fail(command, std::string(absl::StatusCodeToString(status.code())) + ": " + std::string(status.message()));
}

absl::StatusOr<client::Connection> Connect(const CommonFlags& flags) {
  client::ChannelOptions options;
  options.server = flags.server;
  options.token = flags.token;
  options.tls_ca_file = flags.tls_ca;
  return client::Connection::Open(options);
}

bool StderrIsTerminal() { return ::isatty(STDERR_FILENO) == 1; }

std::string Bar(double fraction, int width) {
  fraction = std::clamp(fraction, 0.0, 1.0);
  const int filled = static_cast<int>(fraction * width + 0.5);
  return "[" + std::string(filled, '#') + std::string(width - filled, ' ') + "]";
}

std::string FormatSeconds(double seconds) {
  if (seconds < 0 || !std::isfinite(seconds)) return "--";
  const int s = static_cast<int>(seconds + 0.5);
  if (s < 60) return fmt::format("{}s", s);
  return fmt::format("{}m{:02d}s", s / 60, s % 60);
}

// Progress on stderr: redrawn in place on a terminal, a plain line every `period` otherwise.
class ProgressPrinter {
 public:
  explicit ProgressPrinter(bool enabled, double period_seconds = 5.0)
      : enabled_(enabled), tty_(StderrIsTerminal()), period_(period_seconds) {}
  ~ProgressPrinter() { Finish(); }
  // `force` prints a plain line even within the period (state changes).
  void Show(const std::string& line, bool force = false) {
    if (!enabled_) return;
    if (tty_) {
      std::fprintf(stderr, "\r\033[K%s", line.c_str());
      std::fflush(stderr);
      drawn_ = true;
      return;
    }
    const auto now = Clock::now();
    if (force || !printed_ || std::chrono::duration<double>(now - last_).count() >= period_) {
      std::fprintf(stderr, "%s\n", line.c_str());
      std::fflush(stderr);
      last_ = now;
      printed_ = true;
    }
  }
  void Finish() {
    if (tty_ && drawn_) std::fprintf(stderr, "\n");
    drawn_ = false;
  }

 private:
  bool enabled_;
  bool tty_;
  double period_;
  bool drawn_ = false;
  bool printed_ = false;
  Clock::time_point last_;
};

// A live job's worker against the capture (issue 13): frames processed of those received, lag,
// newest preview.
std::string LiveLine(const v1::LiveProgress& live) {
  return fmt::format("live {}/{} frames{}  lag {:.1f} s (max {:.1f})  preview {}", live.frames_processed(),
                     live.frames_received(), live.sequence_complete() ? " (all)" : "", live.lag_seconds(),
                     live.max_lag_seconds(), live.preview_sequence());
}

// client::JobToJson plus, for a live job, its "live" object.
nlohmann::json JobJson(const v1::Job& job) {
  nlohmann::json out = client::JobToJson(job);
  if (job.has_live()) {
    const v1::LiveProgress& live = job.live();
    out["live"] = {{"frames_received", live.frames_received()},
                   {"frames_processed", live.frames_processed()},
                   {"newest_frame_index", live.newest_frame_index()},
                   {"newest_frame_timestamp", live.newest_frame_timestamp()},
                   {"lag_seconds", live.lag_seconds()},
                   {"max_lag_seconds", live.max_lag_seconds()},
                   {"preview_sequence", live.preview_sequence()},
                   {"sequence_complete", live.sequence_complete()}};
  }
  return out;
}

std::string JobLine(const v1::Job& job) {
  std::string line = fmt::format("job {}: {} {:3.0f}%", TerminalSafe(job.job_id()), client::JobStateName(job.state()),
                                 100.0 * job.progress());
  if (!job.stage().empty()) {
    line += fmt::format("  stage {} {:3.0f}%", TerminalSafe(job.stage()), 100.0 * job.stage_progress());
  }
  if (job.has_live() && job.state() == v1::JOB_STATE_RUNNING) line += "  " + LiveLine(job.live());
  if (!job.error().empty()) line += "  error: " + OneLine(job.error());
  return line;
}

// Per-stage bars of a job, redrawn in place on a terminal (one line per stage plus a total line).
class JobPrinter {
 public:
  explicit JobPrinter(bool enabled) : enabled_(enabled), tty_(StderrIsTerminal()) {}
  void Show(const v1::Job& job) {
    if (!enabled_) return;
    if (!tty_) {
      const bool changed = job.state() != last_state_ || job.stage() != last_stage_;
      const auto now = Clock::now();
      if (changed || std::chrono::duration<double>(now - last_).count() >= 5.0) {
        std::fprintf(stderr, "%s\n", JobLine(job).c_str());
        std::fflush(stderr);
        last_ = now;
      }
      last_state_ = job.state();
      last_stage_ = job.stage();
      return;
    }
    std::string out;
    if (lines_ > 0) out += fmt::format("\033[{}A", lines_);
    int lines = 0;
    for (const v1::StageProgress& stage : job.stages()) {
      out += fmt::format("\r\033[K  {:<14} {} {:3.0f}%  {}\n", TerminalSafe(stage.name()), Bar(stage.fraction(), 30),
                         100.0 * stage.fraction(), FormatSeconds(stage.seconds()));
      ++lines;
    }
    out += fmt::format("\r\033[K{} {} {:3.0f}%  {}\n", fmt::format("{:<16}", client::JobStateName(job.state())),
                       Bar(job.progress(), 30), 100.0 * job.progress(), OneLine(job.error()));
    ++lines;
    if (job.has_live()) {
      out += "\r\033[K  " + LiveLine(job.live()) + "\n";
      ++lines;
    }
    // Stages never disappear, so the block only grows; clear leftovers anyway.
    for (int i = lines; i < lines_; ++i) out += "\r\033[K\n";
    lines_ = std::max(lines, lines_);
    std::fputs(out.c_str(), stderr);
    std::fflush(stderr);
  }

 private:
  bool enabled_;
  bool tty_;
  int lines_ = 0;
  v1::JobState last_state_ = v1::JOB_STATE_UNSPECIFIED;
  std::string last_stage_ = "\x01";
  Clock::time_point last_;
};

// Keeps the newest preview artifacts ("preview*") of a job in `dir`.
void FetchPreviews(const client::JobsClient& jobs, const std::string& job_id, const std::string& dir) {
  auto artifacts = jobs.ListArtifacts(job_id);
  if (!artifacts.ok()) return;
  client::FetchOptions options;
  options.max_retries = 1;
  for (const v1::Artifact& artifact : *artifacts) {
    if (artifact.name().rfind("preview", 0) == 0) options.only.push_back(artifact.name());
  }
  if (!options.only.empty()) jobs.Fetch(job_id, dir, options).IgnoreError();
}

// Watches a job to its end; returns the exit code (0 = succeeded).
int WatchToEnd(const std::string& command, const client::Connection& connection, const std::string& job_id,
               bool json, bool show_progress, const std::string& preview_dir, nlohmann::json* out) {
  client::JobsClient jobs(connection);
  JobPrinter printer(show_progress);
  Clock::time_point last_preview;
  auto last = jobs.WatchJob(job_id, [&](const v1::Job& job) {
    printer.Show(job);
    if (!preview_dir.empty() && std::chrono::duration<double>(Clock::now() - last_preview).count() > 2.0) {
      FetchPreviews(jobs, job_id, preview_dir);
      last_preview = Clock::now();
    }
    return true;
  });
  if (!last.ok()) return Fail(command, last.status());
  if (!preview_dir.empty()) FetchPreviews(jobs, job_id, preview_dir);
  *out = JobJson(*last);
  if (!json) std::printf("%s\n", JobLine(*last).c_str());
  if (last->state() == v1::JOB_STATE_SUCCEEDED) return 0;
  if (json) PrintJson(*out);
  return Fail(command, fmt::format("job {} {}{}", job_id, client::JobStateName(last->state()),
                                   last->error().empty() ? "" : ": " + last->error()));
}

// ---------------------------------------------------------------------------------------------

struct UploadFlags {
  CommonFlags common;
  std::string dataset;
  std::string format = "auto";
  int every = 1;
  int max_frames = 0;
  std::string calibration;
  std::string name;
  bool wait = false;
  bool live = false;
  double rate = 0.0;
  double depth_min = -1.0;
  double depth_max = -1.0;
  bool no_rgb = false;
  std::string pipeline_options;
  int jpeg_quality = 95;
  bool png = false;
  std::string depth_codec;
  int window = 16;
  int retries = 8;
  bool quiet = false;
};

int RunUpload(const UploadFlags& flags) {
  const std::string command = "upload";
  client::UploadOptions options;
  auto format = ParseDatasetFormat(flags.format);
  if (!format.ok()) return Fail(command, format.status());
  options.dataset.format = *format;
  options.dataset.every = flags.every;
  options.dataset.max_frames = flags.max_frames;
  options.dataset.calibration_file = flags.calibration;
  options.name = flags.name;
  options.live = flags.live;
  options.rate_hz = flags.rate;
  options.jpeg_quality = flags.jpeg_quality;
  options.color_codec = flags.png ? codec::ColorCodec::kPng : codec::ColorCodec::kJpeg;
  if (!flags.depth_codec.empty()) {
    bool found = false;
    for (codec::DepthCodec c : {codec::DepthCodec::kRvl, codec::DepthCodec::kZstdDelta, codec::DepthCodec::kPng16}) {
      if (flags.depth_codec == codec::DepthCodecName(c)) {
        options.depth_codec = c;
        found = true;
      }
    }
    if (!found) return Fail(command, "unknown depth codec '" + flags.depth_codec + "' (rvl, zstd_delta, png16)");
  }
  options.window = flags.window;
  options.max_retries = flags.retries;
  nlohmann::json pipeline = nlohmann::json::object();
  if (!flags.pipeline_options.empty()) {
    pipeline = nlohmann::json::parse(flags.pipeline_options, nullptr, false);
    if (pipeline.is_discarded() || !pipeline.is_object()) return Fail(command, "--pipeline-options is not a JSON object");
  }
  if (flags.depth_min >= 0) pipeline["depth_min"] = flags.depth_min;
  if (flags.depth_max >= 0) pipeline["depth_max"] = flags.depth_max;
  if (flags.no_rgb) pipeline["no_rgb"] = true;
  options.pipeline_options_json = pipeline.dump();

  auto connection = Connect(flags.common);
  if (!connection.ok()) return Fail(command, connection.status());
  ProgressPrinter printer(!flags.quiet);
  auto result = client::Upload(*connection, flags.dataset, options, [&](const client::UploadProgress& p) {
    const double rate_mb = p.elapsed_seconds > 0 ? p.sent_bytes / 1e6 / p.elapsed_seconds : 0.0;
    const double fps = p.elapsed_seconds > 0 ? p.sent_frames / p.elapsed_seconds : 0.0;
    const double eta = fps > 0 ? (p.total_frames - p.stored_frames) / fps : -1.0;
    const double fraction = p.total_frames > 0 ? static_cast<double>(p.stored_frames) / p.total_frames : 0.0;
    printer.Show(fmt::format("upload {} {}/{} frames  {:.1f} MB/s  ETA {}", Bar(fraction, 30), p.stored_frames,
                             p.total_frames, rate_mb, FormatSeconds(eta)),
                 /*force=*/p.stored_frames == p.total_frames);
  });
  printer.Finish();
  if (!result.ok()) return Fail(command, result.status());
  nlohmann::json out = {{"session", result->session_id},
                        {"job", result->job_id},
                        {"frames", result->total_frames},
                        {"frames_already_stored", result->frames_already_stored},
                        {"frames_sent", result->frames_sent},
                        {"bytes_sent", result->bytes_sent},
                        {"retries", result->retries},
                        {"resumed", result->resumed},
                        {"seconds", result->seconds}};
  if (!flags.common.json) {
    std::fprintf(stderr, "uploaded %d frames (%d already stored, %d sent, %.1f MB) in %.1f s\n", result->total_frames,
                 result->frames_already_stored, result->frames_sent, result->bytes_sent / 1e6, result->seconds);
    std::printf("%s\n", TerminalSafe(result->job_id).c_str());
    std::fflush(stdout);
  }
  int code = 0;
  if (flags.wait) {
    nlohmann::json job;
    code = WatchToEnd(command, *connection, result->job_id, flags.common.json, !flags.quiet, "", &job);
    out["state"] = job.value("state", "unknown");
    out["error"] = job.value("error", "");
    if (code != 0) return code;  // WatchToEnd printed the JSON and the reason
  }
  if (flags.common.json) PrintJson(out);
  return code;
}

}  // namespace

void RegisterJobs(CLI::App& app) {
  // upload
  {
    auto flags = std::make_shared<UploadFlags>();
    CLI::App* cmd = app.add_subcommand("upload", "stream a dataset to the server as a capture session and commit it "
                                                 "as a job (rerun with the same arguments to resume)");
    cmd->add_option("DATASET", flags->dataset, "dataset folder")->required();
    cmd->add_option("--format", flags->format, "dataset layout")
        ->check(CLI::IsMember({"auto", "tum", "redwood", "7scenes"}))
        ->capture_default_str();
    cmd->add_option("--every", flags->every, "keep every N-th frame")->check(CLI::PositiveNumber)->capture_default_str();
    cmd->add_option("--max-frames", flags->max_frames, "upload at most N frames (0 = all)")
        ->check(CLI::NonNegativeNumber);
    cmd->add_option("--calibration", flags->calibration, "calibration file (rgbd calibrate) overriding the dataset's")
        ->check(CLI::ExistingFile);
    cmd->add_option("--name", flags->name, "the session's name (default: the dataset folder's name)");
    cmd->add_flag("--wait", flags->wait, "after the upload, watch the job to its end (exit code from the outcome)");
    cmd->add_flag("--live", flags->live, "open a live session: the job starts with the first frame");
    cmd->add_option("--rate", flags->rate, "pace the frames at HZ like a sensor (0 = as fast as possible)")
        ->check(CLI::NonNegativeNumber);
    cmd->add_option("--depth-min", flags->depth_min, "pipeline: ignore depth nearer than M metres");
    cmd->add_option("--depth-max", flags->depth_max, "pipeline: ignore depth beyond M metres (range extension)");
    cmd->add_flag("--no-rgb", flags->no_rgb, "pipeline: run the depth side alone");
    cmd->add_option("--pipeline-options", flags->pipeline_options,
                    "further pipeline options as a JSON object (docs/pipeline.md)");
    cmd->add_option("--jpeg-quality", flags->jpeg_quality, "JPEG quality of the colour frames")
        ->check(CLI::Range(1, 100))
        ->capture_default_str();
    cmd->add_flag("--png", flags->png, "send colour as lossless PNG instead of JPEG");
    cmd->add_option("--depth-codec", flags->depth_codec,
                    std::string("lossless depth codec: rvl, zstd_delta or png16 (default ") +
                        codec::DepthCodecName(codec::kDefaultDepthCodec) + ")");
    cmd->add_option("--window", flags->window, "frames in flight without acknowledgement")
        ->check(CLI::Range(1, 1024))
        ->capture_default_str();
    cmd->add_option("--retries", flags->retries, "reconnections after a dropped stream before giving up")
        ->check(CLI::NonNegativeNumber)
        ->capture_default_str();
    cmd->add_flag("--quiet", flags->quiet, "no progress on stderr");
    AddCommonFlags(cmd, &flags->common);
    cmd->callback([flags] { ExitCode() = RunUpload(*flags); });
  }

  // status JOB
  {
    auto flags = std::make_shared<CommonFlags>();
    auto job_id = std::make_shared<std::string>();
    CLI::App* cmd = app.add_subcommand("status", "print a job's state, stage and progress once");
    cmd->add_option("JOB", *job_id, "job id")->required();
    AddCommonFlags(cmd, flags.get());
    cmd->callback([flags, job_id] {
      ExitCode() = [&] {
        auto connection = Connect(*flags);
        if (!connection.ok()) return Fail("status", connection.status());
        auto job = client::JobsClient(*connection).GetJob(*job_id);
        if (!job.ok()) return Fail("status", job.status());
        if (flags->json) {
          PrintJson(JobJson(*job));
        } else {
          std::printf("%s\n", JobLine(*job).c_str());
          for (const v1::StageProgress& stage : job->stages()) {
            std::printf("  %-14s %3.0f%%  %s\n", TerminalSafe(stage.name()).c_str(), 100.0 * stage.fraction(),
                        FormatSeconds(stage.seconds()).c_str());
          }
        }
        return 0;
      }();
    });
  }

  // watch JOB
  {
    auto flags = std::make_shared<CommonFlags>();
    auto job_id = std::make_shared<std::string>();
    auto preview = std::make_shared<std::string>();
    auto quiet = std::make_shared<bool>(false);
    CLI::App* cmd = app.add_subcommand("watch", "follow a job's progress per stage until it ends; exits 0 when it "
                                                "succeeds, 1 otherwise");
    cmd->add_option("JOB", *job_id, "job id")->required();
    cmd->add_option("--preview", *preview, "keep the newest preview artifacts of a live job in DIR");
    cmd->add_flag("--quiet", *quiet, "no progress on stderr");
    AddCommonFlags(cmd, flags.get());
    cmd->callback([flags, job_id, preview, quiet] {
      ExitCode() = [&] {
        auto connection = Connect(*flags);
        if (!connection.ok()) return Fail("watch", connection.status());
        nlohmann::json job;
        const int code = WatchToEnd("watch", *connection, *job_id, flags->json, !*quiet, *preview, &job);
        if (code == 0 && flags->json) PrintJson(job);
        return code;
      }();
    });
  }

  // list
  {
    auto flags = std::make_shared<CommonFlags>();
    auto state = std::make_shared<std::string>();
    auto limit = std::make_shared<int>(100);
    CLI::App* cmd = app.add_subcommand("list", "list jobs, newest first");
    cmd->add_option("--state", *state, "only jobs in this state")
        ->check(CLI::IsMember({"queued", "running", "succeeded", "failed", "canceled"}));
    cmd->add_option("--limit", *limit, "at most N jobs")->check(CLI::PositiveNumber)->capture_default_str();
    AddCommonFlags(cmd, flags.get());
    cmd->callback([flags, state, limit] {
      ExitCode() = [&] {
        auto connection = Connect(*flags);
        if (!connection.ok()) return Fail("list", connection.status());
        auto jobs = client::JobsClient(*connection)
                        .ListJobs(*limit, state->empty() ? v1::JOB_STATE_UNSPECIFIED : client::JobStateFromName(*state));
        if (!jobs.ok()) return Fail("list", jobs.status());
        if (flags->json) {
          nlohmann::json out = {{"jobs", nlohmann::json::array()}};
          for (const v1::Job& job : *jobs) out["jobs"].push_back(JobJson(job));
          PrintJson(out);
        } else {
          std::printf("%-24s %-10s %8s  %-12s %s\n", "JOB", "STATE", "PROGRESS", "STAGE", "NAME");
          for (const v1::Job& job : *jobs) {
            std::printf("%-24s %-10s %7.0f%%  %-12s %s\n", TerminalSafe(job.job_id()).c_str(),
                        client::JobStateName(job.state()).c_str(), 100.0 * job.progress(),
                        TerminalSafe(job.stage()).c_str(), TerminalSafe(job.name()).c_str());
          }
        }
        return 0;
      }();
    });
  }

  // cancel JOB
  {
    auto flags = std::make_shared<CommonFlags>();
    auto job_id = std::make_shared<std::string>();
    CLI::App* cmd = app.add_subcommand("cancel", "cancel a job: a queued one leaves the queue, a running one stops at "
                                                 "its worker's next heartbeat");
    cmd->add_option("JOB", *job_id, "job id")->required();
    AddCommonFlags(cmd, flags.get());
    cmd->callback([flags, job_id] {
      ExitCode() = [&] {
        auto connection = Connect(*flags);
        if (!connection.ok()) return Fail("cancel", connection.status());
        auto job = client::JobsClient(*connection).CancelJob(*job_id);
        if (!job.ok()) return Fail("cancel", job.status());
        if (flags->json) {
          PrintJson(JobJson(*job));
        } else {
          std::printf("%s\n", JobLine(*job).c_str());
        }
        return 0;
      }();
    });
  }

  // delete JOB|SESSION
  {
    auto flags = std::make_shared<CommonFlags>();
    auto id = std::make_shared<std::string>();
    CLI::App* cmd = app.add_subcommand("delete",
                                       "delete a job or a session with its frames and artifacts (a queued "
                                       "or running job is canceled first) and free its quota");
    cmd->add_option("ID", *id, "job id (j-...) or session id (s-...)")->required();
    AddCommonFlags(cmd, flags.get());
    cmd->callback([flags, id] {
      ExitCode() = [&] {
        auto connection = Connect(*flags);
        if (!connection.ok()) return Fail("delete", connection.status());
        client::JobsClient jobs(*connection);
        // Session ids start with "s-" (the server's ids); anything else is taken for a job.
        const bool session = id->rfind("s-", 0) == 0;
        auto deleted = session ? jobs.DeleteSession(*id) : jobs.DeleteJob(*id);
        if (!deleted.ok()) return Fail("delete", deleted.status());
        if (flags->json) {
          nlohmann::json out = {{"session", deleted->session_id()},
                                {"job", deleted->job_id()},
                                {"frames", deleted->frames()},
                                {"bytes", deleted->bytes()},
                                {"artifacts", deleted->artifacts()},
                                {"canceled", deleted->canceled()},
                                {"blobs_pending", deleted->blobs_pending()}};
          std::printf("%s\n", out.dump().c_str());
        } else {
          std::string what;
          if (!deleted->session_id().empty()) what = "session " + deleted->session_id();
          if (!deleted->job_id().empty()) what += (what.empty() ? "job " : " and job ") + deleted->job_id();
          std::printf("deleted %s: %d frames (%.1f MB), %d artifacts%s\n", what.c_str(), deleted->frames(),
                      deleted->bytes() / 1e6, deleted->artifacts(), deleted->canceled() ? " (job canceled first)" : "");
        }
        return 0;
      }();
    });
  }

  // fetch JOB --out DIR
  {
    auto flags = std::make_shared<CommonFlags>();
    auto job_id = std::make_shared<std::string>();
    auto out_dir = std::make_shared<std::string>();
    auto only = std::make_shared<std::vector<std::string>>();
    auto quiet = std::make_shared<bool>(false);
    CLI::App* cmd = app.add_subcommand("fetch", "download a job's artifacts (mesh.drc, mesh.ply, trajectory.txt, "
                                                "report.json, ...) into DIR, resuming and verifying each");
    cmd->add_option("JOB", *job_id, "job id")->required();
    cmd->add_option("--out", *out_dir, "output folder (created if needed)")->required();
    cmd->add_option("--only", *only, "fetch only these artifact names");
    cmd->add_flag("--quiet", *quiet, "no progress on stderr");
    AddCommonFlags(cmd, flags.get());
    cmd->callback([flags, job_id, out_dir, only, quiet] {
      ExitCode() = [&] {
        auto connection = Connect(*flags);
        if (!connection.ok()) return Fail("fetch", connection.status());
        client::FetchOptions options;
        options.only = *only;
        ProgressPrinter printer(!*quiet);
        const auto start = Clock::now();
        int64_t bytes = 0;
        std::string current;
        int64_t current_done = 0;
        auto result = client::JobsClient(*connection)
                          .Fetch(*job_id, *out_dir, options, [&](const std::string& name, int64_t done, int64_t total) {
                            if (name != current) {
                              current = name;
                              current_done = 0;
                            }
                            bytes += done - current_done;
                            current_done = done;
                            const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
                            printer.Show(fmt::format("fetch {} {} {:.1f}/{:.1f} MB  {:.1f} MB/s", TerminalSafe(name),
                                                     Bar(total > 0 ? double(done) / total : 1.0, 30), done / 1e6,
                                                     total / 1e6, seconds > 0 ? bytes / 1e6 / seconds : 0.0));
                          });
        printer.Finish();
        if (!result.ok()) return Fail("fetch", result.status());
        nlohmann::json out = {{"job", *job_id}, {"out", *out_dir}, {"artifacts", nlohmann::json::array()}};
        for (const client::FetchedArtifact& artifact : result->artifacts) {
          out["artifacts"].push_back({{"name", artifact.name},
                                      {"path", artifact.path},
                                      {"size", artifact.size},
                                      {"xxh64", fmt::format("{:016x}", artifact.xxh64)},
                                      {"downloaded", artifact.bytes_downloaded}});
          if (!flags->json) {
            std::printf("%s  %lld bytes\n", TerminalSafe(artifact.path).c_str(), static_cast<long long>(artifact.size));
          }
        }
        if (flags->json) PrintJson(out);
        return 0;
      }();
    });
  }
}

}  // namespace rgbd::cli
