// The pipeline's stages in order (docs/pipeline.md):
//   decode    frames are read (and decoded) one ahead by a prefetch thread, so
//   the CPU-bound
//             stages never wait for PNG/JPEG decoding;
//   odometry  the initial pose of every frame (paper §3.4.2, first paragraph):
//   point-to-plane ICP
//             against the model ray-cast from the TSDF (frame-to-model,
//             KinectFusion style);
//   fusion    every frame's undistorted depth (eq. 9) and colour into the
//   sparse TSDF; meshing   marching cubes, removal of small pieces, quadric
//   decimation; export    Draco, PLY, TUM trajectories, report.json.
// The paper's RGB stages (§3.3, §3.4.2-3.4.4) come after odometry as they land.
#include "worker/pipeline/pipeline.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <mutex>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <set>
#include <thread>

#include "absl/strings/str_cat.h"
#include "common/dataset/trajectory_io.h"
#include "common/util/process_stats.h"
#include "common/util/status_macros.h"
#include "worker/dense/dense_enhancement.h"
#include "worker/depth/depth_registration.h"
#include "worker/evaluation/depth_consistency.h"
#include "worker/evaluation/range_evaluation.h"
#include "worker/export/draco_codec.h"
#include "worker/export/file_util.h"
#include "worker/export/gltf_io.h"
#include "worker/export/ply_io.h"
#include "worker/features/front_end.h"
#include "worker/features/rolling_shutter.h"
#include "worker/fusion/tsdf_volume.h"
#include "worker/meshing/decimate.h"
#include "worker/meshing/marching_cubes.h"
#include "worker/meshing/mesh_cleanup.h"
#include "worker/meshing/vertex_clustering.h"
#include "worker/odometry/depth_odometry.h"
#include "worker/optimization/depth_refinement.h"
#include "worker/optimization/loop_closure.h"
#include "worker/pipeline/color_camera_check.h"
#include "worker/pipeline/depth_cut_source.h"
#include "worker/pipeline/streaming_rgb.h"
#include "worker/sfm/sfm_registration.h"

namespace rgbd {
namespace {

// How many times a depth image's width halves below 640 pixels (the resolution the odometry's
// pixel strides are set for): 0 for 640 and wider, 1 for 320, 2 for 160 (a phone's 256: 1).
int DepthHalvingsBelow640(int width) {
  int halvings = 0;
  while (halvings < 4 && (width << (halvings + 1)) <= 640 + 64) ++halvings;
  return halvings;
}

namespace fs = std::filesystem;

// Seconds spent per stage, in the order stages first ran.
class StageTimes {
 public:
  void Add(const std::string& stage, double seconds) {
    if (!seconds_.count(stage)) order_.push_back(stage);
    seconds_[stage] += seconds;
  }
  nlohmann::json ToJson() const {
    nlohmann::json json = nlohmann::json::object();
    for (const std::string& stage : order_) json[stage] = {{"seconds", seconds_.at(stage)}};
    return json;
  }

 private:
  std::vector<std::string> order_;
  std::map<std::string, double> seconds_;
};

// A pool of buffers handed back and forth between threads, so that the frame loop does not
// allocate images per frame: a consumer gives back what it is done with, a producer takes a spent
// buffer (or a fresh, empty one when none is spare) and refills it.
template <typename T>
class Recycler {
 public:
  T Take() {
    std::lock_guard<std::mutex> lock(mutex_);
    if (spare_.empty()) return T();
    T item = std::move(spare_.back());
    spare_.pop_back();
    return item;
  }
  void Give(T item) {
    std::lock_guard<std::mutex> lock(mutex_);
    spare_.push_back(std::move(item));
  }

 private:
  std::mutex mutex_;
  std::vector<T> spare_;
};

// A frame ready for tracking: read, decoded and preprocessed (eq. 9 depth, pyramid, normals).
struct PreparedFrame {
  RgbdFrame frame;            // the colour stays for the fusion; the raw depth only where it colours it
  DepthPyramid pyramid;       // for DepthOdometry::TrackPreprocessed
  cv::Mat undistorted_depth;  // metres on the undistorted pinhole grid, for TsdfVolume::Integrate
  double load_seconds = 0.0;
  double preprocess_seconds = 0.0;
};

// Reads and preprocesses frames in order on a background thread, at most `capacity` ahead of the
// tracker, so that PNG decoding and the depth pyramid of frame i+1 overlap the ICP of frame i.
// The source is only ever called from that thread. A live source is waited on frame by frame
// (FrameSource::WaitForFrame); Next() returns nullopt once the sequence is complete.
class FramePrefetcher {
 public:
  // keep_raw_depth: a two-camera rig's fusion colours the depth pixels through their raw depth
  // (DepthToColorMapper::ColorOnDepthGrid); otherwise the raw depth is dropped once the pyramid
  // holds it in metres.
  FramePrefetcher(FrameSource& source, DepthPreprocessor preprocessor, size_t capacity,
                  Recycler<DepthPyramid>& pyramids, Recycler<cv::Mat>& depth_buffers, bool keep_raw_depth)
      : source_(source),
        preprocessor_(std::move(preprocessor)),
        capacity_(capacity),
        keep_raw_depth_(keep_raw_depth),
        pyramids_(pyramids),
        depth_buffers_(depth_buffers),
        thread_([this] { Run(); }) {}
  ~FramePrefetcher() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    changed_.notify_all();
    thread_.join();
  }

  // The next frame in order, nullopt after the last one, or the error that stopped the reading.
  absl::StatusOr<std::optional<PreparedFrame>> Next() {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [this] { return !queue_.empty() || done_; });
    if (queue_.empty()) {
      if (!status_.ok()) return status_;
      return std::nullopt;
    }
    PreparedFrame item = std::move(queue_.front());
    queue_.pop_front();
    changed_.notify_all();
    return std::optional<PreparedFrame>(std::move(item));
  }

 private:
  absl::StatusOr<PreparedFrame> Prepare(size_t index) {
    PreparedFrame item;
    Stopwatch watch;
    ASSIGN_OR_RETURN(item.frame, source_.LoadFrame(index));
    item.load_seconds = watch.Seconds();
    watch.Restart();
    item.pyramid = pyramids_.Take();
    RETURN_IF_ERROR(preprocessor_.Process(item.frame, &item.pyramid));
    item.undistorted_depth = depth_buffers_.Take();
    preprocessor_.UndistortDepth(item.pyramid.levels[0].depth, &item.undistorted_depth);
    if (!keep_raw_depth_) item.frame.depth.release();  // the pyramid holds it in metres
    item.preprocess_seconds = watch.Seconds();
    return item;
  }

  void Run() {
    absl::Status status;
    for (size_t i = 0;; ++i) {
      absl::StatusOr<bool> available = source_.WaitForFrame(i);
      if (!available.ok() || !*available) {
        status = available.status();
        break;
      }
      absl::StatusOr<PreparedFrame> item = Prepare(i);
      if (!item.ok()) {
        status = item.status();
        break;
      }
      std::unique_lock<std::mutex> lock(mutex_);
      changed_.wait(lock, [this] { return stop_ || queue_.size() < capacity_; });
      if (stop_) return;
      queue_.push_back(std::move(*item));
      changed_.notify_all();
    }
    std::lock_guard<std::mutex> lock(mutex_);
    status_ = status;
    done_ = true;
    changed_.notify_all();
  }

  FrameSource& source_;
  DepthPreprocessor preprocessor_;  // this thread's own (it keeps scratch buffers)
  const size_t capacity_;
  const bool keep_raw_depth_;
  Recycler<DepthPyramid>& pyramids_;
  Recycler<cv::Mat>& depth_buffers_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<PreparedFrame> queue_;
  absl::Status status_;  // why the reading stopped early (OK: the sequence is complete)
  bool done_ = false;
  bool stop_ = false;
  std::thread thread_;
};

// Publishes live previews (PipelineHooks::preview) on its own thread: the tracker hands over a
// mesh of the model so far and the trajectory, and goes on while the mesh is clustered, encoded
// and passed to the callback. One preview at a time: Offer() declines while one is in flight.
class PreviewPublisher {
 public:
  PreviewPublisher(const PreviewCallback& callback, float cell_size) : callback_(callback), cell_size_(cell_size) {}
  ~PreviewPublisher() {
    if (in_flight_.valid()) in_flight_.wait();
  }
  bool Busy() const {
    return in_flight_.valid() && in_flight_.wait_for(std::chrono::seconds(0)) != std::future_status::ready;
  }
  void Offer(TriangleMesh mesh, std::vector<StampedPose> trajectory) {
    if (Busy()) return;
    const int sequence = ++sequence_;
    in_flight_ =
        std::async(std::launch::async, [this, sequence, mesh = std::move(mesh), trajectory = std::move(trajectory)] {
          PipelinePreview preview;
          preview.sequence = sequence;
          preview.frames_processed = trajectory.size();
          preview.newest_frame_timestamp = trajectory.empty() ? 0.0 : trajectory.back().timestamp;
          preview.trajectory_tum = FormatTumTrajectory(trajectory);
          const TriangleMesh coarse = ClusterVertices(mesh, cell_size_);
          DracoOptions draco;
          draco.position_bits = 10;
          draco.normal_bits = 0;  // a preview is looked at, not measured: colours only
          draco.compression_level = 3;
          if (coarse.num_triangles() > 0) {
            absl::StatusOr<std::string> bytes = EncodeDraco(coarse, draco);
            if (bytes.ok()) preview.mesh_drc = std::move(*bytes);
          }
          callback_(preview);
        });
  }

 private:
  const PreviewCallback& callback_;
  const float cell_size_;
  int sequence_ = 0;
  std::future<void> in_flight_;
};

// Integrates frames into the TSDF on its own thread, so that fusing frame i
// overlaps tracking frame i+1 (which reads only the last model prediction).
// Drain() waits until every queued frame is in the volume: called before each
// ray cast, it keeps frame-to-model tracking identical to the serial order.
class FusionThread {
 public:
  struct Item {
    cv::Mat depth_m;  // undistorted depth, metres
    cv::Mat colour;   // raw colour (undistorted here), or empty
    Rigid3d world_from_camera;
  };
  FusionThread(TsdfVolume& volume, const PinholeCamera& camera, const cv::Mat& undistort_x, const cv::Mat& undistort_y,
               Recycler<cv::Mat>& depth_buffers)
      : volume_(volume),
        camera_(camera),
        undistort_x_(undistort_x),
        undistort_y_(undistort_y),
        depth_buffers_(depth_buffers),
        thread_([this] { Run(); }) {}
  ~FusionThread() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    changed_.notify_all();
    thread_.join();
  }
  // Queues a frame; blocks while `kCapacity` frames wait already.
  void Push(Item item) {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [this] { return queue_.size() < kCapacity; });
    queue_.push_back(std::move(item));
    ++pending_;
    changed_.notify_all();
  }
  // Blocks until every pushed frame is integrated; returns the seconds spent
  // integrating so far.
  double Drain() {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [this] { return pending_ == 0; });
    return seconds_;
  }

 private:
  static constexpr size_t kCapacity = 2;
  void Run() {
    cv::Mat colour_undistorted;
    while (true) {
      Item item;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        changed_.wait(lock, [this] { return stop_ || !queue_.empty(); });
        if (queue_.empty()) return;  // stop_ with nothing left
        item = std::move(queue_.front());
        queue_.pop_front();
        changed_.notify_all();
      }
      Stopwatch watch;
      if (!item.colour.empty() && !undistort_x_.empty()) {
        cv::remap(item.colour, colour_undistorted, undistort_x_, undistort_y_, cv::INTER_LINEAR);
      } else {
        colour_undistorted = item.colour;
      }
      volume_.Integrate(item.depth_m, colour_undistorted, camera_, item.world_from_camera);
      depth_buffers_.Give(std::move(item.depth_m));
      std::lock_guard<std::mutex> lock(mutex_);
      seconds_ += watch.Seconds();
      --pending_;
      changed_.notify_all();
    }
  }

  TsdfVolume& volume_;
  const PinholeCamera camera_;
  const cv::Mat& undistort_x_;
  const cv::Mat& undistort_y_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<Item> queue_;
  Recycler<cv::Mat>& depth_buffers_;  // depth images integrated already go back here, for reuse
  size_t pending_ = 0;
  double seconds_ = 0.0;
  bool stop_ = false;
  std::thread thread_;
};

// The refined poses with their high-frequency part taken from the odometry: the refinement's
// correction of each frame, refined_i * odometry_i^-1, is averaged over its neighbours (Gaussian,
// sigma = `sigma_frames`) and applied to the odometry pose. The features fix the drift (low
// frequencies) but jitter from frame to frame with their pixel noise, while frame-to-model ICP is
// locally precise: on fr1/rpy the frame-to-frame error's median went 4.0 -> 2.9 mm with sigma 1,
// ATE unchanged (1.33 cm), so the model is fused with locally consistent poses.
std::vector<StampedPose> SmoothedCorrections(const std::vector<StampedPose>& odometry,
                                             const std::vector<StampedPose>& refined, double sigma_frames) {
  const int n = static_cast<int>(odometry.size());
  const int reach = static_cast<int>(std::ceil(3.0 * sigma_frames));
  std::vector<Rigid3d> correction(n);
  for (int i = 0; i < n; ++i) correction[i] = refined[i].world_from_camera * odometry[i].world_from_camera.inverse();
  std::vector<StampedPose> out = odometry;
  for (int i = 0; i < n; ++i) {
    const Eigen::Quaterniond reference(correction[i].linear());
    Eigen::Vector4d quaternion_sum = Eigen::Vector4d::Zero();
    Eigen::Vector3d translation_sum = Eigen::Vector3d::Zero();
    double weight_sum = 0.0;
    for (int j = std::max(0, i - reach); j <= std::min(n - 1, i + reach); ++j) {
      const double weight = std::exp(-0.5 * (j - i) * (j - i) / (sigma_frames * sigma_frames));
      Eigen::Quaterniond q(correction[j].linear());
      if (q.dot(reference) < 0.0) q.coeffs() = -q.coeffs();  // the same hemisphere, so the sum averages
      quaternion_sum += weight * q.coeffs();
      translation_sum += weight * correction[j].translation();
      weight_sum += weight;
    }
    Rigid3d mean = Rigid3d::Identity();
    mean.linear() = Eigen::Quaterniond(quaternion_sum / weight_sum).normalized().toRotationMatrix();
    mean.translation() = translation_sum / weight_sum;
    out[i].world_from_camera = Orthonormalized(mean * odometry[i].world_from_camera);
  }
  return out;
}

// The front end's colour poses and depth points moved into the refined world (§3.4.2 before §3.4.3):
// frame i's correction C_i = refined_i * odometry_i^-1 (on the world side) is applied to its colour
// pose and to the depth points its observations placed with the odometry pose; a track's point
// moves by the mean of its observations' moves. The SfM and Algorithms 2-3 then register the RGB
// model into the depth model the refined poses fused (mesh, trajectory.txt) rather than into the
// odometry's, and the seeded SfM starts from the refined colour poses.
RgbFrontEndResult FrontEndInRefinedWorld(const RgbFrontEndResult& front_end, const std::vector<StampedPose>& odometry,
                                         const std::vector<StampedPose>& refined) {
  const size_t n = std::min({odometry.size(), refined.size(), front_end.world_from_camera.size()});
  std::vector<Rigid3d> correction(n);
  for (size_t i = 0; i < n; ++i) correction[i] = refined[i].world_from_camera * odometry[i].world_from_camera.inverse();
  RgbFrontEndResult out = front_end;
  for (size_t i = 0; i < n; ++i)
    out.world_from_camera[i] = Orthonormalized(correction[i] * front_end.world_from_camera[i]);
  for (Track& track : out.tracks) {
    Eigen::Vector3d shift = Eigen::Vector3d::Zero();
    int moved = 0;
    for (TrackObservation& observation : track.observations) {
      if (observation.frame < 0 || static_cast<size_t>(observation.frame) >= n) continue;
      const Rigid3d& c = correction[static_cast<size_t>(observation.frame)];
      const Eigen::Vector3d before = observation.has_point ? observation.point_in_world : track.point_in_world;
      const Eigen::Vector3d after = c * before;
      shift += after - before;
      ++moved;
      if (observation.has_point) observation.point_in_world = after;
    }
    if (track.has_point && moved > 0) track.point_in_world += shift / moved;
  }
  return out;
}

// Fuses every frame of `source` into a fresh `volume` at `poses` (the joint optimization's refined
// depth poses): the frame loop's fusion ran with the odometry's, which the refinement corrects.
// Integration runs on its own thread while the next frame is read.
absl::Status FuseAgain(FrameSource& source, const std::vector<StampedPose>& poses, const RgbdCalibration& calibration,
                       const DepthPreprocessor& preprocessor, const TsdfOptions& tsdf_options,
                       const PinholeCamera& fusion_camera, const cv::Mat& undistort_x, const cv::Mat& undistort_y,
                       const DepthToColorMapper* colour_mapper, TsdfVolume* volume) {
  *volume = TsdfVolume(tsdf_options);
  Recycler<cv::Mat> depth_buffers;
  FusionThread fusion(*volume, fusion_camera, undistort_x, undistort_y, depth_buffers);
  cv::Mat depth_m;
  for (size_t i = 0; i < poses.size(); ++i) {
    ASSIGN_OR_RETURN(RgbdFrame frame, source.LoadFrame(i));
    RawDepthToMetres(frame.depth, calibration.depth_units_per_metre, tsdf_options.depth_min, tsdf_options.depth_max,
                     &depth_m);
    FusionThread::Item item;
    item.depth_m = depth_buffers.Take();
    preprocessor.UndistortDepth(depth_m, &item.depth_m);
    if (calibration.depth_registered_to_color) {
      item.colour = std::move(frame.color);
    } else if (colour_mapper != nullptr) {
      colour_mapper->ColorOnDepthGrid(frame.depth, frame.color, tsdf_options.depth_min, tsdf_options.depth_max,
                                      &item.colour);
    }
    item.world_from_camera = poses[i].world_from_camera;
    fusion.Push(std::move(item));
  }
  fusion.Drain();
  return absl::OkStatus();
}

// The joint optimization's trajectory against the odometry's on the depth images alone
// (depth_consistency.h): frames spread evenly over the scan, pairs chosen at the odometry's poses,
// each trajectory's median point-to-plane disagreement in units of the sensor's noise. The refined
// one is kept unless it disagrees more than `max_ratio` times as much as the odometry (0: no
// gate). Why a ratio: the odometry already absorbs what the depth itself gets wrong (its
// distortion, the depth camera's rolling shutter; fr1/rpy's ground truth disagrees more than
// either), so the same scan's odometry is the reference the refined poses are held to. It is a
// guard against gross failures, not a fine judge (docs/optimization.md "Never worse than depth
// alone"): on fr1/rpy the refinement that takes the ATE from 1.87 to 1.21 cm reads 1.6 times the
// odometry, on chess's 1000 frames the one that takes it from 3.39 to 4.74 cm reads 1.7 times, one
// with the colour camera given as 530 px and cx 310 instead of 585 and 320 (chess, 300 frames, ATE
// 2.04 -> 4.08 cm) 3.7 times.
struct DepthGateResult {
  bool keep = true;
  std::string why;
  nlohmann::json report;
};
absl::StatusOr<DepthGateResult> CheckRefinementAgainstDepth(FrameSource& source, const RgbdCalibration& calibration,
                                                            const DepthPreprocessor& preprocessor,
                                                            const TsdfOptions& tsdf_options,
                                                            const std::vector<StampedPose>& odometry,
                                                            const std::vector<StampedPose>& refined, double max_ratio) {
  DepthGateResult result;
  result.report = {{"enabled", max_ratio > 0.0}, {"max_ratio", max_ratio}};
  if (!(max_ratio > 0.0) || odometry.size() != refined.size() || odometry.empty()) return result;
  constexpr size_t kMaxFrames = 60;  // pairs grow with the square: ~0.1 s of scoring at 60
  const size_t n = odometry.size();
  const size_t count = std::min(n, kMaxFrames);
  std::vector<cv::Mat> depth;
  std::vector<double> stamps;
  std::vector<Rigid3d> odometry_poses, refined_poses;
  cv::Mat metres;
  for (size_t k = 0; k < count; ++k) {
    const size_t i = count > 1 ? k * (n - 1) / (count - 1) : 0;
    ASSIGN_OR_RETURN(const RgbdFrame frame, source.LoadFrame(i));
    RawDepthToMetres(frame.depth, calibration.depth_units_per_metre, tsdf_options.depth_min, tsdf_options.depth_max,
                     &metres);
    cv::Mat undistorted;
    preprocessor.UndistortDepth(metres, &undistorted);
    depth.push_back(std::move(undistorted));
    stamps.push_back(odometry[i].timestamp);
    odometry_poses.push_back(odometry[i].world_from_camera);
    refined_poses.push_back(refined[i].world_from_camera);
  }
  const PinholeCamera camera = calibration.depth.WithoutDistortion();
  DepthConsistencyOptions consistency;
  // A second apart, or a third of a shorter scan: the pairs must span more than the ICP's own
  // frame-to-frame steps, and a short scan still needs some.
  consistency.min_time_gap_s = std::min(consistency.min_time_gap_s, (stamps.back() - stamps.front()) / 3.0);
  const auto pairs = SelectConsistencyPairs(depth, stamps, camera, odometry_poses, consistency);
  const DepthConsistencyScore before = ScoreDepthConsistency(depth, camera, odometry_poses, pairs, consistency);
  const DepthConsistencyScore after = ScoreDepthConsistency(depth, camera, refined_poses, pairs, consistency);
  result.report["frames"] = depth.size();
  result.report["min_time_gap_s"] = consistency.min_time_gap_s;
  result.report["odometry"] = before.ToJson();
  result.report["refined"] = after.ToJson();
  constexpr int kMinPairs = 5;  // fewer pairs (a short or a still scan) say too little to overrule
  if (before.pairs < kMinPairs) {
    result.report["verdict"] = "too few overlapping frame pairs: not checked";
    return result;
  }
  // Poses that are right leave the noise model's own scatter, a median of 0.674 sigmas (|N(0, 1)|):
  // an odometry better than that (exact synthetic depth) does not make the bar stricter than it.
  constexpr double kNoiseMedianSigmas = 0.674;
  const double reference = std::max(before.median_sigmas, kNoiseMedianSigmas);
  const double ratio = after.median_sigmas / reference;
  result.report["reference_sigmas"] = reference;
  result.report["ratio"] = ratio;
  result.keep = ratio <= max_ratio;
  result.report["verdict"] = result.keep ? "kept" : "rejected";
  if (!result.keep) {
    result.why = absl::StrCat("the refined trajectory makes the depth images disagree ", ratio,
                              " times as much as the odometry (median ", after.median_sigmas, " against ", reference,
                              " sigmas of the depth noise, ", before.pairs,
                              " frame pairs): the depth odometry's trajectory is kept");
  }
  return result;
}

// While alive (and `enable`), OpenCV's functions run sequentially on their calling threads
// (cv::setNumThreads(0)); the previous thread count comes back at destruction. Process-wide: the
// worker runs one job at a time.
class SerialOpenCv {
 public:
  explicit SerialOpenCv(bool enable) : previous_(enable ? cv::getNumThreads() : -2) {
    if (enable) cv::setNumThreads(0);
  }
  ~SerialOpenCv() {
    if (previous_ != -2) cv::setNumThreads(previous_);
  }
  SerialOpenCv(const SerialOpenCv&) = delete;
  SerialOpenCv& operator=(const SerialOpenCv&) = delete;

 private:
  const int previous_;
};

// Reports progress and turns a "stop" answer into a cancellation.
class Progress {
 public:
  explicit Progress(const ProgressCallback& callback) : callback_(callback) {}
  // `stage_begin`..`stage_end` is the stage's share of the overall run.
  absl::Status Report(const std::string& stage, double fraction, double stage_begin, double stage_end) {
    overall_ = std::max(overall_, stage_begin + (stage_end - stage_begin) * std::clamp(fraction, 0.0, 1.0));
    if (callback_ && !callback_(stage, fraction, overall_)) return absl::CancelledError("canceled");
    return absl::OkStatus();
  }

 private:
  const ProgressCallback& callback_;
  double overall_ = 0.0;
};

// report.json "calibration" (CONTRACT.md; issue 25): where the numbers came from and the numbers.
// A source that did not say is reported as a fallback: nothing vouches for its numbers.
nlohmann::json CalibrationReport(const RgbdCalibration& calibration) {
  auto camera = [](const PinholeCamera& c) {
    return nlohmann::json{{"width", c.width}, {"height", c.height},        {"fx", c.fx}, {"fy", c.fy}, {"cx", c.cx},
                          {"cy", c.cy},       {"distortion", c.distortion}};
  };
  auto row_major = [](const Eigen::Matrix3d& r) {
    const Eigen::Matrix3d t = r.transpose();  // column-major storage of r^T = r row by row
    return std::vector<double>(t.data(), t.data() + 9);
  };
  const bool unsaid = calibration.source.empty();
  nlohmann::json out = {
      {"source", unsaid ? "fallback" : calibration.source},
      {"detail", unsaid ? "the frame source did not say where its calibration came from" : calibration.source_detail},
      {"color", camera(calibration.color)},
      {"depth", camera(calibration.depth)},
      {"depth_units_per_metre", calibration.depth_units_per_metre},
      {"depth_registered_to_color", calibration.depth_registered_to_color},
      {"color_from_depth",
       {{"rotation", row_major(calibration.color_from_depth.rotation())},
        {"translation", std::vector<double>(calibration.color_from_depth.translation().data(),
                                            calibration.color_from_depth.translation().data() + 3)}}}};
  // §3.3.1's marker correction, and whether the frames were moved by it (DepthCutSource).
  out["depth_to_color_affine"] = {{"matrix", calibration.depth_to_color_affine},
                                  {"applied", AppliesDepthToColorAffine(calibration)}};
  if (out["source"] == "fallback") {
    out["warning"] = "the intrinsics are generic defaults, not this sensor's: give a calibration file (rgbd calibrate)";
  }
  return out;
}

// Rotation as (roll, pitch, yaw) in degrees, R = Rz(yaw) Ry(pitch) Rx(roll), as
// Table 4 lists the registration's rotation angles.
std::vector<double> RollPitchYawDeg(const Eigen::Matrix3d& r) {
  const double to_deg = 180.0 / M_PI;
  return {std::atan2(r(2, 1), r(2, 2)) * to_deg, std::asin(std::clamp(-r(2, 0), -1.0, 1.0)) * to_deg,
          std::atan2(r(1, 0), r(0, 0)) * to_deg};
}

// Key frames by the paper's baseline criterion (§3.3.2, eq. 8: baseline over 10
// cm from the initial poses); a rotation over 15 degrees also starts one, since
// a pure rotation sees new surfaces without a baseline. The
// correspondence-ratio half of eq. 8 needs the features of §3.3.1.
std::vector<size_t> SelectKeyframes(const std::vector<StampedPose>& poses) {
  constexpr double kMinBaseline = 0.10;     // metres
  constexpr double kMinRotationDeg = 15.0;  // degrees
  std::vector<size_t> keyframes;
  for (size_t i = 0; i < poses.size(); ++i) {
    if (keyframes.empty()) {
      keyframes.push_back(i);
      continue;
    }
    const Rigid3d motion = poses[keyframes.back()].world_from_camera.inverse() * poses[i].world_from_camera;
    if (motion.translation().norm() > kMinBaseline || RotationAngleDeg(motion) > kMinRotationDeg) {
      keyframes.push_back(i);
    }
  }
  return keyframes;
}

}  // namespace

std::vector<size_t> SelectDenseFrames(size_t posed, const std::vector<size_t>& keyframes, int stride, int max_frames,
                                      int* stride_used) {
  const bool over_frames = stride > 0;
  const size_t count = over_frames ? posed : keyframes.size();
  size_t step = over_frames ? static_cast<size_t>(stride) : 1;
  const size_t cap = static_cast<size_t>(std::max(1, max_frames));
  step = std::max(step, (count + cap - 1) / cap);  // ceil(count / cap) keeps at most cap
  std::vector<size_t> frames;
  for (size_t i = 0; i < count; i += step) frames.push_back(over_frames ? i : keyframes[i]);
  *stride_used = over_frames || step > 1 ? static_cast<int>(step) : 0;
  return frames;
}

absl::StatusOr<PipelineResult> RunPipeline(FrameSource& source, const PipelineOptions& options,
                                           const std::string& output_dir, const ProgressCallback& progress) {
  PipelineHooks hooks;
  hooks.progress = progress;
  return RunPipeline(source, options, output_dir, hooks);
}

absl::StatusOr<PipelineResult> RunPipeline(FrameSource& input, const PipelineOptions& options,
                                           const std::string& output_dir, const PipelineHooks& hooks) {
  Stopwatch wall;
  std::string why;
  if (!options.Check(&why)) return absl::InvalidArgumentError(why);
  // Every stage below reads its frames from `source`, which has no depth outside [depth_min,
  // depth_max] (depth_cut_source.h); the withheld depth is read again by the evaluation only.
  DepthCutSource source(input, options.depth_min, options.depth_max);
  std::error_code error;
  fs::create_directories(output_dir, error);
  if (error) return absl::PermissionDeniedError(absl::StrCat("cannot create ", output_dir, ": ", error.message()));

  nlohmann::json edge_check_report = {{"run", false}, {"why", "off, or a live source"}};
  bool color_camera_estimated = false;
  if (options.color_camera_check && !source.live()) {
    ColorCameraCheckOptions check_options;
    check_options.adopt_ratio = options.color_camera_adopt_ratio;
    check_options.depth_min = std::max(check_options.depth_min, options.depth_min);
    check_options.depth_max = std::min(check_options.depth_max, options.depth_max);
    ASSIGN_OR_RETURN(const ColorCameraCheck check, CheckColorCamera(source, source.calibration(), check_options));
    edge_check_report = check.report;
    if (check.adopted) {
      spdlog::info("calibration: {}", check.calibration.source_detail);
      source.OverrideCalibration(check.calibration);
      color_camera_estimated = true;
    }
  }
  // The joint solve's trajectory follows the colour focal length (at the same feature fit, chess's
  // first 300 frames refine to 2.2 cm ATE with 585 px and to 4.5 cm with 526 px), which the depth
  // edges estimate only to a few per cent: with an estimated colour camera the depth odometry is
  // kept (docs/calibration.md, "A colour camera estimated from the scan").
  const bool optimize = options.optimize && !color_camera_estimated;
  const RgbdCalibration& calibration = source.calibration();
  if (calibration.source == "fallback" || calibration.source.empty()) {
    spdlog::warn(
        "calibration: {} (report.json \"calibration\")",
        calibration.source.empty() ? "the frame source did not say where it came from" : calibration.source_detail);
  }
  StageTimes stages;
  Progress progress(hooks.progress);
  // Shares of the overall progress, after the stages' times on fr1/rpy and chess (docs/benchmarks.md):
  // with the RGB side, the features' tail and the joint solve take most of a job after the frames.
  const double depth_share = options.no_rgb ? 0.80 : 0.25;
  RETURN_IF_ERROR(progress.Report("odometry", 0.0, 0.0, depth_share));

  // Odometry and fusion, frame by frame: frame-to-model tracking needs the
  // model of the frames so far.
  DepthOdometryOptions odometry_options;
  odometry_options.depth.depth_min = options.depth_min;
  odometry_options.depth.depth_max = options.depth_max;
  odometry_options.icp.threads = options.threads;
  odometry_options.icp.iterations_per_level = options.icp_iterations;
  odometry_options.icp.depth_noise_weights = options.icp_depth_noise_weights;
  odometry_options.feature_seed = options.odometry_feature_seed;
  odometry_options.icp.depth_noise_floor = options.voxel_size / std::sqrt(12.0);
  // The ICP's pixel strides and the model's ray-cast level are chosen for a 640-pixel-wide depth
  // image (a Kinect's); a phone's 256x192 or 160x120 depth image at those strides gives the ICP
  // too few samples for its min_inliers gate, and every frame fell back (a phone capture written
  // from fr1/rpy at 160x120: 199 of 200). A narrower image samples every pixel in proportion, so
  // the ICP sees about as many points as a Kinect's frame does.
  const int depth_halvings = DepthHalvingsBelow640(calibration.depth.width);
  for (int& stride : odometry_options.icp.stride_per_level) stride = std::max(1, stride >> depth_halvings);
  const int model_raycast_level = std::max(0, options.model_raycast_level - depth_halvings);
  const bool frame_to_model = options.odometry_target == "model";
  // Frame-to-model: a frame is only ever the ICP's source, sampled at the finest level's stride, so
  // its finest maps are computed at those pixels only (a third of the preprocessing's CPU).
  if (frame_to_model) odometry_options.depth.finest_level_stride = odometry_options.icp.stride_per_level[0];
  odometry_options.target_mode =
      options.odometry_target == "keyframe" ? OdometryTargetMode::kKeyframe : OdometryTargetMode::kPreviousFrame;
  DepthOdometry odometry(calibration, odometry_options);
  RETURN_IF_ERROR(odometry.status());
  const PinholeCamera fusion_camera = odometry.undistorted_camera();
  // The model is ray-cast on a grid 2^-model_raycast_level of the image: the
  // ray cast is the costliest step per frame (docs/fusion.md), and projective
  // association works on any grid.
  const PinholeCamera model_camera =
      model_raycast_level > 0 ? fusion_camera.Scaled(model_raycast_level) : fusion_camera;

  TsdfOptions tsdf_options;
  tsdf_options.voxel_size = options.voxel_size;
  tsdf_options.truncation = options.truncation;
  tsdf_options.depth_min = options.depth_min;
  tsdf_options.depth_max = options.depth_max;
  tsdf_options.threads = options.threads;
  if (!tsdf_options.Check(&why)) return absl::InvalidArgumentError(why);
  TsdfVolume volume(tsdf_options);

  // Colour is undistorted onto the same pinhole grid as the depth (the depth of
  // a registered sensor shares the colour camera's pixels).
  cv::Mat undistort_x, undistort_y;
  const bool colour_registered = calibration.depth_registered_to_color;
  // A two-camera rig's colour reaches the depth model through the depth camera's pixels
  // (depth_registration.h), so that its mesh is coloured like a registered sensor's.
  std::optional<DepthToColorMapper> colour_mapper;
  if (!colour_registered && calibration.color.width > 0) colour_mapper.emplace(calibration);
  if (calibration.depth.HasDistortion()) {
    const PinholeCamera& c = calibration.depth;
    const cv::Matx33d k(c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
    cv::initUndistortRectifyMap(k, std::vector<double>(c.distortion.begin(), c.distortion.end()), cv::noArray(), k,
                                cv::Size(c.width, c.height), CV_32FC1, undistort_x, undistort_y);
  }

  std::vector<StampedPose> trajectory;
  // Per frame, the ICP alignment's Hessian and target_from_source (zero / identity for the first
  // frame and fall-backs), for the joint refinement's ICP priors (IcpPriorInformation).
  std::vector<Eigen::Matrix<double, 6, 6>> icp_hessians;
  std::vector<Rigid3d> icp_target_from_source;
  trajectory.reserve(source.size());
  int fallbacks = 0;
  // Frames whose alignment from the motion prior failed and whose features seeded another
  // (DepthOdometryOptions::feature_seed), and those of them that still fell back.
  std::vector<int> seeded_frames, seeded_fell_back;
  double inlier_fraction_sum = 0.0;
  cv::Mat model_grey, model_intensity;
  RaycastResult prediction;  // the last model prediction (frame-to-model)
  Rigid3d world_from_prediction = Rigid3d::Identity();
  MeshingOptions meshing_options;
  meshing_options.threads = options.threads;
  const Rigid3d depth_from_color = calibration.color_from_depth.inverse();
  // The colour camera's twist at every frame (per second, its own axes) along the current
  // trajectory, for the rolling-shutter corrections of the SfM and the dense stage.
  auto color_twists = [&]() {
    std::vector<StampedPose> color(trajectory.size());
    for (size_t k = 0; k < trajectory.size(); ++k) {
      color[k] = {trajectory[k].timestamp, trajectory[k].world_from_camera * depth_from_color};
    }
    return TwistsOf(color);
  };
  // The RGB side (§3.3) and the sliding-window refinement (§3.4.2, local) run behind the tracker on
  // their own threads, reading each tracked frame a second time (streaming_rgb.h).
  std::unique_ptr<StreamingRgbSide> rgb_side;
  if (!options.no_rgb) {
    StreamingRgbOptions rgb_options;
    RgbFrontEndOptions& front_end_options = rgb_options.front_end;
    // eq. 8 alone starves a rotation-dominant scan of key frames
    // (docs/rgb_side.md): keep consecutive key frames sharing at least 5 % of
    // their features.
    front_end_options.key_frames.min_correspondence_ratio = 0.05;
    front_end_options.rejection.random_seed = options.random_seed;
    front_end_options.sift.max_features = options.rgb_max_features;
    front_end_options.sift.first_octave = options.rgb_sift_first_octave;
    front_end_options.sift.contrast_threshold = options.rgb_sift_contrast_threshold;
    front_end_options.match.checks = options.rgb_match_checks;
    front_end_options.frame_selection.min_rotation_deg = options.rgb_frame_min_rotation_deg;
    front_end_options.frame_selection.min_translation_m = options.rgb_frame_min_translation_m;
    front_end_options.frame_selection.max_interval_s = options.rgb_frame_max_interval_s;
    front_end_options.guided_matching = options.rgb_guided_matching;
    front_end_options.keep_key_frame_features = optimize && options.loop_closure;
    rgb_options.refine_windows = optimize && options.sliding_window;
    rgb_options.icp_information_priors = options.icp_information_priors;
    rgb_options.window_key_frames = options.sliding_window_key_frames;
    rgb_options.window_every_key_frames = options.sliding_window_every;
    rgb_side = std::make_unique<StreamingRgbSide>(source, calibration, rgb_options);
  }
  {
    ASSIGN_OR_RETURN(DepthPreprocessor preprocessor, odometry.MakePreprocessor());
    stages.Add("setup", wall.Seconds());  // options, volume, undistortion maps
    Recycler<DepthPyramid> pyramids;
    Recycler<cv::Mat> depth_buffers;
    PreviewPublisher previews(hooks.preview, static_cast<float>(options.preview_cell_size));
    const bool with_previews = hooks.preview && options.preview_interval_s > 0.0;
    Stopwatch since_preview;
    // A live session's tracker must keep up with the sensor, and nice does not reach OpenCV's own
    // worker threads, on which SIFT (the RGB side's extraction thread) runs its parallel loops: so
    // during a live frame loop with the RGB side, OpenCV runs serially on the calling threads.
    const SerialOpenCv serial_opencv(source.live() && rgb_side != nullptr);
    // Declared after the pools and the publisher they use, so they stop first.
    FramePrefetcher prefetcher(source, std::move(preprocessor), 4, pyramids, depth_buffers,
                               /*keep_raw_depth=*/colour_mapper.has_value());
    FusionThread fusion(volume, fusion_camera, undistort_x, undistort_y, depth_buffers);
    for (size_t i = 0;; ++i) {
      ASSIGN_OR_RETURN(std::optional<PreparedFrame> prepared, prefetcher.Next());
      if (!prepared) break;  // the sequence is complete
      stages.Add("decode", prepared->load_seconds);
      stages.Add("preprocess", prepared->preprocess_seconds);
      const RgbdFrame& frame = prepared->frame;

      Stopwatch watch;
      if (frame_to_model && i > 0) {
        // The model as the last camera sees it; its colour gives the
        // photometric term a target (docs/odometry.md: 2.6 cm ATE with it, 4.0
        // cm without, on fr1/rpy). Between ray casts the last prediction stays
        // the target, seen from where it was cast.
        if ((i - 1) % static_cast<size_t>(options.model_raycast_every) == 0) {
          fusion.Drain();
          watch.Restart();  // waiting for the fusion is the fusion's time, not
                            // the odometry's
          prediction = volume.Raycast(model_camera, odometry.world_from_camera(), colour_registered);
          world_from_prediction = odometry.world_from_camera();
          model_intensity.release();
          if (!prediction.color_map.empty()) {
            cv::cvtColor(prediction.color_map, model_grey, cv::COLOR_BGR2GRAY);
            model_grey.convertTo(model_intensity, CV_32F, 1.0 / 255.0);
          }
        }
        RETURN_IF_ERROR(odometry.SetModelTarget(prediction.vertex_map, prediction.normal_map, model_camera,
                                                world_from_prediction, model_intensity));
      }
      ASSIGN_OR_RETURN(const OdometryResult tracked,
                       odometry.TrackPreprocessed(frame.index, frame.depth_timestamp, &prepared->pyramid));
      pyramids.Give(std::move(prepared->pyramid));  // the odometry's spent buffer
      fallbacks += tracked.fell_back ? 1 : 0;
      if (tracked.fell_back || tracked.seed_inliers > 0) spdlog::debug("odometry: {}", tracked.BriefReport());
      if (tracked.feature_seeded) {
        seeded_frames.push_back(frame.index);
        if (tracked.fell_back) seeded_fell_back.push_back(frame.index);
      }
      inlier_fraction_sum += tracked.inlier_fraction;
      trajectory.push_back({frame.color_timestamp, tracked.world_from_camera});
      const bool aligned = tracked.target != OdometryTargetKind::kNone && !tracked.fell_back;
      icp_hessians.push_back(aligned ? tracked.icp.hessian : Eigen::Matrix<double, 6, 6>::Zero());
      icp_target_from_source.push_back(aligned ? tracked.icp.target_from_source : Rigid3d::Identity());
      if (rgb_side) {
        rgb_side->Push(trajectory.back(), frame.depth_timestamp, icp_hessians.back(), icp_target_from_source.back());
        if (source.live()) rgb_side->SetTrackerBacklog(source.size() - std::min(source.size(), trajectory.size()));
      }

      FusionThread::Item item;
      item.depth_m = std::move(prepared->undistorted_depth);
      if (colour_registered) {
        item.colour = std::move(prepared->frame.color);
      } else if (colour_mapper) {
        colour_mapper->ColorOnDepthGrid(prepared->frame.depth, prepared->frame.color, options.depth_min,
                                        options.depth_max, &item.colour);
      }
      item.world_from_camera = tracked.world_from_camera;
      stages.Add("odometry", watch.Seconds());
      // With feature seeding a frame whose alignment was rejected is not fused: its pose is a seed
      // or the prior's guess, and a wrong one puts a ghost into the model that the next frames
      // track against. Without seeding the model must still follow the camera, so it is fused.
      // Measured on fr1/rpy at --every 4, depth side: 6.3 cm ATE seeded and not fused, 9.0 seeded
      // and fused, 7.4 unseeded and fused, 26.7 unseeded and not fused (docs/odometry.md).
      if (!tracked.fell_back || !tracked.feature_seed_available) fusion.Push(std::move(item));
      if (hooks.frame_tracked) hooks.frame_tracked(trajectory.size(), trajectory.back().timestamp);
      if (with_previews && since_preview.Seconds() >= options.preview_interval_s && !previews.Busy()) {
        // The mesh is extracted here (the volume must hold still); clustering, Draco and the
        // callback run on the publisher's thread while tracking goes on.
        watch.Restart();
        fusion.Drain();
        MeshingOptions preview_meshing = meshing_options;
        preview_meshing.compute_normals = false;
        previews.Offer(ExtractMesh(volume, preview_meshing), rgb_side ? rgb_side->Corrected(trajectory) : trajectory);
        stages.Add("preview", watch.Seconds());
        since_preview.Restart();
      }
      const size_t known = std::max(source.size(), i + 1);
      RETURN_IF_ERROR(progress.Report("odometry", static_cast<double>(i + 1) / known, 0.0, depth_share));
    }
    // Seconds the fusion thread spent integrating (overlapping the odometry).
    stages.Add("fusion", fusion.Drain());
  }
  const size_t frame_count = trajectory.size();
  if (frame_count == 0) return absl::InvalidArgumentError("the scan has no frames");

  // The RGB side (§3.3): SIFT, matching, F/H RANSAC, tracks, Algorithm 1 with
  // the depth and the odometry poses, key frames by eq. 8; it ran behind the tracker and is
  // finished here.
  std::vector<size_t> keyframes;
  nlohmann::json rejection = {{"matches_in", 0}, {"rejected_ransac", 0}, {"rejected_depth_aided", 0}};
  nlohmann::json rgb_report;
  nlohmann::json registration = {
      {"scale", 1.0},     {"rotation_deg", {0.0, 0.0, 0.0}},      {"translation_m", {0.0, 0.0, 0.0}},
      {"checkpoints", 0}, {"checkpoint_rmse_m", {0.0, 0.0, 0.0}}, {"success", false}};
  std::vector<StampedPose> color_trajectory;                         // trajectory_rgb.txt
  std::map<size_t, Rigid3d> registered_color_poses;                  // frame -> eq. 19 pose, when registered
  double checkpoint_rmse = std::numeric_limits<double>::infinity();  // 3D, metres
  // The colour camera at each frame's COLOUR timestamp (the front end's re-timed poses, in the
  // refined world when the optimization was applied); `trajectory` holds the depth camera at the
  // depth instants, which on TUM are 7 ms (median; up to 14 ms) away: 0.4 deg at fr1/rpy's rate.
  std::vector<Rigid3d> color_at_color_time;
  nlohmann::json optimization_report = {
      {"applied", false},
      {"message", color_camera_estimated
                      ? "not run: the colour camera is estimated from this scan (calibration.edge_check), "
                        "and the refined trajectory would follow its focal length"
                      : "not run (--no-rgb or optimize off)"}};
  std::vector<StampedPose> odometry_trajectory, window_trajectory;  // trajectory_odometry.txt, trajectory_window.txt
  if (!options.no_rgb) {
    RETURN_IF_ERROR(progress.Report("features", 0.0, depth_share, 0.50));
    Stopwatch features_watch;
    std::vector<Rigid3d> world_from_color;
    for (const StampedPose& pose : trajectory) world_from_color.push_back(pose.world_from_camera * depth_from_color);
    absl::StatusOr<StreamingRgbResult> streamed = rgb_side->Finish([&](int done, int total) {
      return progress.Report("features", static_cast<double>(done) / std::max(total, 1), depth_share, 0.50);
    });
    rgb_side.reset();
    RETURN_IF_ERROR(streamed.status());
    RgbFrontEndResult* front_end = &streamed->front_end;
    for (int k : front_end->key_frames) keyframes.push_back(static_cast<size_t>(k));
    rejection = {{"matches_in", front_end->rejection.matches_in},
                 {"rejected_ransac", front_end->rejection.rejected_ransac},
                 {"rejected_depth_aided", front_end->rejection.rejected_depth_aided}};
    rgb_report["tracks"] = front_end->tracks.size();
    rgb_report["described_frames"] = front_end->described_frames;
    rgb_report["front_end"] = front_end->BriefReport();
    // Seconds of work on each background thread (wall time, overlapping the tracking); the features
    // stage's own time is what was left of it after the frame loop.
    rgb_report["streaming_seconds"] = {{"extraction", streamed->extraction_seconds},
                                       {"front_end", streamed->front_end_seconds},
                                       {"sliding_window", streamed->window_seconds}};
    stages.Add("features", features_watch.Seconds());
    nlohmann::json window_report = {{"enabled", optimize && options.sliding_window},
                                    {"windows", streamed->windows.size()}};
    {
      int applied = 0, iterations = 0;
      std::vector<double> free_frames;
      for (const WindowSolve& w : streamed->windows) {
        applied += w.applied ? 1 : 0;
        iterations += w.iterations;
        free_frames.push_back(w.free_frames);
      }
      std::sort(free_frames.begin(), free_frames.end());
      window_report["applied"] = applied;
      window_report["iterations"] = iterations;
      window_report["median_free_frames"] = free_frames.empty() ? 0.0 : free_frames[free_frames.size() / 2];
      window_report["seconds"] = streamed->window_seconds;
      window_report["key_frames_per_window"] = options.sliding_window_key_frames;
      window_report["every_key_frames"] = options.sliding_window_every;
    }
    const bool warm_start =
        options.sliding_window && !streamed->windows.empty() && streamed->world_from_depth.size() == trajectory.size();
    odometry_trajectory = trajectory;
    if (warm_start) {
      window_trajectory = trajectory;
      for (size_t i = 0; i < trajectory.size(); ++i)
        window_trajectory[i].world_from_camera = streamed->world_from_depth[i];
    }

    // Joint optimization of the depth poses (§3.4.2, eq. 11-13; worker/optimization,
    // docs/optimization.md): the tracks' colour reprojections with the rolling shutter, their depth
    // ranges and the ICP priors, over every frame. The refined poses replace the odometry's in
    // trajectory.txt and the model is fused again with them; the SfM below gets the front end's
    // tracks and colour poses moved into that refined world (FrontEndInRefinedWorld).
    std::optional<RgbFrontEndResult> refined_front_end;  // the tracks in the refined world, when refined
    if (optimize) {
      RETURN_IF_ERROR(progress.Report("optimization", 0.0, 0.50, 0.80));
      Stopwatch optimization_watch;
      RefinementOptions refinement_options;
      refinement_options.max_iterations = options.refine_max_iterations;
      // Sub-progress: the solve's iterations over the most it may take (it usually stops sooner).
      const double max_iterations = refinement_options.max_iterations * (refinement_options.outlier_rounds + 1.0);
      refinement_options.on_iteration = [&progress, max_iterations](int iterations) {
        return progress.Report("optimization", iterations / max_iterations, 0.50, 0.80).ok();
      };
      if (options.icp_information_priors) {
        refinement_options.odometry_information =
            IcpPriorInformation(trajectory, icp_hessians, icp_target_from_source, refinement_options);
      }
      // Local then global: the final solve starts from the sliding windows' poses (the odometry stays
      // its measurement).
      if (warm_start) refinement_options.initial_world_from_depth = streamed->world_from_depth;
      std::vector<LoopEdge> loops;
      LoopClosureStats loop_stats;
      if (options.loop_closure) {
        // The colour camera at each frame's depth instant: the frame of the key frames' depth points.
        std::vector<Rigid3d> color_at_depth_time;
        for (const StampedPose& pose : trajectory)
          color_at_depth_time.push_back(pose.world_from_camera * depth_from_color);
        LoopClosureOptions loop_options;
        loop_options.random_seed = options.random_seed;
        absl::StatusOr<std::vector<LoopEdge>> detected =
            DetectLoopClosures(front_end->key_frame_features, color_at_depth_time, loop_options, &loop_stats);
        RETURN_IF_ERROR(detected.status());
        loops = std::move(*detected);
        front_end->key_frame_features.clear();  // the descriptors are not needed any more
      }
      absl::StatusOr<TrajectoryRefinement> refined =
          RefineDepthTrajectory(*front_end, trajectory, calibration, refinement_options, loops);
      if (refined.status().code() == absl::StatusCode::kCancelled) return refined.status();
      // Kept only when it fits the features better than the odometry did (a failed solve must not
      // replace a working trajectory). Warm-started, "before" is at the windows' poses, each window
      // kept only when it improved the fit, so an equal fit is kept too.
      const double before = refined.ok() ? refined->summary.median_reprojection_px_before : 0.0;
      const double after = refined.ok() ? refined->summary.median_reprojection_px_after : 0.0;
      bool better = refined.ok() && refined->world_from_depth.size() == trajectory.size() &&
                    (after < before || (warm_start && after <= before));
      if (refined.ok()) {
        optimization_report = refined->summary.ToJson();
      } else {
        optimization_report = {{"message", std::string(refined.status().message())}};
      }
      // The features' fit is what the solve minimised, so it cannot tell a solve that followed a
      // wrong colour model from a good one: the depth images, which the solve does not read
      // densely, must agree too (depth_consistency.h; issue 25, "never worse than depth alone").
      std::vector<StampedPose> smoothed;
      std::optional<DepthPreprocessor> preprocessor;  // the gate's, then the second fusion's
      if (better) {
        smoothed = SmoothedCorrections(trajectory, refined->world_from_depth, 1.0);
        ASSIGN_OR_RETURN(preprocessor, odometry.MakePreprocessor());
        ASSIGN_OR_RETURN(const DepthGateResult gate,
                         CheckRefinementAgainstDepth(source, calibration, *preprocessor, tsdf_options, trajectory,
                                                     smoothed, options.refine_gate_max_ratio));
        optimization_report["depth_gate"] = gate.report;
        if (!gate.keep) {
          better = false;
          optimization_report["message"] = gate.why;
        }
      }
      optimization_report["applied"] = better;
      optimization_report["sliding_window"] = window_report;
      optimization_report["warm_start"] = warm_start;
      optimization_report["loop_detection"] = {{"enabled", options.loop_closure},
                                               {"key_frame_pairs", loop_stats.pairs_considered},
                                               {"pose_candidates", loop_stats.pose_candidates},
                                               {"appearance_candidates", loop_stats.appearance_candidates},
                                               {"verified", loop_stats.verified},
                                               {"rejected_ransac", loop_stats.rejected_ransac},
                                               {"rejected_disagreement", loop_stats.rejected_disagreement}};
      if (better) {
        const std::vector<StampedPose> odometry_poses = trajectory;
        trajectory = std::move(smoothed);
        refined_front_end = FrontEndInRefinedWorld(*front_end, odometry_poses, trajectory);
        for (size_t k = 0; k < trajectory.size(); ++k) {
          world_from_color[k] = trajectory[k].world_from_camera * depth_from_color;
        }
      }
      stages.Add("optimization", optimization_watch.Seconds());
      if (better) {
        Stopwatch refuse_watch;
        RETURN_IF_ERROR(FuseAgain(source, trajectory, calibration, *preprocessor, tsdf_options, fusion_camera,
                                  undistort_x, undistort_y, colour_mapper ? &*colour_mapper : nullptr, &volume));
        stages.Add("fusion", refuse_watch.Seconds());
      }
    }

    // SfM of the key frames (§3.3.2), then Algorithms 2-3 register it into the
    // depth model and eq. 19 gives the colour cameras' absolute poses (§3.4.3).
    RETURN_IF_ERROR(progress.Report("registration", 0.0, 0.80, 0.82));
    Stopwatch sfm_watch;
    const RgbFrontEndResult& sfm_tracks = refined_front_end ? *refined_front_end : *front_end;
    if (sfm_tracks.poses_retimed && sfm_tracks.world_from_camera.size() == trajectory.size()) {
      color_at_color_time = sfm_tracks.world_from_camera;
    }
    // The SfM is a global-shutter model: its observations are first unrolled to each frame's
    // timestamp with the readout the joint optimization estimated (worker/features/rolling_shutter.h).
    const double sfm_readout_s = options.sfm_rolling_shutter && optimization_report.value("applied", false)
                                     ? optimization_report.value("readout_s", 0.0)
                                     : 0.0;
    std::optional<RgbFrontEndResult> unrolled;
    if (sfm_readout_s > 0.0) {
      unrolled = sfm_tracks;
      UnrollTracks(unrolled->camera, sfm_readout_s, color_twists(), unrolled->world_from_camera, &unrolled->tracks);
    }
    SfmRegistrationOptions sfm_options;
    sfm_options.parallel_paths = options.threads != 1;  // threads = 1: the job stays on one core
    ASSIGN_OR_RETURN(const SfmRegistrationResult sfm,
                     RunSfmAndRegister(unrolled ? *unrolled : sfm_tracks, world_from_color, sfm_options));
    stages.Add("registration", sfm_watch.Seconds());
    rgb_report["sfm"] = sfm.BriefReport();
    rgb_report["sfm_path"] = ToString(sfm.sfm_path);
    if (sfm.success) {
      const Sim3d& similarity = sfm.registration.depthworld_from_sfm;
      registration = {
          {"scale", similarity.scale},
          {"rotation_deg", RollPitchYawDeg(similarity.rotation)},
          {"translation_m", {similarity.translation.x(), similarity.translation.y(), similarity.translation.z()}},
          {"checkpoints", sfm.check_points.num_points},
          {"checkpoint_rmse_m", {sfm.check_points.rmse.x(), sfm.check_points.rmse.y(), sfm.check_points.rmse.z()}},
          {"success", true},
          {"registered_keyframes", sfm.key_frames.size()},
          // The check points whose SfM position is predicted as precise as the depth at 3 m
          // (worker/sfm, docs/rgb_side.md), reported beside all of them, not instead.
          {"precise_checkpoints", sfm.precise_check_points.num_points},
          {"precise_checkpoint_rmse_m",
           {sfm.precise_check_points.rmse.x(), sfm.precise_check_points.rmse.y(), sfm.precise_check_points.rmse.z()}},
          {"precise_checkpoint_sigma_m", sfm.precise_check_sigma_m},
          // Every eligible pair checked once, against the registration of the other folds (5-fold
          // cross-validation, worker/sfm/sfm_registration.h): the paper's single held-out share
          // above swings by ~2 cm between splits on fr1/rpy.
          {"cross_validated_checkpoints", sfm.cross_validated_check_points.num_points},
          {"cross_validated_checkpoint_rmse_m",
           {sfm.cross_validated_check_points.rmse.x(), sfm.cross_validated_check_points.rmse.y(),
            sfm.cross_validated_check_points.rmse.z()}},
          {"cross_validated_checkpoint_mean_m",
           {sfm.cross_validated_check_points.mean.x(), sfm.cross_validated_check_points.mean.y(),
            sfm.cross_validated_check_points.mean.z()}},
          // For the seeded SfM the model's true scale is known (the normaliser
          // of its seed poses): a check on Algorithm 2's estimate.
          {"seed_scale", sfm.seed_mean_distance_m},
          // The rolling-shutter readout the SfM's observations were unrolled with (0: not unrolled).
          {"rolling_shutter_readout_s", sfm_readout_s}};
      for (size_t k = 0; k < sfm.key_frames.size(); ++k) {
        color_trajectory.push_back({trajectory[sfm.key_frames[k]].timestamp, sfm.depthworld_from_camera[k]});
        registered_color_poses[static_cast<size_t>(sfm.key_frames[k])] = sfm.depthworld_from_camera[k];
      }
      if (sfm.check_points.num_points > 0) checkpoint_rmse = sfm.check_points.rmse.norm();
      std::sort(color_trajectory.begin(), color_trajectory.end(),
                [](const StampedPose& a, const StampedPose& b) { return a.timestamp < b.timestamp; });
    } else {
      registration["message"] = sfm.message;
    }
  } else {
    keyframes = SelectKeyframes(trajectory);
  }

  // Meshing of the depth model: marching cubes, small pieces removed, decimation.
  RETURN_IF_ERROR(progress.Report("meshing", 0.0, 0.82, 0.86));
  Stopwatch watch;
  size_t raw_vertices = 0;
  ComponentReport components;
  DecimationReport decimation;
  auto mesh_volume = [&]() {
    TriangleMesh extracted = ExtractMesh(volume, meshing_options);
    raw_vertices = extracted.num_vertices();
    components = RemoveSmallComponents(&extracted, ComponentOptions{});
    if (options.decimation_error > 0) {
      DecimationOptions decimation_options;
      decimation_options.max_error = options.decimation_error;
      decimation_options.threads = options.threads;
      decimation = Decimate(&extracted, decimation_options);
    }
    return extracted;
  };
  const TriangleMesh depth_mesh = mesh_volume();
  stages.Add("meshing", watch.Seconds());

  // Camera centres for the model's range, one per 1 cm cell: the range is a distance to the
  // nearest centre, and a camera turning in place would otherwise repeat one centre per frame.
  std::vector<Eigen::Vector3d> camera_centres;
  {
    std::set<std::array<int64_t, 3>> cells;
    for (const StampedPose& pose : trajectory) {
      const Eigen::Vector3d c = pose.world_from_camera.translation();
      const std::array<int64_t, 3> cell = {std::llround(c.x() / 0.01), std::llround(c.y() / 0.01),
                                           std::llround(c.z() / 0.01)};
      if (cells.insert(cell).second) camera_centres.push_back(c);
    }
  }

  // The enhanced model (§3.4.4): dense matching of the key frames' colour images, fused where the
  // depth sensor measured nothing (holes, beyond depth_max): near geometry into the TSDF, far
  // geometry into a coarse TSDF of its own (worker/dense, docs/dense.md).
  TriangleMesh enhanced_mesh;
  nlohmann::json dense_report = {{"run", false}};
  int dense_stride = 0;
  const std::vector<size_t> dense_frames = SelectDenseFrames(trajectory.size(), keyframes, options.dense_frame_stride,
                                                             options.dense_max_frames, &dense_stride);
  if (!options.no_rgb && options.dense && dense_frames.size() >= 3) {
    RETURN_IF_ERROR(progress.Report("dense", 0.0, 0.86, 0.95));
    watch.Restart();
    // The registered colour poses (eq. 19) when the registration is good enough to match with and
    // the dense frames are the key frames it posed; otherwise the depth odometry's poses (report.json
    // says which).
    const bool use_registered = options.dense_frame_stride == 0 && !registered_color_poses.empty() &&
                                checkpoint_rmse <= options.dense_max_checkpoint_rmse;
    std::vector<KeyFrameView> views;
    const std::vector<Eigen::Vector3d> angular_velocity = color_twists().angular_velocity;
    for (const size_t k : dense_frames) {
      // The colour camera where the depth image was taken, and where the colour image was.
      const Rigid3d color_at_depth_time = trajectory[k].world_from_camera * depth_from_color;
      const Rigid3d color_at_capture = k < color_at_color_time.size() ? color_at_color_time[k] : color_at_depth_time;
      Rigid3d world_from_color = color_at_capture;
      if (use_registered) {
        const auto registered = registered_color_poses.find(k);
        if (registered == registered_color_poses.end()) continue;  // not in the RGB model
        world_from_color = registered->second;
      }
      ASSIGN_OR_RETURN(RgbdFrame frame, source.LoadFrame(k));
      views.push_back({trajectory[k].timestamp, std::move(frame.color), std::move(frame.depth), world_from_color});
      // The sensor's motion from the depth capture to the colour capture (identity without re-timed
      // poses; from the trajectory, whichever pose the view uses), so that the depth image is read
      // where it was taken.
      views.back().color_from_depth_motion = Orthonormalized(color_at_capture.inverse() * color_at_depth_time);
      // The colour camera's angular velocity in its own frame, for the dense stage's
      // rolling-shutter correction.
      views.back().angular_velocity = angular_velocity[k];
    }
    DenseOptions dense_options;
    dense_options.sensor_depth_max = options.depth_max;
    dense_options.min_consistent_views = options.dense_min_views;
    dense_options.neighbours = std::max(dense_options.neighbours, options.dense_min_views - 1);
    dense_options.max_relative_sigma = options.dense_max_relative_sigma;
    dense_options.match_only_unexplained = options.dense_match_only_unexplained;
    dense_options.pose_refinement.refine_translation = options.dense_refine_translation;
    // The colour camera's rolling-shutter readout as the joint optimization estimated it
    // (self-calibrated, docs/optimization.md); a global shutter without it.
    if (optimization_report.value("applied", false)) {
      dense_options.rolling_shutter_readout_s = optimization_report.value("readout_s", 0.0);
    }
    dense_options.threads =
        options.threads > 0 ? options.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    ASSIGN_OR_RETURN(const DenseResult dense, RunDenseEnhancement(views, calibration, dense_options, &volume));
    stages.Add("dense", watch.Seconds());
    watch.Restart();
    // The near fill changed the TSDF: mesh it again and add the far geometry.
    enhanced_mesh = MergeMeshes(mesh_volume(), dense.far_mesh);
    stages.Add("meshing", watch.Seconds());
    dense_report = {{"run", true},
                    {"poses", use_registered ? "registered" : "depth_odometry"},
                    {"key_frames", views.size()},
                    {"frame_stride", options.dense_frame_stride},
                    {"stride_used", dense_stride},
                    {"min_views", options.dense_min_views},
                    {"matched_key_frames", dense.stats.matched_key_frames},
                    {"skipped_key_frames", dense.stats.skipped_key_frames},
                    {"matched_share", dense.stats.matched_share},
                    {"near_pixels_fused", dense.stats.near_pixels_fused},
                    {"far_pixels_fused", dense.stats.far_pixels_fused},
                    {"far_vertices", dense.stats.far_vertices},
                    {"rgb_max_range_m", dense.stats.rgb_max_range_m},
                    {"summary", dense.stats.BriefReport()}};
  } else {
    enhanced_mesh = depth_mesh;
  }

  // Export.
  RETURN_IF_ERROR(progress.Report("export", 0.0, 0.95, 1.0));
  watch.Restart();
  const fs::path out(output_dir);
  DracoOptions draco_options;
  draco_options.position_bits = options.draco_position_bits;
  draco_options.compression_level = options.draco_compression_level;
  draco_options.normal_bits = options.draco_normal_bits;
  const bool same_mesh = !dense_report["run"].get<bool>();
  // Draco's encoder is single-threaded: the depth-only model is encoded on a second thread while
  // the enhanced one is encoded and the PLY written.
  std::future<absl::StatusOr<std::string>> depth_draco_future;
  if (!same_mesh) {
    depth_draco_future = std::async(std::launch::async,
                                    [&depth_mesh, &draco_options] { return EncodeDraco(depth_mesh, draco_options); });
  }
  std::future<absl::StatusOr<std::string>> draco_future = std::async(
      std::launch::async, [&enhanced_mesh, &draco_options] { return EncodeDraco(enhanced_mesh, draco_options); });
  // While Draco encodes: the models' ranges (report.json) and the PLY.
  const double range = MeshMaxRange(enhanced_mesh, camera_centres);
  const double range_depth_only = same_mesh ? range : MeshMaxRange(depth_mesh, camera_centres);
  const absl::Status ply_status = WritePly((out / "mesh.ply").string(), enhanced_mesh);
  ASSIGN_OR_RETURN(const std::string draco_bytes, draco_future.get());
  std::string depth_draco_bytes;
  if (same_mesh) {
    depth_draco_bytes = draco_bytes;
  } else {
    ASSIGN_OR_RETURN(depth_draco_bytes, depth_draco_future.get());
  }
  RETURN_IF_ERROR(ply_status);
  RETURN_IF_ERROR(internal::WriteFileAtomically((out / "mesh.drc").string(), draco_bytes));
  // The same Draco mesh in a glTF 2.0 binary (KHR_draco_mesh_compression), what the browser
  // viewer and most 3D tools open directly (worker/export/gltf_io.h).
  ASSIGN_OR_RETURN(const std::string glb_bytes, GlbFromDraco(draco_bytes));
  RETURN_IF_ERROR(internal::WriteFileAtomically((out / "mesh.glb").string(), glb_bytes));
  RETURN_IF_ERROR(internal::WriteFileAtomically((out / "mesh_depth_only.drc").string(), depth_draco_bytes));
  RETURN_IF_ERROR(WriteTumTrajectory((out / "trajectory.txt").string(), trajectory));
  // The stages' trajectories beside the final one, to compare them on the same run: the depth
  // odometry alone, and (when the sliding windows ran) their estimate when the last frame was
  // matched, i.e. what the live previews showed before the final solve.
  if (!options.no_rgb) {
    RETURN_IF_ERROR(WriteTumTrajectory((out / "trajectory_odometry.txt").string(), odometry_trajectory));
    if (!window_trajectory.empty()) {
      RETURN_IF_ERROR(WriteTumTrajectory((out / "trajectory_window.txt").string(), window_trajectory));
    }
  }

  // Without a registered RGB model (--no-rgb, or the registration failed),
  // trajectory_rgb.txt holds the key frames' colour-camera poses from the depth
  // odometry: world_from_depth * depth_from_color (eq. 19 with S = 1, R = I,
  // t = 0); report.json "registration.success" tells which.
  if (color_trajectory.empty()) {
    for (size_t k : keyframes) {
      color_trajectory.push_back({trajectory[k].timestamp, trajectory[k].world_from_camera * depth_from_color});
    }
  }
  RETURN_IF_ERROR(WriteTumTrajectory((out / "trajectory_rgb.txt").string(), color_trajectory));
  stages.Add("export", watch.Seconds());

  // The enhanced model against the depth this job withheld (issue 23): where the cut removed depth
  // beyond depth_max, the sensor's own far depth is a reference no stage has seen.
  nlohmann::json range_report = {{"depth_min", options.depth_min},
                                 {"depth_max", options.depth_max},
                                 {"pixels_cut_below", source.pixels_cut_below()},
                                 {"pixels_cut_beyond", source.pixels_cut_beyond()},
                                 {"frames_with_depth_beyond", source.frames_with_depth_beyond()}};
  if (options.range_eval && source.frames_with_depth_beyond() > 0) {
    RETURN_IF_ERROR(progress.Report("evaluation", 0.0, 0.99, 1.0));
    watch.Restart();
    RangeEvalOptions eval_options;
    eval_options.beyond_m = options.depth_max;
    eval_options.sensor_depth_max_m = std::max(10.0, options.depth_max + 1.0);
    eval_options.threads = options.threads;
    std::vector<double> stamps;
    for (const StampedPose& pose : trajectory) stamps.push_back(pose.timestamp);
    const std::vector<RangeEvalFrame> eval_frames =
        SelectRangeEvalFrames(stamps, trajectory, eval_options.max_frames, eval_options.max_association_dt);
    const absl::StatusOr<RangeEvalResult> evaluation = EvaluateRangeExtension(
        enhanced_mesh, depth_mesh, calibration, eval_frames, [&source](size_t i) { return source.LoadUncut(i); },
        eval_options);
    if (evaluation.ok()) {
      range_report["evaluation"] = evaluation->ToJson();
    } else {
      range_report["evaluation_error"] = std::string(evaluation.status().message());
    }
    stages.Add("evaluation", watch.Seconds());
  }

  nlohmann::json report;
  report["frames"] = frame_count;
  report["keyframes"] = keyframes.size();
  report["stages"] = stages.ToJson();
  report["wall_seconds"] = wall.Seconds();
  report["peak_rss_mb"] = PeakRssMb();
  report["rejection"] = rejection;
  report["registration"] = registration;
  report["optimization"] = optimization_report;
  rgb_report["status"] = options.no_rgb ? "not run (--no-rgb)"
                         : same_mesh    ? "SIFT, Algorithm 1, key frames, SfM and registration ran; the dense RGB "
                                          "model was not (too few key frames or dense off): mesh.drc is the depth model"
                                     : "SIFT, Algorithm 1, key frames, SfM, registration and the dense RGB model ran";
  rgb_report["dense"] = dense_report;
  report["rgb"] = rgb_report;
  report["mesh"] = {{"vertices", enhanced_mesh.positions.size()},
                    {"triangles", enhanced_mesh.triangles.size()},
                    {"vertices_depth_only", depth_mesh.positions.size()},
                    {"max_range_m", range},
                    {"max_range_depth_only_m", range_depth_only},
                    {"vertices_marching_cubes", raw_vertices},
                    {"removed_components", components.removed_components},
                    {"decimation_collapses", decimation.collapses},
                    {"draco_bytes", draco_bytes.size()},
                    {"draco_bytes_depth_only", depth_draco_bytes.size()}};
  report["odometry"] = {{"fallbacks", fallbacks},
                        {"mean_inlier_fraction", inlier_fraction_sum / frame_count},
                        {"target", options.odometry_target},
                        {"feature_seeded", seeded_frames.size()},
                        {"feature_seeded_frames", seeded_frames},
                        {"feature_seeded_fell_back_frames", seeded_fell_back}};
  report["range_eval"] = range_report;
  report["calibration"] = CalibrationReport(calibration);
  report["calibration"]["edge_check"] = edge_check_report;
  report["tsdf"] = {{"blocks", volume.num_blocks()}, {"memory_mb", volume.memory_bytes() / (1024.0 * 1024.0)}};
  report["options"] = options.ToJson();
  report["wall_seconds"] = wall.Seconds();
  report["peak_rss_mb"] = PeakRssMb();
  RETURN_IF_ERROR(internal::WriteFileAtomically((out / "report.json").string(), report.dump(2) + "\n"));
  RETURN_IF_ERROR(progress.Report("export", 1.0, 0.95, 1.0));
  return PipelineResult{report, output_dir};
}

}  // namespace rgbd
