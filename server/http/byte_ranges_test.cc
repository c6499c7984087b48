// RFC 9110 §14 cases for ParseByteRanges, among them the ones a hostile client used against the
// gateway's former (cpp-httplib) range code: a position past the end, `bytes=SIZE-`, `bytes=-0`,
// an unclamped last-byte-pos, open-ended multi-ranges and 700 overlapping ranges.
#include "server/http/byte_ranges.h"

#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"

namespace rgbd::server::http {
namespace {

constexpr int64_t kSize = 1021;

ByteRangeSelection Parse(std::string_view header, int64_t size = kSize) { return ParseByteRanges(header, size); }

TEST(ByteRangesTest, SingleRangesAreClampedToTheRepresentation) {
  EXPECT_EQ(Parse("bytes=0-99").ranges, (std::vector<ByteRange>{{0, 99}}));
  EXPECT_EQ(Parse("bytes=0-99999999").ranges, (std::vector<ByteRange>{{0, 1020}}));
  EXPECT_EQ(Parse("bytes=1000-").ranges, (std::vector<ByteRange>{{1000, 1020}}));
  EXPECT_EQ(Parse("bytes=1020-1020").ranges, (std::vector<ByteRange>{{1020, 1020}}));
  EXPECT_EQ(Parse("bytes=0-").ranges, (std::vector<ByteRange>{{0, 1020}}));
  // A last-byte-pos beyond int64 saturates instead of wrapping.
  EXPECT_EQ(Parse("bytes=5-99999999999999999999999").ranges, (std::vector<ByteRange>{{5, 1020}}));
  EXPECT_EQ(Parse("bytes=5-9").outcome, RangeOutcome::kSatisfiable);
}

TEST(ByteRangesTest, SuffixRanges) {
  EXPECT_EQ(Parse("bytes=-100").ranges, (std::vector<ByteRange>{{921, 1020}}));
  EXPECT_EQ(Parse("bytes=-5000").ranges, (std::vector<ByteRange>{{0, 1020}}));
  EXPECT_EQ(Parse("bytes=-1").ranges, (std::vector<ByteRange>{{1020, 1020}}));
  EXPECT_EQ(Parse("bytes=-0").outcome, RangeOutcome::kUnsatisfiable);
}

TEST(ByteRangesTest, RangesStartingAtOrPastTheEndAreUnsatisfiable) {
  EXPECT_EQ(Parse("bytes=1021-").outcome, RangeOutcome::kUnsatisfiable);
  EXPECT_EQ(Parse("bytes=999999999-").outcome, RangeOutcome::kUnsatisfiable);
  EXPECT_EQ(Parse("bytes=99999999999999999999999-").outcome, RangeOutcome::kUnsatisfiable);
  EXPECT_EQ(Parse("bytes=1021-2000, 5000-").outcome, RangeOutcome::kUnsatisfiable);
  // One satisfiable range is enough; the others are dropped.
  EXPECT_EQ(Parse("bytes=2000-, 10-19").ranges, (std::vector<ByteRange>{{10, 19}}));
  EXPECT_EQ(UnsatisfiedRangeValue(kSize), "bytes */1021");
}

TEST(ByteRangesTest, MalformedOrForeignHeadersAreIgnored) {
  for (const char* header :
       {"", "bytes", "bytes=", "bytes=,", "bytes=a-b", "bytes=5-4", "bytes=--5", "bytes=5", "bytes=1-2-3",
        "bytes=0x10-", "bytes=+1-2", "items=0-5", "bytes=0-5;x", "bytes=0-5,junk", "bytes= 1 - 2", "bytes=-"}) {
    EXPECT_EQ(Parse(header).outcome, RangeOutcome::kIgnore) << header;
  }
}

TEST(ByteRangesTest, UnitIsCaseInsensitiveAndListsMayHaveEmptyElementsAndWhitespace) {
  EXPECT_EQ(Parse("Bytes=0-1").outcome, RangeOutcome::kSatisfiable);
  EXPECT_EQ(Parse(" bytes = 0-1 ,\t, 10-11 ").ranges, (std::vector<ByteRange>{{0, 1}, {10, 11}}));
}

TEST(ByteRangesTest, OverlappingAndAdjacentRangesCoalesce) {
  EXPECT_EQ(Parse("bytes=0-9,5-14,15-20").ranges, (std::vector<ByteRange>{{0, 20}}));
  EXPECT_EQ(Parse("bytes=50-60,0-9").ranges, (std::vector<ByteRange>{{0, 9}, {50, 60}}));
  // Open-ended ranges coalesce to one tail, not to parts of 0-18446744073709551615/0.
  EXPECT_EQ(Parse("bytes=0-,0-,10-").ranges, (std::vector<ByteRange>{{0, 1020}}));
  EXPECT_EQ(Parse("bytes=-10,1015-").ranges, (std::vector<ByteRange>{{1011, 1020}}));
}

TEST(ByteRangesTest, SevenHundredOverlappingRangesBecomeOne) {
  std::string header = "bytes=";
  for (int i = 0; i < 700; ++i) absl::StrAppend(&header, i == 0 ? "" : ",", i, "-", 8 * 1024 * 1024);
  const auto selection = ParseByteRanges(header, 8 << 20);
  ASSERT_EQ(selection.outcome, RangeOutcome::kSatisfiable);
  EXPECT_EQ(selection.ranges, (std::vector<ByteRange>{{0, (8 << 20) - 1}}));
}

TEST(ByteRangesTest, TooManySeparateRangesAreIgnored) {
  std::string eight = "bytes=0-0,2-2,4-4,6-6,8-8,10-10,12-12,14-14";
  EXPECT_EQ(Parse(eight).ranges.size(), 8u);
  EXPECT_EQ(Parse(eight + ",16-16").outcome, RangeOutcome::kIgnore);
  ByteRangeOptions two;
  two.max_ranges = 2;
  EXPECT_EQ(ParseByteRanges("bytes=0-0,2-2,4-4", kSize, two).outcome, RangeOutcome::kIgnore);
  std::string why;
  EXPECT_TRUE(two.Check(&why));
  two.max_ranges = 0;
  EXPECT_FALSE(two.Check(&why));
}

TEST(ByteRangesTest, EmptyRepresentation) {
  EXPECT_EQ(Parse("bytes=0-", 0).outcome, RangeOutcome::kUnsatisfiable);
  EXPECT_EQ(Parse("bytes=-0", 0).outcome, RangeOutcome::kUnsatisfiable);
  EXPECT_EQ(Parse("bytes=-5", 0).outcome, RangeOutcome::kIgnore);
}

TEST(ByteRangesTest, MultipartLayoutCountsEveryByte) {
  const std::vector<ByteRange> ranges = {{0, 9}, {100, 149}};
  const MultipartLayout layout = MultipartByteranges(ranges, kSize, "text/plain", "B0UND");
  EXPECT_EQ(layout.content_type, "multipart/byteranges; boundary=B0UND");
  ASSERT_EQ(layout.parts.size(), 2u);
  EXPECT_EQ(layout.parts[0].prefix, "\r\n--B0UND\r\nContent-Type: text/plain\r\nContent-Range: bytes 0-9/1021\r\n\r\n");
  EXPECT_EQ(layout.parts[1].range, (ByteRange{100, 149}));
  EXPECT_EQ(layout.trailer, "\r\n--B0UND--\r\n");
  const int64_t expected =
      static_cast<int64_t>(layout.parts[0].prefix.size() + layout.parts[1].prefix.size() + layout.trailer.size()) + 10 +
      50;
  EXPECT_EQ(layout.content_length, expected);
  EXPECT_EQ(ContentRangeValue({5, 9}, kSize), "bytes 5-9/1021");
}

}  // namespace
}  // namespace rgbd::server::http
