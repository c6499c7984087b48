// libFuzzer target: the gateway's Range parser (server/http/byte_ranges.h) on arbitrary headers
// and sizes. The first 8 bytes are the representation's size (taken modulo 2^40, so sizes
// from empty to a terabyte), the rest is the Range header's value. Checks the promises the
// gateway relies on to bound a response: a satisfiable selection is 1..max_ranges sorted,
// disjoint, non-adjacent ranges inside the representation (so at most `size` bytes), an
// unsatisfiable one names no range, and the multipart layout's length is the sum of its parts.
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string_view>

#include "server/http/byte_ranges.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace rgbd::server::http;
  if (size < 8) return 0;
  uint64_t raw_size = 0;
  std::memcpy(&raw_size, data, 8);
  const int64_t length = static_cast<int64_t>(raw_size % (uint64_t{1} << 40));
  const std::string_view header(reinterpret_cast<const char*>(data + 8), size - 8);
  ByteRangeOptions options;
  const ByteRangeSelection selection = ParseByteRanges(header, length, options);
  if (selection.outcome != RangeOutcome::kSatisfiable) {
    if (!selection.ranges.empty()) std::abort();
    return 0;
  }
  if (selection.ranges.empty() || static_cast<int>(selection.ranges.size()) > options.max_ranges) std::abort();
  int64_t total = 0;
  for (size_t i = 0; i < selection.ranges.size(); ++i) {
    const ByteRange& r = selection.ranges[i];
    if (r.first < 0 || r.first > r.last || r.last >= length) std::abort();
    if (i > 0 && r.first <= selection.ranges[i - 1].last + 1) std::abort();  // coalesced
    total += r.length();
  }
  if (total > length) std::abort();
  const MultipartLayout layout = MultipartByteranges(selection.ranges, length, "text/plain", "b");
  int64_t sum = static_cast<int64_t>(layout.trailer.size());
  for (const MultipartPart& part : layout.parts) sum += static_cast<int64_t>(part.prefix.size()) + part.range.length();
  if (sum != layout.content_length) std::abort();
  return 0;
}
