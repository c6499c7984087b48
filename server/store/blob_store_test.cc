#include "server/store/blob_store.h"

#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

namespace rgbd::server {
namespace {

class BlobStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = std::filesystem::temp_directory_path() /
            ("rgbd_blob_test_" + std::to_string(::getpid()) + "_" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(root_);
    auto store = NewFileBlobStore(root_.string());
    ASSERT_TRUE(store.ok()) << store.status();
    store_ = std::move(*store);
  }
  void TearDown() override { std::filesystem::remove_all(root_); }
  std::filesystem::path root_;
  std::unique_ptr<BlobStore> store_;
};

TEST_F(BlobStoreTest, PutReadRangeDelete) {
  std::string data(10000, '\0');
  for (size_t i = 0; i < data.size(); ++i) data[i] = static_cast<char>(i * 31);
  ASSERT_TRUE(store_->Put("frames/s1/000001.bin", data).ok());
  EXPECT_EQ(*store_->Read("frames/s1/000001.bin"), data);
  EXPECT_EQ(*store_->Read("frames/s1/000001.bin", 100, 50), data.substr(100, 50));
  EXPECT_EQ(*store_->Read("frames/s1/000001.bin", 9990), data.substr(9990));
  EXPECT_EQ(*store_->Size("frames/s1/000001.bin"), 10000);
  EXPECT_EQ(store_->Read("frames/s1/000001.bin", 10001).status().code(),
            absl::StatusCode::kOutOfRange);
  EXPECT_EQ(store_->Read("frames/s1/missing").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->List("frames/")->size(), 1u);
  ASSERT_TRUE(store_->Delete("frames/s1/000001.bin").ok());
  EXPECT_EQ(store_->Read("frames/s1/000001.bin").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(BlobStoreTest, RejectsKeysEscapingTheRoot) {
  EXPECT_FALSE(store_->Put("../evil", "x").ok());
  EXPECT_FALSE(store_->Put("/abs", "x").ok());
  EXPECT_FALSE(store_->Put("a/b.tmp", "x").ok());
  EXPECT_FALSE(store_->Put("a b", "x").ok());
}

TEST_F(BlobStoreTest, UncommittedWriterLeavesNothing) {
  {
    auto writer = store_->NewWriter("artifacts/j/mesh.ply");
    ASSERT_TRUE(writer.ok());
    ASSERT_TRUE((*writer)->Append("partial").ok());
    EXPECT_EQ((*writer)->size(), 7);
  }
  EXPECT_EQ(store_->Read("artifacts/j/mesh.ply").status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(store_->List("artifacts/")->empty());
  auto writer = store_->NewWriter("artifacts/j/mesh.ply");
  ASSERT_TRUE((*writer)->Append("ab").ok());
  ASSERT_TRUE((*writer)->Append("cd").ok());
  ASSERT_TRUE((*writer)->Commit().ok());
  EXPECT_EQ(*store_->Read("artifacts/j/mesh.ply"), "abcd");
}

TEST_F(BlobStoreTest, RemovesTemporariesLeftByACrash) {
  std::filesystem::create_directories(root_ / "frames/s1");
  std::ofstream(root_ / "frames/s1/000001.bin.123-0.tmp") << "half";
  ASSERT_TRUE(store_->Put("frames/s1/000002.bin", "ok").ok());
  EXPECT_EQ(store_->RemoveTemporaries(), 1);
  EXPECT_EQ(*store_->List("frames/"), std::vector<std::string>{"frames/s1/000002.bin"});
}

TEST_F(BlobStoreTest, DeleteAllEmptiesAFolderAndGivesItsBytesBack) {
  ASSERT_TRUE(store_->Put("frames/s1/000000.bin", std::string(100, 'a')).ok());
  ASSERT_TRUE(store_->Put("frames/s1/000001.bin", std::string(200, 'b')).ok());
  ASSERT_TRUE(store_->Put("frames/s10/000000.bin", std::string(50, 'c')).ok());
  EXPECT_EQ(store_->used_bytes(), 350);
  auto removed = store_->DeleteAll("frames/s1/");
  ASSERT_TRUE(removed.ok()) << removed.status();
  EXPECT_EQ(*removed, 2);
  EXPECT_EQ(store_->used_bytes(), 50);
  EXPECT_FALSE(std::filesystem::exists(root_ / "frames/s1"));
  EXPECT_EQ(*store_->Read("frames/s10/000000.bin"), std::string(50, 'c'));  // a longer name stays
  EXPECT_EQ(*store_->DeleteAll("frames/s1/"), 0);                           // again: nothing to do
  EXPECT_EQ(store_->DeleteAll("").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(store_->DeleteAll("../x/").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(BlobStoreTest, AFailedUnlinkStopsDeleteAllAndKeepsTheRest) {
  BlobStoreOptions options;
  options.fault = [](std::string_view op, const std::string& path) {
    return op == "unlink" && path.find("000001") != std::string::npos ? EIO : 0;
  };
  auto store = NewFileBlobStore(root_.string(), options);
  ASSERT_TRUE(store.ok());
  ASSERT_TRUE((*store)->Put("frames/s1/000000.bin", "a").ok());
  ASSERT_TRUE((*store)->Put("frames/s1/000001.bin", "b").ok());
  auto removed = (*store)->DeleteAll("frames/s1/");
  EXPECT_EQ(removed.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_TRUE(std::filesystem::exists(root_ / "frames/s1/000001.bin"));
}

}  // namespace
}  // namespace rgbd::server
