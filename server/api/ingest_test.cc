// The frame rules of ingest.h that are plain functions (the rest needs a store: see
// tests/integration/server_inputs_test.cc).
#include "server/api/ingest.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace rgbd::server {
namespace {

TEST(IngestTest, FrameTimestampsAreFiniteSecondsInRange) {
  for (double ok : {0.0, 1.0 / 30.0, 1305031102.175304, kMaxFrameTimestampSeconds}) {
    EXPECT_TRUE(ValidFrameTimestamp(ok)) << ok;
  }
  for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(),
                     -std::numeric_limits<double>::infinity(), -1e300, -1e-9, 1e300,
                     std::nextafter(kMaxFrameTimestampSeconds, 1e300)}) {
    EXPECT_FALSE(ValidFrameTimestamp(bad)) << bad;
  }
}

}  // namespace
}  // namespace rgbd::server
