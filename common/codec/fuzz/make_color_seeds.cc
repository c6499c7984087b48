// Writes the seed corpus of color_decode_fuzzer: the first TUM fr1/rpy colour frame shrunk to the
// fuzzer's four sizes, as JPEG (quality 90) and PNG, each behind the fuzzer's control byte. A
// one-off tool, not part of the build (OpenCV only):
//   c++ -std=c++17 -I/usr/include/opencv4 common/codec/fuzz/make_color_seeds.cc -o /tmp/make_color_seeds \
//       -lopencv_core -lopencv_imgcodecs -lopencv_imgproc
//   /tmp/make_color_seeds ../shared/data/tum/rgbd_dataset_freiburg1_rpy/rgb/1305031229.528748.png \
//       common/codec/fuzz/corpus/color_decode
#include <fstream>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: make_color_seeds IMAGE OUT_DIR\n";
    return 2;
  }
  const cv::Mat image = cv::imread(argv[1], cv::IMREAD_COLOR);
  if (image.empty()) return 1;
  const int sizes[4][2] = {{1, 1}, {7, 3}, {23, 11}, {64, 48}};
  for (int s = 0; s < 4; ++s) {
    cv::Mat small;
    cv::resize(image, small, cv::Size(sizes[s][0], sizes[s][1]), 0, 0, cv::INTER_AREA);
    for (const bool png : {false, true}) {
      std::vector<uchar> bytes;
      cv::imencode(png ? ".png" : ".jpg", small, bytes,
                   png ? std::vector<int>{} : std::vector<int>{cv::IMWRITE_JPEG_QUALITY, 90});
      const std::string name = std::string(argv[2]) + "/seed_" + (png ? "png_" : "jpg_") + std::to_string(sizes[s][0]) +
                               "x" + std::to_string(sizes[s][1]);
      std::ofstream out(name, std::ios::binary);
      out.put(static_cast<char>((s << 1) | (png ? 1 : 0)));
      out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    }
  }
  return 0;
}
