#include "worker/calibration/checkerboard.h"

#include <cstdlib>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace rgbd::calibration {
namespace {

std::string DataDir() {
  const char* source = std::getenv("RGBD_SOURCE_DIR");
  return std::string(source ? source : ".") + "/../shared/data/calibration/opencv_stereo_chessboard_9x6/";
}

TEST(BoardGeometry, CornersAreInDetectionOrder) {
  BoardGeometry board;
  board.cols = 9;
  board.rows = 6;
  board.square_size = 0.025;
  const auto corners = board.CornersInBoard();
  ASSERT_EQ(corners.size(), 54u);
  EXPECT_EQ(corners[1], Eigen::Vector3d(0.025, 0, 0));
  EXPECT_EQ(corners[9], Eigen::Vector3d(0, 0.025, 0));
  EXPECT_EQ(corners[53], Eigen::Vector3d(0.2, 0.125, 0));
}

TEST(BoardGeometry, ParsesSizes) {
  const auto board = ParseBoardSize("9x6", 0.025);
  ASSERT_TRUE(board.ok()) << board.status();
  EXPECT_EQ(board->cols, 9);
  EXPECT_EQ(board->rows, 6);
  EXPECT_FALSE(ParseBoardSize("9", 1.0).ok());
  EXPECT_FALSE(ParseBoardSize("9x6x", 1.0).ok());
  EXPECT_FALSE(ParseBoardSize("6x6", 1.0).ok());
  EXPECT_FALSE(ParseBoardSize("9x6", 0.0).ok());
  EXPECT_FALSE(ParseBoardSize("1x6", 1.0).ok());
}

TEST(DetectCheckerboardCorners, FindsTheBoardInOpenCvSample) {
  const cv::Mat image = cv::imread(DataDir() + "left01.jpg", cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(image.empty()) << "missing " << DataDir() << "left01.jpg";
  BoardGeometry board;
  const auto corners = DetectCheckerboardCorners(image, board);
  ASSERT_TRUE(corners.ok()) << corners.status();
  ASSERT_EQ(corners->size(), 54u);
  for (const Eigen::Vector2d& c : *corners) {
    EXPECT_GE(c.x(), 0);
    EXPECT_LT(c.x(), image.cols);
    EXPECT_GE(c.y(), 0);
    EXPECT_LT(c.y(), image.rows);
  }
  // Neighbouring corners along a row are about one square apart and roughly evenly spaced.
  const double first_step = ((*corners)[1] - (*corners)[0]).norm();
  EXPECT_GT(first_step, 10.0);
  for (int c = 1; c < 8; ++c) {
    EXPECT_NEAR(((*corners)[c + 1] - (*corners)[c]).norm(), first_step, 0.35 * first_step);
  }
  // Colour input gives the same corners.
  cv::Mat color;
  cv::cvtColor(image, color, cv::COLOR_GRAY2BGR);
  const auto from_color = DetectCheckerboardCorners(color, board);
  ASSERT_TRUE(from_color.ok());
  EXPECT_LT(((*from_color)[20] - (*corners)[20]).norm(), 1e-3);
}

TEST(DetectCheckerboardCorners, ReportsMissingBoard) {
  const cv::Mat blank(480, 640, CV_8UC1, cv::Scalar(128));
  const auto corners = DetectCheckerboardCorners(blank, BoardGeometry{});
  EXPECT_TRUE(absl::IsNotFound(corners.status()));
  EXPECT_FALSE(DetectCheckerboardCorners(cv::Mat(), BoardGeometry{}).ok());
  EXPECT_FALSE(DetectCheckerboardCorners(cv::Mat(10, 10, CV_32FC1), BoardGeometry{}).ok());
}

}  // namespace
}  // namespace rgbd::calibration
