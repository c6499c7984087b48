// Checkerboard corners: the observations of the paper's calibration (Tang et al. 2016, §3.2).
//
// The board is a planar grid of `cols` x `rows` inner corners with squares of `square_size` metres
// (any unit works; the calibrated translations come out in that unit). Board frame: origin at the
// first inner corner, x along a row (cols direction), y along a column (rows direction), z = 0 on
// the board plane (the paper's "Z = 0" of eq. 4). Corner j = r * cols + c lies at
// (c * square_size, r * square_size, 0), the order cv::findChessboardCorners reports.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "absl/status/statusor.h"

namespace rgbd::calibration {

struct BoardGeometry {
  int cols = 9;              // inner corners per row
  int rows = 6;              // inner corners per column
  double square_size = 1.0;  // edge of one square (metres, or any unit)

  bool Check(std::string* error) const;
  int NumCorners() const { return cols * rows; }
  // The corners in the board frame (z = 0), in detection order.
  std::vector<Eigen::Vector3d> CornersInBoard() const;
};

// Parses "COLSxROWS" (e.g. "9x6") into cols and rows.
absl::StatusOr<BoardGeometry> ParseBoardSize(const std::string& text, double square_size);

struct CornerDetectionOptions {
  // cornerSubPix search half-window in pixels.
  int subpixel_half_window = 11;
  // cornerSubPix stops after this many iterations or when the corner moves less than `subpixel_epsilon` px.
  int subpixel_max_iterations = 30;
  double subpixel_epsilon = 1e-3;

  bool Check(std::string* error) const;
};

// Detects the board's inner corners in a grey (CV_8UC1) or colour (CV_8UC3) image with
// cv::findChessboardCorners, refined to sub-pixel accuracy with cv::cornerSubPix. Returns the pixel
// coordinates (u right, v down; pixel centres at integers, as OpenCV) in board order, or NotFound
// when the full board is not visible.
absl::StatusOr<std::vector<Eigen::Vector2d>> DetectCheckerboardCorners(
    const cv::Mat& image, const BoardGeometry& board, const CornerDetectionOptions& options = {});

// The corners of a set of images of one camera.
struct ImageSetCorners {
  std::vector<std::string> paths;                   // the images, in input order
  std::vector<std::vector<Eigen::Vector2d>> views;  // per image; empty where the board was not found
  std::vector<std::string> skipped;                 // paths where the board was not found
  int width = 0;                                    // image size, pixels (all images share it)
  int height = 0;

  int NumFound() const { return static_cast<int>(paths.size() - skipped.size()); }
};

// Reads every image (grey) and detects the board in it. Fails when an image cannot be read or the
// sizes differ; images without the board are listed in `skipped`, not an error.
absl::StatusOr<ImageSetCorners> DetectCornersInImages(const std::vector<std::string>& paths,
                                                      const BoardGeometry& board,
                                                      const CornerDetectionOptions& options = {});

}  // namespace rgbd::calibration
