// HTTP byte ranges (RFC 9110 §14): parsing a Range header against a representation's size, and
// the layout of a multipart/byteranges body. Pure functions, no I/O, so they are unit-tested and
// fuzzed on their own (byte_ranges_test.cc, server/fuzz/byte_ranges_fuzzer.cc).
//
// What a Range header gives (ParseByteRanges):
//   kIgnore         serve 200 with the whole representation: the header is not `bytes=` (another
//                   unit), is malformed (RFC 9110 §14.2: a recipient ignores an invalid Range), or
//                   still names more than `max_ranges` separate ranges after coalescing (§14.2
//                   lets a server ignore such a set; the full body is at most `size` bytes, so
//                   the answer is bounded whatever the header holds).
//   kSatisfiable    206 with `ranges`: sorted, disjoint and non-adjacent (overlapping and adjacent
//                   ranges are coalesced, last-byte-pos is clamped to size - 1, suffix ranges are
//                   resolved), so the bytes sent never exceed `size` plus the part headers.
//   kUnsatisfiable  416 with `Content-Range: bytes */SIZE`: every range starts at or past the end
//                   (first-byte-pos >= size), or is a zero-length suffix (`bytes=-0`).
// A zero-length representation has no byte to name: int-ranges are unsatisfiable there, and a
// non-empty suffix range (satisfiable by the RFC, but without a Content-Range to express it) is
// ignored (200 with the empty body).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace rgbd::server::http {

// An inclusive byte range [first, last] of a representation, 0 <= first <= last < size.
struct ByteRange {
  int64_t first = 0;
  int64_t last = 0;
  int64_t length() const { return last - first + 1; }
  bool operator==(const ByteRange&) const = default;
};

struct ByteRangeOptions {
  // Separate ranges (after coalescing) served as multipart/byteranges; more -> kIgnore (200 full).
  int max_ranges = 8;
  bool Check(std::string* why) const;
};

enum class RangeOutcome { kIgnore, kSatisfiable, kUnsatisfiable };

struct ByteRangeSelection {
  RangeOutcome outcome = RangeOutcome::kIgnore;
  std::vector<ByteRange> ranges;  // kSatisfiable only: 1..max_ranges sorted, disjoint ranges
};

// `header` is the Range field's value as received; `size` the representation's length (>= 0).
ByteRangeSelection ParseByteRanges(std::string_view header, int64_t size, const ByteRangeOptions& options = {});

// "bytes FIRST-LAST/SIZE" (a 206's Content-Range, also in each multipart part).
std::string ContentRangeValue(const ByteRange& range, int64_t size);
// "bytes */SIZE" (a 416's Content-Range).
std::string UnsatisfiedRangeValue(int64_t size);

// One piece of a multipart/byteranges body: `prefix` (the boundary line and the part's headers),
// then the representation's bytes of `range`. `trailer` closes the body.
struct MultipartPart {
  std::string prefix;
  ByteRange range;
};
struct MultipartLayout {
  std::string content_type;  // "multipart/byteranges; boundary=..."
  std::vector<MultipartPart> parts;
  std::string trailer;
  int64_t content_length = 0;  // prefixes + ranges + trailer, the response's Content-Length
};
// RFC 9110 §14.6: each part has Content-Type (`part_content_type`, when not empty) and
// Content-Range. `boundary` must not occur in the representation (a random token does that).
MultipartLayout MultipartByteranges(const std::vector<ByteRange>& ranges, int64_t size,
                                    std::string_view part_content_type, std::string_view boundary);

// ASCII case-insensitive equality: HTTP's field names, range units and tokens (RFC 9110 §5.1,
// §14.1) compare that way. Shared with http_server.cc.
bool EqualsIgnoreCaseAscii(std::string_view a, std::string_view b);

}  // namespace rgbd::server::http
