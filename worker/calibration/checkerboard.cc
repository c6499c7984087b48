#include "worker/calibration/checkerboard.h"

#include <cstdio>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"

namespace rgbd::calibration {

bool BoardGeometry::Check(std::string* error) const {
  if (cols < 2 || rows < 2) {
    *error = absl::StrCat("board needs at least 2x2 inner corners, got ", cols, "x", rows);
    return false;
  }
  if (cols == rows) {
    // A square grid has a 90 degree ambiguity: corner order is not unique.
    *error = absl::StrCat("board ", cols, "x", rows, " is square; use a board with cols != rows");
    return false;
  }
  if (!(square_size > 0.0)) {
    *error = absl::StrCat("square size must be positive, got ", square_size);
    return false;
  }
  return true;
}

std::vector<Eigen::Vector3d> BoardGeometry::CornersInBoard() const {
  std::vector<Eigen::Vector3d> corners;
  corners.reserve(NumCorners());
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) corners.emplace_back(c * square_size, r * square_size, 0.0);
  }
  return corners;
}

absl::StatusOr<BoardGeometry> ParseBoardSize(const std::string& text, double square_size) {
  BoardGeometry board;
  board.square_size = square_size;
  char separator = 0;
  char trailing = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", &board.cols, &separator, &board.rows, &trailing) != 3 ||
      (separator != 'x' && separator != 'X')) {
    return absl::InvalidArgumentError(absl::StrCat("board size must be COLSxROWS (e.g. 9x6), got '", text, "'"));
  }
  std::string error;
  if (!board.Check(&error)) return absl::InvalidArgumentError(error);
  return board;
}

bool CornerDetectionOptions::Check(std::string* error) const {
  if (subpixel_half_window < 1 || subpixel_max_iterations < 1 || !(subpixel_epsilon > 0.0)) {
    *error = "corner detection: half window, iterations and epsilon must be positive";
    return false;
  }
  return true;
}

absl::StatusOr<std::vector<Eigen::Vector2d>> DetectCheckerboardCorners(const cv::Mat& image,
                                                                      const BoardGeometry& board,
                                                                      const CornerDetectionOptions& options) {
  std::string error;
  if (!board.Check(&error) || !options.Check(&error)) return absl::InvalidArgumentError(error);
  if (image.empty()) return absl::InvalidArgumentError("empty image");
  cv::Mat grey;
  if (image.type() == CV_8UC1) {
    grey = image;
  } else if (image.type() == CV_8UC3) {
    cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
  } else {
    return absl::InvalidArgumentError("corner detection needs an 8-bit grey or BGR image");
  }
  const cv::Size pattern(board.cols, board.rows);
  std::vector<cv::Point2f> corners;
  const int flags = cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE;
  if (!cv::findChessboardCorners(grey, pattern, corners, flags) ||
      static_cast<int>(corners.size()) != board.NumCorners()) {
    return absl::NotFoundError(absl::StrCat("no ", board.cols, "x", board.rows, " checkerboard found"));
  }
  const int half = options.subpixel_half_window;
  cv::cornerSubPix(grey, corners, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS,
                                    options.subpixel_max_iterations, options.subpixel_epsilon));
  std::vector<Eigen::Vector2d> pixels;
  pixels.reserve(corners.size());
  for (const cv::Point2f& p : corners) pixels.emplace_back(p.x, p.y);
  return pixels;
}

absl::StatusOr<ImageSetCorners> DetectCornersInImages(const std::vector<std::string>& paths,
                                                      const BoardGeometry& board,
                                                      const CornerDetectionOptions& options) {
  ImageSetCorners set;
  for (const std::string& path : paths) {
    cv::Mat image;
    try {
      image = cv::imread(path, cv::IMREAD_GRAYSCALE);
    } catch (const cv::Exception& e) {
      // OpenCV throws on some files (a header past its pixel limit): a bad image, not a crash.
      return absl::InvalidArgumentError(absl::StrCat("cannot read image ", path, ": ", e.err));
    }
    if (image.empty()) return absl::NotFoundError(absl::StrCat("cannot read image ", path));
    if (set.paths.empty()) {
      set.width = image.cols;
      set.height = image.rows;
    } else if (image.cols != set.width || image.rows != set.height) {
      return absl::InvalidArgumentError(absl::StrCat(path, " is ", image.cols, "x", image.rows, ", the first image is ",
                                                     set.width, "x", set.height));
    }
    set.paths.push_back(path);
    auto corners = DetectCheckerboardCorners(image, board, options);
    if (corners.ok()) {
      set.views.push_back(std::move(*corners));
    } else if (absl::IsNotFound(corners.status())) {
      set.views.emplace_back();
      set.skipped.push_back(path);
    } else {
      return corners.status();
    }
  }
  return set;
}

}  // namespace rgbd::calibration
