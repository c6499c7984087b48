#include "worker/features/track_refinement.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>

namespace rgbd {
namespace {

PinholeCamera Camera() {
  PinholeCamera c;
  c.width = 320;
  c.height = 240;
  c.fx = c.fy = 300.0;
  c.cx = 160.0;
  c.cy = 120.0;
  return c;
}

// A smooth random texture (blurred noise, 0-255), CV_32F.
cv::Mat Texture(int width, int height, uint32_t seed) {
  cv::Mat noise(height, width, CV_32F);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0.0, 255.0);
  cv::Mat smooth;
  cv::GaussianBlur(noise, smooth, cv::Size(0, 0), 2.0);
  cv::normalize(smooth, smooth, 0, 255, cv::NORM_MINMAX);
  return smooth;
}

Eigen::Matrix3d K(const PinholeCamera& c) {
  Eigen::Matrix3d k;
  k << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1;
  return k;
}

Eigen::Vector2d Apply(const Eigen::Matrix3d& H, const Eigen::Vector2d& x) {
  const Eigen::Vector3d h = H * Eigen::Vector3d(x.x(), x.y(), 1.0);
  return h.head<2>() / h.z();
}

// Two views of a scene under a pure rotation of the camera (the image motion is then exactly the
// homography K R K^-1 whatever the depth), plus a brightness change: frame 0 is the reference
// texture, frame 1 its warp. The tracks' second observations are the true positions plus noise.
struct Scene {
  std::map<int, cv::Mat> images;
  std::vector<Rigid3d> world_from_camera;
  std::vector<Track> tracks;
  Eigen::Matrix3d H;  // the true image motion, frame 0 -> frame 1
};

Scene MakeScene(double roll_deg, double noise_px, uint32_t seed) {
  const PinholeCamera c = Camera();
  Scene s;
  const cv::Mat reference = Texture(c.width, c.height, seed);
  // Camera 1 = camera 0 rotated about its optical axis and a little about y.
  const Eigen::Matrix3d world_from_1 = (Eigen::AngleAxisd(roll_deg * M_PI / 180, Eigen::Vector3d::UnitZ()) *
                                        Eigen::AngleAxisd(2.0 * M_PI / 180, Eigen::Vector3d::UnitY()))
                                           .toRotationMatrix();
  s.world_from_camera = {Rigid3d::Identity(), Rigid3d::Identity()};
  s.world_from_camera[1].linear() = world_from_1;
  const Eigen::Matrix3d H = K(c) * world_from_1.transpose() * K(c).inverse();  // pixels 0 -> 1
  s.H = H;
  cv::Mat Hcv(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) Hcv.at<double>(r, k) = H(r, k);
  }
  cv::Mat warped;
  cv::warpPerspective(reference, warped, Hcv, reference.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  warped = warped * 0.8 + 20.0;  // exposure change
  s.images[0] = reference;
  s.images[1] = warped;
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_px);
  for (int y = 40; y <= 200; y += 20) {
    for (int x = 40; x <= 280; x += 20) {
      const Eigen::Vector2d x0(x + 0.3, y + 0.7);
      const Eigen::Vector2d x1 = Apply(H, x0);
      if (x1.x() < 30 || x1.y() < 30 || x1.x() > c.width - 30 || x1.y() > c.height - 30) continue;
      Track t;
      TrackObservation a, b;
      a.frame = 0;
      a.pixel = x0;
      b.frame = 1;
      b.pixel = x1 + Eigen::Vector2d(noise(rng), noise(rng));
      t.observations = {b, a};  // any order: the reference is found by frame
      s.tracks.push_back(t);
    }
  }
  return s;
}

// How far the two views disagree on the scene point: frame 0's observation mapped into frame 1 by
// the true image motion, against frame 1's observation (RMS, pixels). That disagreement is what
// triangulation turns into depth error; the refinement removes it whichever view is moved.
double RmsError(const Scene& s) {
  double sum = 0;
  for (const Track& t : s.tracks) {
    const Eigen::Vector2d& x0 = t.observations[1].pixel;  // frame 0 (stored second)
    const Eigen::Vector2d& x1 = t.observations[0].pixel;
    sum += (Apply(s.H, x0) - x1).squaredNorm();
  }
  return std::sqrt(sum / s.tracks.size());
}

TEST(TrackRefinementTest, AlignsNoisyObservationsToTheReference) {
  Scene s = MakeScene(/*roll_deg=*/3.0, /*noise_px=*/0.8, 1);
  ASSERT_GT(s.tracks.size(), 50u);
  const double before = RmsError(s);
  EXPECT_GT(before, 0.8);
  std::vector<Eigen::Vector2d> detected;  // frame 1's observations
  for (const Track& t : s.tracks) detected.push_back(t.observations[0].pixel);
  TrackRefinementOptions options;
  const TrackRefinementStats stats =
      RefineTrackObservations(Camera(), s.images, s.world_from_camera, options, &s.tracks);
  EXPECT_EQ(stats.tracks, static_cast<int>(s.tracks.size()));
  EXPECT_EQ(stats.observations, static_cast<int>(s.tracks.size()));
  EXPECT_GT(stats.refined, 0.9 * stats.observations);
  // The reference (the middle key frame of a track: of two, the later one) is never moved.
  for (size_t i = 0; i < s.tracks.size(); ++i) EXPECT_EQ(s.tracks[i].observations[0].pixel, detected[i]);
  const double after = RmsError(s);
  EXPECT_LT(after, 0.3) << "before " << before << " refined " << stats.refined << "/" << stats.observations
                        << " median shift " << stats.median_shift_px;
}

// At a 20 deg roll a translation-only patch comparison fails; the rotation pre-warp from the poses
// makes it work.
TEST(TrackRefinementTest, RotationPrewarpHandlesLargeRoll) {
  Scene with = MakeScene(20.0, 0.8, 2);
  Scene without = with;
  TrackRefinementOptions options;
  const TrackRefinementStats a =
      RefineTrackObservations(Camera(), with.images, with.world_from_camera, options, &with.tracks);
  options.rotation_prewarp = false;
  const TrackRefinementStats b =
      RefineTrackObservations(Camera(), without.images, without.world_from_camera, options, &without.tracks);
  EXPECT_GT(a.refined, 0.9 * a.observations);
  EXPECT_LT(RmsError(with), 0.15);
  // Without the pre-warp most alignments are rejected (low ZNCC) or wrong.
  EXPECT_TRUE(b.refined < 0.5 * b.observations || RmsError(without) > 2 * RmsError(with))
      << b.refined << " of " << b.observations << ", rms " << RmsError(without);
}

// Observations whose patch cannot be aligned (a different image content) keep their detection.
TEST(TrackRefinementTest, UnalignableObservationsAreKept) {
  Scene s = MakeScene(3.0, 0.8, 3);
  s.images[1] = Texture(Camera().width, Camera().height, 99);  // unrelated content
  std::vector<Eigen::Vector2d> detected;  // frame 0's observations (the ones aligned)
  for (const Track& t : s.tracks) detected.push_back(t.observations[1].pixel);
  TrackRefinementOptions options;
  const TrackRefinementStats stats =
      RefineTrackObservations(Camera(), s.images, s.world_from_camera, options, &s.tracks);
  EXPECT_LT(stats.refined, 0.1 * stats.observations);
  EXPECT_EQ(stats.refined + stats.rejected, stats.observations);
  int unchanged = 0;
  for (size_t i = 0; i < s.tracks.size(); ++i) unchanged += s.tracks[i].observations[1].pixel == detected[i];
  EXPECT_EQ(unchanged, stats.rejected);
}

TEST(TrackRefinementTest, TracksOutsideTheImagesAreLeftAlone) {
  Scene s = MakeScene(3.0, 0.8, 4);
  std::map<int, cv::Mat> one = {{0, s.images[0]}};
  const std::vector<Track> before = s.tracks;
  const TrackRefinementStats stats =
      RefineTrackObservations(Camera(), one, s.world_from_camera, TrackRefinementOptions(), &s.tracks);
  EXPECT_EQ(stats.tracks, 0);
  for (size_t i = 0; i < s.tracks.size(); ++i)
    EXPECT_EQ(s.tracks[i].observations[0].pixel, before[i].observations[0].pixel);
}

TEST(TrackRefinementTest, UndistortedGreyMatchesThePixelModel) {
  PinholeCamera c = Camera();
  c.distortion = {0.1, -0.05, 0.001, -0.001, 0.0};
  ASSERT_TRUE(c.HasDistortion());
  // A raw image whose value is its own raw x coordinate: after undistortion, the value at ideal pixel
  // p must be the raw x that p maps to.
  cv::Mat raw(c.height, c.width, CV_8UC1);
  for (int v = 0; v < raw.rows; ++v) {
    for (int u = 0; u < raw.cols; ++u) raw.at<uint8_t>(v, u) = static_cast<uint8_t>(u * 255 / (c.width - 1));
  }
  const cv::Mat out = UndistortedGrey(raw, c);
  ASSERT_EQ(out.type(), CV_32F);
  const PinholeCamera ideal = c.WithoutDistortion();
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(60, 50), Eigen::Vector2d(160, 120), Eigen::Vector2d(250, 200)}) {
    const Eigen::Vector2d r = c.Project(ideal.Unproject(p, 1.0));
    EXPECT_NEAR(out.at<float>(static_cast<int>(p.y()), static_cast<int>(p.x())), r.x() * 255 / (c.width - 1), 1.5);
  }
}

TEST(TrackRefinementTest, OptionsAreChecked) {
  TrackRefinementOptions o;
  std::string why;
  EXPECT_TRUE(o.Check(&why));
  o.half_window = 0;
  EXPECT_FALSE(o.Check(&why));
  o = TrackRefinementOptions();
  o.max_shift_px = 0;
  EXPECT_FALSE(o.Check(&why));
}

}  // namespace
}  // namespace rgbd
