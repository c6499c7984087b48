#include <filesystem>
#include <limits>
#include <set>
#include <thread>

#include <gtest/gtest.h>

#include "server/queue/job_queue.h"
#include "server/store/schema.h"

namespace rgbd::server {
namespace {

class JobQueueTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = std::filesystem::temp_directory_path() /
            ("rgbd_queue_test_" + std::to_string(::getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name() + ".db");
    Remove();
    Open();
  }
  void TearDown() override {
    queue_.reset();
    db_.reset();
    Remove();
  }
  void Remove() {
    for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(path_.string() + suffix);
  }
  void Open() {
    queue_.reset();
    db_.reset();
    db_ = std::move(*SqliteDb::Open(path_.string()));
    ASSERT_TRUE(db_->Migrate(ServerMigrations()).ok());
    options_.lease_ms = 30'000;
    options_.max_attempts = 2;
    queue_ = NewSqliteJobQueue(db_.get(), &clock_, options_);
  }
  JobRecord Add(const std::string& id) {
    auto job = queue_->Enqueue({id, "s-" + id, 1, "name-" + id, 10});
    EXPECT_TRUE(job.ok()) << job.status();
    return *job;
  }
  JobState StateOf(const std::string& id) { return (*queue_->Get(id))->state; }

  std::filesystem::path path_;
  FakeClock clock_;
  QueueOptions options_;
  std::unique_ptr<SqliteDb> db_;
  std::unique_ptr<JobQueue> queue_;
};

TEST_F(JobQueueTest, OptionsCheck) {
  std::string why;
  EXPECT_TRUE(QueueOptions{}.Check(&why));
  EXPECT_FALSE((QueueOptions{.lease_ms = 0}).Check(&why));
  EXPECT_FALSE((QueueOptions{.lease_ms = 1000, .max_attempts = 0}).Check(&why));
}

TEST_F(JobQueueTest, LeasesInOrderAndNeverTwice) {
  Add("a");
  clock_.AdvanceMs(1);
  Add("b");
  EXPECT_EQ(Add("a").name, "name-a");  // idempotent enqueue
  auto first = queue_->TryLease("w1");
  ASSERT_TRUE(first.ok() && first->has_value());
  EXPECT_EQ((*first)->job.id, "a");
  EXPECT_EQ((*first)->job.state, JobState::kRunning);
  EXPECT_EQ((*first)->job.attempts, 1);
  EXPECT_EQ((*first)->job.lease_owner, "w1");
  EXPECT_EQ((*first)->lease_ms, 30'000);
  auto second = queue_->TryLease("w2");
  EXPECT_EQ((*second)->job.id, "b");
  EXPECT_FALSE(queue_->TryLease("w3")->has_value());
}

TEST_F(JobQueueTest, ConcurrentLeasersGetDistinctJobs) {
  for (int i = 0; i < 40; ++i) Add("job" + std::to_string(i));
  std::mutex mutex;
  std::multiset<std::string> leased;
  std::vector<std::thread> threads;
  for (int t = 0; t < 8; ++t) {
    threads.emplace_back([&, t] {
      while (true) {
        auto grant = queue_->TryLease("w" + std::to_string(t));
        ASSERT_TRUE(grant.ok());
        if (!grant->has_value()) return;
        std::lock_guard lock(mutex);
        leased.insert((*grant)->job.id);
      }
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(leased.size(), 40u);
  EXPECT_EQ(std::set<std::string>(leased.begin(), leased.end()).size(), 40u);
}

TEST_F(JobQueueTest, HeartbeatExtendsLeaseAndProgressIsMonotonic) {
  Add("a");
  auto grant = **queue_->TryLease("w1");
  clock_.AdvanceMs(20'000);
  ProgressUpdate update{"odometry", 0.5, 0.4, {{"odometry", 0.5, 3.0}}};
  auto hb = queue_->Heartbeat("a", grant.lease_id, update);
  ASSERT_TRUE(hb.ok());
  EXPECT_FALSE(hb->cancel);
  EXPECT_FALSE(hb->lease_lost);
  clock_.AdvanceMs(20'000);  // 40 s after the lease, 20 s after the heartbeat: still alive
  update.progress = 0.1;     // a lower overall progress is ignored
  update.stage = "fusion";
  ASSERT_TRUE(queue_->Heartbeat("a", grant.lease_id, update).ok());
  auto job = **queue_->Get("a");
  EXPECT_EQ(job.state, JobState::kRunning);
  EXPECT_DOUBLE_EQ(job.progress, 0.4);
  EXPECT_EQ(job.stage, "fusion");
  ASSERT_EQ(job.stages.size(), 1u);
  EXPECT_DOUBLE_EQ(job.stages[0].seconds, 3.0);
  EXPECT_TRUE(queue_->CheckLease("a", grant.lease_id).ok());
  EXPECT_EQ(queue_->CheckLease("a", "lease-other").code(), absl::StatusCode::kFailedPrecondition);
}

TEST_F(JobQueueTest, StatusCacheFollowsEveryTransition) {
  Add("a");
  Add("b");
  // Each Get below may be served from the status cache filled by the Get before it.
  EXPECT_EQ(StateOf("a"), JobState::kQueued);
  auto grant = **queue_->TryLease("w1");
  ASSERT_EQ(grant.job.id, "a");
  EXPECT_EQ(StateOf("a"), JobState::kRunning);
  ASSERT_TRUE(queue_->Heartbeat("a", grant.lease_id, {"fusion", 0.5, 0.25, {}}).ok());
  EXPECT_DOUBLE_EQ((*queue_->Get("a"))->progress, 0.25);
  EXPECT_EQ((*queue_->Get("a"))->stage, "fusion");
  ASSERT_TRUE(queue_->SetFrames("a", 77).ok());
  EXPECT_EQ((*queue_->Get("a"))->frames, 77);
  ASSERT_TRUE(queue_->Cancel("a").ok());
  EXPECT_EQ(StateOf("a"), JobState::kCanceled);
  auto second = **queue_->TryLease("w2");
  ASSERT_EQ(second.job.id, "b");
  EXPECT_EQ(StateOf("b"), JobState::kRunning);
  clock_.AdvanceMs(options_.lease_ms + 1);
  ASSERT_EQ(*queue_->ExpireLeases(), 1);
  EXPECT_EQ(StateOf("b"), JobState::kQueued);
  auto third = **queue_->TryLease("w3");
  ASSERT_TRUE(queue_->Fail("b", third.lease_id, "bad scan", false).ok());
  EXPECT_EQ(StateOf("b"), JobState::kFailed);
  EXPECT_EQ((*queue_->Get("b"))->error, "bad scan");
}

TEST_F(JobQueueTest, NanProgressFromAWorkerIsStoredAsZeroAndReadsBack) {
  Add("a");
  auto grant = **queue_->TryLease("w1");
  const double nan = std::numeric_limits<double>::quiet_NaN();
  ProgressUpdate update{"odometry", nan, nan, {{"odometry", nan, nan}}};
  ASSERT_TRUE(queue_->Heartbeat("a", grant.lease_id, update).ok());
  auto job = queue_->Get("a");
  ASSERT_TRUE(job.ok() && job->has_value());
  EXPECT_EQ((*job)->stage_progress, 0.0);
  EXPECT_EQ((*job)->progress, 0.0);
  ASSERT_EQ((*job)->stages.size(), 1u);
  EXPECT_EQ((*job)->stages[0].name, "odometry");
  EXPECT_EQ((*job)->stages[0].fraction, 0.0);  // JSON null read back as 0, not an exception
}

TEST_F(JobQueueTest, ExpiredLeaseRequeuesThenFailsAfterMaxAttempts) {
  Add("a");
  auto first = **queue_->TryLease("w1");
  clock_.AdvanceMs(30'001);
  // The expired holder is told, and the job is leased again by someone else.
  EXPECT_TRUE(queue_->Heartbeat("a", first.lease_id, {})->lease_lost);
  EXPECT_EQ(StateOf("a"), JobState::kQueued);
  auto second = **queue_->TryLease("w2");
  EXPECT_EQ(second.job.attempts, 2);
  EXPECT_NE(second.lease_id, first.lease_id);
  EXPECT_FALSE(queue_->Complete("a", first.lease_id, "{}").ok());  // stale lease
  clock_.AdvanceMs(30'001);
  EXPECT_EQ(*queue_->ExpireLeases(), 1);
  auto job = **queue_->Get("a");
  EXPECT_EQ(job.state, JobState::kFailed);
  EXPECT_NE(job.error.find("lease expired after 2 attempt"), std::string::npos) << job.error;
  EXPECT_NE(job.error.find("w2"), std::string::npos);
  EXPECT_FALSE(queue_->TryLease("w3")->has_value());
}

TEST_F(JobQueueTest, CompleteAndFail) {
  Add("a");
  Add("b");
  Add("c");
  auto a = **queue_->TryLease("w");
  auto done = queue_->Complete("a", a.lease_id, R"({"frames": 3})");
  ASSERT_TRUE(done.ok());
  EXPECT_EQ(done->state, JobState::kSucceeded);
  EXPECT_DOUBLE_EQ(done->progress, 1.0);
  EXPECT_EQ(done->stage, "done");  // not the worker's last heartbeat stage
  EXPECT_EQ(done->report_json, R"({"frames": 3})");
  EXPECT_GT(done->finished_ms, 0);

  auto b = **queue_->TryLease("w");
  auto failed = queue_->Fail("b", b.lease_id, "bad scan", /*retryable=*/false);
  EXPECT_EQ(failed->state, JobState::kFailed);
  EXPECT_EQ(failed->error, "bad scan");

  auto c = **queue_->TryLease("w");
  auto retried = queue_->Fail("c", c.lease_id, "worker out of memory", /*retryable=*/true);
  EXPECT_EQ(retried->state, JobState::kQueued);
  auto c2 = **queue_->TryLease("w");
  EXPECT_EQ(c2.job.id, "c");
  auto final_fail = queue_->Fail("c", c2.lease_id, "worker out of memory", true);
  EXPECT_EQ(final_fail->state, JobState::kFailed);  // max_attempts = 2
  EXPECT_NE(final_fail->error.find("after 2 attempts"), std::string::npos);
}

TEST_F(JobQueueTest, CancelQueuedAndRunning) {
  Add("queued");
  Add("running");
  ASSERT_TRUE(queue_->Cancel("queued").ok());
  EXPECT_EQ(StateOf("queued"), JobState::kCanceled);
  auto grant = **queue_->TryLease("w");
  EXPECT_EQ(grant.job.id, "running");  // the canceled one is not leased
  auto canceled = queue_->Cancel("running");
  EXPECT_EQ(canceled->state, JobState::kCanceled);
  EXPECT_TRUE(canceled->cancel_requested);
  auto hb = queue_->Heartbeat("running", grant.lease_id, {});
  EXPECT_TRUE(hb->cancel);
  EXPECT_FALSE(queue_->Complete("running", grant.lease_id, "").ok());
  // Canceled stays canceled: no expiry re-queues it, a second cancel changes nothing.
  clock_.AdvanceMs(60'000);
  EXPECT_EQ(*queue_->ExpireLeases(), 0);
  EXPECT_EQ(queue_->Cancel("running")->state, JobState::kCanceled);
  EXPECT_EQ(queue_->Cancel("nope").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(JobQueueTest, StateSurvivesReopen) {
  Add("a");
  auto grant = **queue_->TryLease("w");
  Open();
  auto job = **queue_->Get("a");
  EXPECT_EQ(job.state, JobState::kRunning);
  EXPECT_TRUE(queue_->Heartbeat("a", grant.lease_id, {}).ok());
  EXPECT_FALSE(queue_->Heartbeat("a", grant.lease_id, {})->lease_lost);
}

TEST_F(JobQueueTest, LongPollWakesOnEnqueueWithoutBusyLoop) {
  auto start = std::chrono::steady_clock::now();
  auto none = queue_->Lease("w", 200);
  EXPECT_FALSE(none->has_value());
  EXPECT_GE(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(190));

  std::thread producer([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    Add("late");
  });
  start = std::chrono::steady_clock::now();
  auto grant = queue_->Lease("w", 5000);
  producer.join();
  ASSERT_TRUE(grant.ok() && grant->has_value());
  EXPECT_EQ((*grant)->job.id, "late");
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(2000));

  std::thread stopper([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    queue_->Shutdown();
  });
  EXPECT_FALSE(queue_->Lease("w", 5000)->has_value());
  stopper.join();
}

TEST_F(JobQueueTest, ListFiltersByOwnerAndState) {
  Add("a");
  ASSERT_TRUE(queue_->Enqueue({"x", "s-x", 2, "", 1}).ok());
  EXPECT_EQ(queue_->List(1, std::nullopt, 100)->size(), 1u);
  EXPECT_EQ(queue_->List(-1, std::nullopt, 100)->size(), 2u);
  EXPECT_EQ(queue_->List(-1, JobState::kRunning, 100)->size(), 0u);
  EXPECT_EQ(queue_->List(-1, JobState::kQueued, 1)->size(), 1u);
}

}  // namespace
}  // namespace rgbd::server
