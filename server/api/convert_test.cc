// SessionFromProto / CalibrationFromProto: every CreateSession field against docs/api.md, without
// a network. Each refused request is INVALID_ARGUMENT (RESOURCE_EXHAUSTED for too many frames)
// with the offending field's name in the message.
#include "server/api/convert.h"

#include <gtest/gtest.h>

#include <functional>
#include <limits>

namespace rgbd::server {
namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr int32_t kMaxFrames = 1000;

// What `rgbd upload` sends for the TUM fr1 sample.
v1::CreateSessionRequest TumRequest() {
  v1::CreateSessionRequest r;
  r.set_name("fr1/rpy");
  r.set_device("kinect-v1");
  auto* color = r.mutable_calibration()->mutable_color();
  color->set_width(640);
  color->set_height(480);
  color->set_fx(517.3);
  color->set_fy(516.5);
  color->set_cx(318.6);
  color->set_cy(255.3);
  for (double k : {0.2624, -0.9531, -0.0054, 0.0026, 1.1633}) color->add_distortion(k);
  *r.mutable_calibration()->mutable_depth() = *color;
  auto* pose = r.mutable_calibration()->mutable_color_from_depth();
  pose->set_qw(1.0);
  r.mutable_calibration()->set_depth_units_per_metre(5000);
  r.mutable_calibration()->set_depth_registered_to_color(true);
  for (double a : {1.0, 0.0, 0.0, 0.0, 1.0, 0.0}) r.mutable_calibration()->add_depth_to_color_affine(a);
  r.set_expected_frames(200);
  r.set_color_codec(v1::COLOR_CODEC_JPEG);
  r.set_depth_codec(v1::DEPTH_CODEC_ZSTD_DELTA);
  r.set_pipeline_options_json(R"({"depth_max": 3.5, "no_rgb": true})");
  r.set_client_key("0123456789abcdef");
  return r;
}

absl::Status Check(const v1::CreateSessionRequest& request) {
  return SessionFromProto(request, kMaxFrames, /*owner=*/7).status();
}

void ExpectRefused(const std::function<void(v1::CreateSessionRequest&)>& change, const std::string& field,
                   absl::StatusCode code = absl::StatusCode::kInvalidArgument) {
  v1::CreateSessionRequest request = TumRequest();
  change(request);
  const absl::Status status = Check(request);
  EXPECT_EQ(status.code(), code) << field << ": " << status;
  EXPECT_NE(status.message().find(field), std::string::npos) << "the message names " << field << ": " << status;
}

v1::CameraIntrinsics& Color(v1::CreateSessionRequest& r) { return *r.mutable_calibration()->mutable_color(); }
v1::CameraIntrinsics& Depth(v1::CreateSessionRequest& r) { return *r.mutable_calibration()->mutable_depth(); }

TEST(SessionFromProtoTest, AcceptsWhatTheClientsSend) {
  auto record = SessionFromProto(TumRequest(), kMaxFrames, 7);
  ASSERT_TRUE(record.ok()) << record.status();
  EXPECT_EQ(record->owner, 7);
  EXPECT_EQ(record->color_width, 640);
  EXPECT_EQ(record->depth_height, 480);
  EXPECT_EQ(record->expected_frames, 200);
  EXPECT_EQ(record->pipeline_options_json, R"({"depth_max": 3.5, "no_rgb": true})");

  // The Python client: no depth camera's distortion, no affine, empty pipeline options.
  v1::CreateSessionRequest minimal = TumRequest();
  minimal.mutable_calibration()->clear_depth();
  minimal.mutable_calibration()->clear_color_from_depth();
  minimal.mutable_calibration()->clear_depth_to_color_affine();
  Color(minimal).clear_distortion();
  minimal.clear_pipeline_options_json();
  EXPECT_TRUE(Check(minimal).ok()) << Check(minimal);

  // Every distortion length OpenCV accepts, with the coefficients past k3 zero.
  for (int n : {0, 4, 5, 8, 12, 14}) {
    v1::CreateSessionRequest r = TumRequest();
    Color(r).clear_distortion();
    for (int i = 0; i < n; ++i) Color(r).add_distortion(i < 5 ? 0.01 : 0.0);
    EXPECT_TRUE(Check(r).ok()) << n << " values: " << Check(r);
  }
  // A depth camera of its own size, not registered to the colour camera.
  v1::CreateSessionRequest separate = TumRequest();
  separate.mutable_calibration()->set_depth_registered_to_color(false);
  Depth(separate).set_width(320);
  Depth(separate).set_height(240);
  Depth(separate).set_cx(160);
  Depth(separate).set_cy(120);
  auto record2 = SessionFromProto(separate, kMaxFrames, 7);
  ASSERT_TRUE(record2.ok()) << record2.status();
  EXPECT_EQ(record2->depth_width, 320);
}

TEST(SessionFromProtoTest, PipelineOptionsMustBeAJsonObject) {
  ExpectRefused([](auto& r) { r.set_pipeline_options_json("not json"); }, "pipeline_options_json");
  ExpectRefused([](auto& r) { r.set_pipeline_options_json("[1, 2]"); }, "pipeline_options_json");
  ExpectRefused([](auto& r) { r.set_pipeline_options_json("\"depth_max\""); }, "pipeline_options_json");
  ExpectRefused([](auto& r) { r.set_pipeline_options_json("{\"depth_max\": 1"); }, "pipeline_options_json");
  ExpectRefused([](auto& r) { r.set_pipeline_options_json("{} {}"); }, "pipeline_options_json");
  ExpectRefused([](auto& r) { r.set_pipeline_options_json("{\"a\": \"" + std::string(70000, 'x') + "\"}"); },
                "pipeline_options_json");
}

TEST(SessionFromProtoTest, CalibrationSourceIsOneOfTheNamedOnes) {
  ExpectRefused([](auto& r) { r.mutable_calibration()->set_source("guessed"); }, "calibration.source");
  ExpectRefused([](auto& r) { r.mutable_calibration()->set_source_detail(std::string(2000, 'x')); },
                "calibration.source_detail");
  v1::CreateSessionRequest request = TumRequest();
  request.mutable_calibration()->set_source("published");
  EXPECT_TRUE(Check(request).ok());
}

TEST(SessionFromProtoTest, DistortionAndAffineLengths) {
  ExpectRefused(
      [](auto& r) {
        for (int i = 0; i < 95; ++i) Color(r).add_distortion(0.0);  // 100 values
      },
      "calibration.color.distortion");
  ExpectRefused([](auto& r) { Depth(r).add_distortion(0.0); }, "calibration.depth.distortion");  // 6
  ExpectRefused([](auto& r) { Color(r).clear_distortion(), Color(r).add_distortion(0.1); },
                "calibration.color.distortion");
  // s1 of the thin-prism model (12 values): the pipeline would ignore it.
  ExpectRefused(
      [](auto& r) {
        for (double k : {0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0}) Color(r).add_distortion(k);
      },
      "calibration.color.distortion[8]");
  ExpectRefused([](auto& r) { Color(r).set_distortion(1, kNan); }, "calibration.color.distortion[1]");
  ExpectRefused([](auto& r) { r.mutable_calibration()->add_depth_to_color_affine(0.0); },  // 7 values
                "calibration.depth_to_color_affine");
  ExpectRefused([](auto& r) { r.mutable_calibration()->mutable_depth_to_color_affine()->Truncate(2); },
                "calibration.depth_to_color_affine");
}

TEST(SessionFromProtoTest, IntrinsicsSizesAndUnits) {
  ExpectRefused([](auto& r) { Color(r).set_fx(kNan); }, "calibration.color.fx");
  ExpectRefused([](auto& r) { Color(r).set_fy(-516.5); }, "calibration.color.fy");
  ExpectRefused([](auto& r) { Depth(r).set_fx(0.0); }, "calibration.depth.fx");
  ExpectRefused([](auto& r) { Color(r).set_cx(700.0); }, "calibration.color.cx");
  ExpectRefused([](auto& r) { Color(r).set_cy(kNan); }, "calibration.color.cy");
  ExpectRefused([](auto& r) { r.mutable_calibration()->set_depth_units_per_metre(0.0); },
                "calibration.depth_units_per_metre");
  ExpectRefused([](auto& r) { r.mutable_calibration()->set_depth_units_per_metre(-1.0); },
                "calibration.depth_units_per_metre");
  // A 16384x16384 session: accepted before, though no frame within the payload limit matches it.
  ExpectRefused(
      [](auto& r) {
        Color(r).set_width(16384), Color(r).set_height(16384);
        r.mutable_calibration()->clear_depth();
      },
      "calibration.color.width");
  ExpectRefused([](auto& r) { Color(r).set_width(0); }, "calibration.color.width");
  ExpectRefused([](auto& r) { Depth(r).set_height(0); }, "calibration.depth.height");
  ExpectRefused([](auto& r) { r.mutable_calibration()->mutable_color_from_depth()->set_qw(2.0); },
                "calibration.color_from_depth");
  ExpectRefused([](auto& r) { r.mutable_calibration()->mutable_color_from_depth()->set_qw(0.0); },
                "calibration.color_from_depth");
  ExpectRefused([](auto& r) { r.mutable_calibration()->mutable_color_from_depth()->set_tx(kNan); },
                "calibration.color_from_depth");
  // Registered depth of another size than the colour.
  ExpectRefused([](auto& r) { Depth(r).set_width(320), Depth(r).set_cx(160); },
                "calibration.depth_registered_to_color");
}

TEST(SessionFromProtoTest, FramesCodecsAndLengths) {
  ExpectRefused([](auto& r) { r.set_expected_frames(0); }, "expected_frames");
  ExpectRefused([](auto& r) { r.set_expected_frames(kMaxFrames + 1); }, "max_frames_per_session",
                absl::StatusCode::kResourceExhausted);
  ExpectRefused([](auto& r) { r.set_color_codec(v1::COLOR_CODEC_UNSPECIFIED); }, "color_codec");
  ExpectRefused([](auto& r) { r.set_depth_codec(static_cast<v1::DepthCodec>(9)); }, "depth_codec");
  ExpectRefused([](auto& r) { r.set_name(std::string(1025, 'n')); }, "name");
  ExpectRefused([](auto& r) { r.set_device(std::string(1025, 'd')); }, "device");
  ExpectRefused([](auto& r) { r.set_client_key(std::string(257, 'k')); }, "client_key");
  ExpectRefused([](auto& r) { r.mutable_calibration()->set_calibration_ref(std::string(1025, 'c')); },
                "calibration.calibration_ref");
}

}  // namespace
}  // namespace rgbd::server
