#include "worker/pipeline/depth_cut_source.h"

#include <gtest/gtest.h>

#include <thread>

namespace rgbd {
namespace {

// Frames whose depth rows hold 0.5, 1.0, ... metres (TUM units), with holes in column 0.
class RampSource : public FrameSource {
 public:
  RampSource() : kept(8, 4, CV_16UC1) {
    calibration_.depth_units_per_metre = 5000.0;
    for (int y = 0; y < 8; ++y) kept.row(y).setTo(static_cast<uint16_t>(2500 * (y + 1)));  // 0.5 m a row
    kept.col(0).setTo(0);
  }
  const RgbdCalibration& calibration() const override { return calibration_; }
  RgbdCalibration& mutable_calibration() { return calibration_; }
  size_t size() const override { return 3; }
  absl::StatusOr<RgbdFrame> LoadFrame(size_t index) override {
    RgbdFrame frame;
    frame.index = static_cast<int>(index);
    frame.depth = kept;  // shares the buffer, as a caching source would: the cut must not write through it
    return frame;
  }
  cv::Mat kept;

 private:
  RgbdCalibration calibration_;
};

TEST(DepthCutSourceTest, NoStageSeesDepthOutsideTheRange) {
  RampSource inner;
  DepthCutSource source(inner, 0.8, 1.5);
  const auto frame = source.LoadFrame(1);
  ASSERT_TRUE(frame.ok()) << frame.status();
  for (int y = 0; y < 8; ++y) {
    const double metres = 0.5 * (y + 1);
    for (int x = 0; x < 4; ++x) {
      const uint16_t value = frame->depth.at<uint16_t>(y, x);
      if (x == 0 || metres < 0.8 || metres > 1.5) {
        EXPECT_EQ(value, 0) << "row " << y << " col " << x;
      } else {
        EXPECT_EQ(value, static_cast<uint16_t>(5000 * metres));
      }
    }
  }
  // 1.5 m itself is kept; rows 3.. (2 m and on) are cut beyond, row 0 (0.5 m) below, 3 pixels a row.
  EXPECT_EQ(source.pixels_cut_beyond(), 5u * 3u);
  EXPECT_EQ(source.pixels_cut_below(), 1u * 3u);
  EXPECT_EQ(source.frames_with_depth_beyond(), 1u);
  // The inner source's buffer is untouched, and the uncut frame is there for the evaluation.
  EXPECT_EQ(inner.kept.at<uint16_t>(7, 1), 20000);
  const auto uncut = source.LoadUncut(1);
  ASSERT_TRUE(uncut.ok());
  EXPECT_EQ(uncut->depth.at<uint16_t>(7, 1), 20000);
}

TEST(DepthCutSourceTest, CountsEachFrameOnceHoweverOftenItIsLoaded) {
  RampSource inner;
  DepthCutSource source(inner, 0.1, 1.5);
  std::vector<std::thread> readers;
  for (int t = 0; t < 4; ++t) {
    readers.emplace_back([&source] {
      for (size_t i = 0; i < 3; ++i) ASSERT_TRUE(source.LoadFrame(i).ok());
    });
  }
  for (std::thread& reader : readers) reader.join();
  EXPECT_EQ(source.frames_with_depth_beyond(), 3u);
  EXPECT_EQ(source.pixels_cut_beyond(), 3u * 5u * 3u);
  EXPECT_EQ(source.pixels_cut_below(), 0u);
}

// §3.3.1: with a depth-to-colour affine of one pixel right and one row down, the depth of pixel
// (x, y) is read at (x + 1, y + 1), cut or not; a rig that is not registered is left to its
// extrinsic.
TEST(DepthCutSourceTest, AppliesTheAffineCorrectionToRegisteredDepth) {
  RampSource inner;
  inner.mutable_calibration().depth_to_color_affine = {1, 0, 1, 0, 1, 1};
  DepthCutSource source(inner, 0.1, 10.0);
  EXPECT_TRUE(source.affine_applied());
  for (const bool cut : {true, false}) {
    const auto frame = cut ? source.LoadFrame(0) : source.LoadUncut(0);
    ASSERT_TRUE(frame.ok()) << frame.status();
    for (int y = 0; y < 8; ++y) {
      for (int x = 0; x < 4; ++x) {
        const uint16_t expected = x == 0 || y == 0 ? 0 : inner.kept.at<uint16_t>(y - 1, x - 1);
        EXPECT_EQ(frame->depth.at<uint16_t>(y, x), expected) << x << " " << y << " cut " << cut;
      }
    }
  }
  EXPECT_EQ(inner.kept.at<uint16_t>(7, 3), 20000);  // the inner buffer is untouched

  inner.mutable_calibration().depth_registered_to_color = false;
  EXPECT_FALSE(source.affine_applied());
  inner.mutable_calibration().depth_registered_to_color = true;
  inner.mutable_calibration().depth_to_color_affine = {1, 0, 0, 0, 1, 0};
  EXPECT_FALSE(source.affine_applied());
}

}  // namespace
}  // namespace rgbd
