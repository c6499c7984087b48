#include "worker/pipeline/color_camera_check.h"

#include <gtest/gtest.h>

#include <string>

namespace rgbd {
namespace {

// Frames that must never be read: the cases below are decided by the calibration alone.
class UnreadSource : public FrameSource {
 public:
  explicit UnreadSource(RgbdCalibration calibration) : calibration_(std::move(calibration)) {}
  const RgbdCalibration& calibration() const override { return calibration_; }
  size_t size() const override { return 10; }
  absl::StatusOr<RgbdFrame> LoadFrame(size_t) override {
    ADD_FAILURE() << "a frame was read";
    return absl::InternalError("not readable");
  }

 private:
  RgbdCalibration calibration_;
};

// Only a guessed colour camera is re-estimated: a user's file, published values and a dataset
// that calibrates both cameras apart (a rig's factory calibration) are kept as given.
TEST(ColorCameraCheckTest, KeepsCalibrationsThatDescribeTheColourCamera) {
  struct Case {
    std::string source;
    bool registered;
    std::string why;
  };
  for (const Case& c :
       {Case{"file", true, "\"file\""}, Case{"published", true, "\"published\""}, Case{"dataset", false, "apart"}}) {
    RgbdCalibration calibration;
    calibration.source = c.source;
    calibration.depth_registered_to_color = c.registered;
    calibration.color.fx = 611.0;
    UnreadSource source(calibration);
    const auto check = CheckColorCamera(source, calibration, ColorCameraCheckOptions{});
    ASSERT_TRUE(check.ok()) << check.status();
    EXPECT_FALSE(check->run) << c.source;
    EXPECT_FALSE(check->report["run"].get<bool>());
    EXPECT_NE(check->report["why"].get<std::string>().find(c.why), std::string::npos) << check->report.dump();
    EXPECT_DOUBLE_EQ(check->calibration.color.fx, 611.0);
  }
}

}  // namespace
}  // namespace rgbd
