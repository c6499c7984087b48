// Tests of metrics.h: the text format (escaping, values, histogram buckets) and
// the /metrics body after jobs went through a real SQLite queue, checked by a
// small parser of the exposition format.
#include "server/api/metrics.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <unistd.h>

#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "server/http/http_server.h"
#include "server/store/clock.h"
#include "server/store/schema.h"

namespace rgbd::server {
namespace {

using ::testing::HasSubstr;

// One parsed exposition: sample "name{labels}" -> value; family -> type. Fails
// the test on any line that is not valid text format 0.0.4, on a sample whose
// family has no # TYPE before it, and on a family declared twice.
struct Exposition {
  std::map<std::string, double> samples;
  std::map<std::string, std::string> types;
};

Exposition Parse(const std::string& text) {
  Exposition e;
  const std::regex help(R"(# HELP ([a-zA-Z_:][a-zA-Z0-9_:]*) .*)");
  const std::regex type(R"(# TYPE ([a-zA-Z_:][a-zA-Z0-9_:]*) (counter|gauge|histogram|summary|untyped))");
  const std::regex sample(
      R"(([a-zA-Z_:][a-zA-Z0-9_:]*)(\{([a-zA-Z_][a-zA-Z0-9_]*="([^"\\]|\\.)*")(,[a-zA-Z_][a-zA-Z0-9_]*="([^"\\]|\\.)*")*\})? ([-+0-9.eE]+|\+Inf|-Inf|NaN))");
  std::istringstream lines(text);
  std::string line;
  EXPECT_FALSE(text.empty());
  EXPECT_EQ(text.back(), '\n');
  while (std::getline(lines, line)) {
    std::smatch m;
    if (std::regex_match(line, m, help)) continue;
    if (std::regex_match(line, m, type)) {
      EXPECT_EQ(e.types.count(m[1]), 0u) << "family declared twice: " << line;
      e.types[m[1]] = m[2];
      continue;
    }
    if (!std::regex_match(line, m, sample)) {
      ADD_FAILURE() << "not a valid sample line: " << line;
      continue;
    }
    std::string family = m[1];
    for (const char* suffix : {"_bucket", "_sum", "_count"}) {
      const std::string s = suffix;
      if (family.size() > s.size() && family.compare(family.size() - s.size(), s.size(), s) == 0 &&
          e.types.count(family.substr(0, family.size() - s.size())) &&
          e.types[family.substr(0, family.size() - s.size())] == "histogram") {
        family = family.substr(0, family.size() - s.size());
      }
    }
    EXPECT_EQ(e.types.count(family), 1u) << "sample before its # TYPE: " << line;
    const std::string value = line.substr(line.rfind(' ') + 1);
    const std::string key = line.substr(0, line.rfind(' '));
    EXPECT_EQ(e.samples.count(key), 0u) << "duplicate sample " << key;
    e.samples[key] = value == "+Inf" ? INFINITY : value == "-Inf" ? -INFINITY : std::stod(value);
  }
  return e;
}

TEST(PrometheusTextTest, EscapesAndFormats) {
  PrometheusText out;
  out.Family("x_total", "counter", "A help with a \\ and a\nnewline.");
  out.Sample("x_total", {{"path", "a\"b\\c\nd"}}, 3);
  out.Sample("x_total", {{"path", "ok"}}, 0.25);
  EXPECT_EQ(out.text(),
            "# HELP x_total A help with a \\\\ and a\\nnewline.\n"
            "# TYPE x_total counter\n"
            "x_total{path=\"a\\\"b\\\\c\\nd\"} 3\n"
            "x_total{path=\"ok\"} 0.25\n");
  EXPECT_EQ(FormatMetricValue(INFINITY), "+Inf");
  EXPECT_EQ(FormatMetricValue(-INFINITY), "-Inf");
  EXPECT_EQ(FormatMetricValue(NAN), "NaN");
  EXPECT_EQ(FormatMetricValue(1e20), "1e+20");
  Parse(out.text());
}

TEST(PrometheusTextTest, HistogramBucketsAreCumulative) {
  PrometheusText out;
  out.Family("d_seconds", "histogram", "Durations.");
  out.Histogram("d_seconds", {{"stage", "fusion"}}, {1, 5, 10}, {0.5, 1.0, 7, 20, 3});
  const Exposition e = Parse(out.text());
  EXPECT_EQ(e.samples.at("d_seconds_bucket{stage=\"fusion\",le=\"1\"}"),
            2);  // le is inclusive
  EXPECT_EQ(e.samples.at("d_seconds_bucket{stage=\"fusion\",le=\"5\"}"), 3);
  EXPECT_EQ(e.samples.at("d_seconds_bucket{stage=\"fusion\",le=\"10\"}"), 4);
  EXPECT_EQ(e.samples.at("d_seconds_bucket{stage=\"fusion\",le=\"+Inf\"}"), 5);
  EXPECT_EQ(e.samples.at("d_seconds_count{stage=\"fusion\"}"), 5);
  EXPECT_DOUBLE_EQ(e.samples.at("d_seconds_sum{stage=\"fusion\"}"), 31.5);
}

class MetricsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = std::filesystem::temp_directory_path() / ("rgbd_metrics_test_" + std::to_string(::getpid()) + ".db");
    Remove();
    db_ = std::move(*SqliteDb::Open(path_.string()));
    ASSERT_TRUE(db_->Migrate(ServerMigrations()).ok());
    QueueOptions options;
    options.lease_ms = 60'000;
    queue_ = NewSqliteJobQueue(db_.get(), &clock_, options);
  }
  void TearDown() override {
    queue_.reset();
    db_.reset();
    Remove();
  }
  void Remove() {
    for (const char* suffix : {"", "-wal", "-shm"}) {
      std::filesystem::remove(path_.string() + suffix);
    }
  }
  std::filesystem::path path_;
  FakeClock clock_;
  std::unique_ptr<SqliteDb> db_;
  std::unique_ptr<JobQueue> queue_;
};

TEST_F(MetricsTest, CountsJobsByStateAndTheirStageDurations) {
  for (const char* id : {"j1", "j2", "j3"}) {
    ASSERT_TRUE(queue_->Enqueue({id, std::string("s-") + id, 1, id, 10}).ok());
  }
  // j1 runs two stages and succeeds after 42 s; j2 is left running; j3 stays
  // queued.
  auto first = queue_->TryLease("w1");
  ASSERT_TRUE(first.ok() && first->has_value());
  const std::string done = (*first)->job.id;
  clock_.AdvanceMs(42'000);
  ProgressUpdate update;
  update.stage = "fusion";
  update.stages = {{"odometry", 1.0, 2.5}, {"fusion", 1.0, 12.0}};
  ASSERT_TRUE(queue_->Heartbeat(done, (*first)->lease_id, update).ok());
  ASSERT_TRUE(queue_->Complete(done, (*first)->lease_id, "{}").ok());
  auto second = queue_->TryLease("w2");
  ASSERT_TRUE(second.ok() && second->has_value());

  ServerCounters counters;
  counters.upload_frames = 200;
  counters.upload_bytes = 46'000'000;
  counters.workers = 2;
  counters.CountError(absl::StatusCode::kDataLoss);
  counters.CountError(absl::StatusCode::kDataLoss);
  auto text = RenderMetrics(*queue_, counters);
  ASSERT_TRUE(text.ok()) << text.status();
  const Exposition e = Parse(*text);
  EXPECT_EQ(e.types.at("rgbd_jobs"), "gauge");
  EXPECT_EQ(e.samples.at("rgbd_jobs{state=\"queued\"}"), 1);
  EXPECT_EQ(e.samples.at("rgbd_jobs{state=\"running\"}"), 1);
  EXPECT_EQ(e.samples.at("rgbd_jobs{state=\"succeeded\"}"), 1);
  EXPECT_EQ(e.samples.at("rgbd_jobs{state=\"failed\"}"), 0);
  EXPECT_EQ(e.types.at("rgbd_job_duration_seconds"), "histogram");
  EXPECT_EQ(e.samples.at("rgbd_job_duration_seconds_count{state=\"succeeded\"}"), 1);
  EXPECT_DOUBLE_EQ(e.samples.at("rgbd_job_duration_seconds_sum{state=\"succeeded\"}"), 42);
  EXPECT_EQ(e.samples.at("rgbd_job_duration_seconds_bucket{state=\"succeeded\",le=\"30\"}"), 0);
  EXPECT_EQ(e.samples.at("rgbd_job_duration_seconds_bucket{state=\"succeeded\",le=\"60\"}"), 1);
  EXPECT_EQ(e.types.at("rgbd_job_stage_duration_seconds"), "histogram");
  EXPECT_DOUBLE_EQ(e.samples.at("rgbd_job_stage_duration_seconds_sum{stage=\"fusion\"}"), 12);
  EXPECT_EQ(e.samples.at("rgbd_job_stage_duration_seconds_bucket{stage=\"fusion\",le=\"10\"}"), 0);
  EXPECT_EQ(e.samples.at("rgbd_job_stage_duration_seconds_bucket{stage="
                         "\"odometry\",le=\"2.5\"}"),
            1);
  EXPECT_EQ(e.samples.at("rgbd_upload_frames_total"), 200);
  EXPECT_EQ(e.samples.at("rgbd_upload_bytes_total"), 46'000'000);
  EXPECT_EQ(e.samples.at("rgbd_workers"), 2);
  EXPECT_EQ(e.samples.at("rgbd_errors_total{code=\"DATA_LOSS\"}"), 2);
  EXPECT_EQ(e.samples.at("rgbd_errors_total{code=\"NOT_FOUND\"}"), 0);
  // Every bucket series is cumulative.
  for (const auto& [key, value] : e.samples) {
    if (key.find("_bucket{") == std::string::npos) continue;
    const std::string inf = std::regex_replace(key, std::regex(R"(le="[^"]*")"), "le=\"+Inf\"");
    EXPECT_LE(value, e.samples.at(inf)) << key;
  }
  EXPECT_THAT(*text, HasSubstr("# TYPE rgbd_upload_frames_total counter"));
}

TEST_F(MetricsTest, ReadyzFollowsTheQueueAndDraining) {
  http::HttpRouter router;
  std::atomic<bool> draining{false};
  RegisterReadyRoute(router, queue_.get(), &draining);
  RegisterMetricsRoute(router, queue_.get());
  http::HttpServer server(&router, http::HttpLimits{});
  const auto port = server.Start("127.0.0.1", 0);
  ASSERT_TRUE(port.ok()) << port.status();
  httplib::Client client("127.0.0.1", *port);
  auto ready = client.Get("/readyz");
  ASSERT_TRUE(ready);
  EXPECT_EQ(ready->status, 200);
  EXPECT_EQ(ready->body, "ready\n");
  auto metrics = client.Get("/metrics");
  ASSERT_TRUE(metrics);
  EXPECT_EQ(metrics->status, 200);
  EXPECT_EQ(metrics->get_header_value("Content-Type"), "text/plain; version=0.0.4; charset=utf-8");
  EXPECT_THAT(metrics->body, HasSubstr("rgbd_jobs{state=\"queued\"} 0\n"));
  draining = true;
  auto drained = client.Get("/readyz");
  ASSERT_TRUE(drained);
  EXPECT_EQ(drained->status, 503);
  server.Stop();
}

}  // namespace
}  // namespace rgbd::server
