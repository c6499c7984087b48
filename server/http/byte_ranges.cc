#include "server/http/byte_ranges.h"

#include <algorithm>
#include <limits>

#include "absl/strings/str_cat.h"

namespace rgbd::server::http {
namespace {

constexpr int64_t kMaxInt64 = std::numeric_limits<int64_t>::max();


// OWS (RFC 9110 §5.6.3) is spaces and horizontal tabs only.
std::string_view TrimOws(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

// 1*DIGIT, saturating at INT64_MAX: a position past any real size stays past it instead of
// wrapping around (the wrap is what produced Content-Length 18446744072709552638 before).
bool ParseDigits(std::string_view s, int64_t* value) {
  if (s.empty()) return false;
  int64_t v = 0;
  for (char c : s) {
    if (c < '0' || c > '9') return false;
    const int digit = c - '0';
    v = v > (kMaxInt64 - digit) / 10 ? kMaxInt64 : v * 10 + digit;
  }
  *value = v;
  return true;
}

// A range-spec as written: an int-range `first-[last]` or a suffix-range `-length`.
struct RangeSpec {
  bool suffix = false;
  int64_t first = 0;
  int64_t last = kMaxInt64;  // int-range without last-pos: to the end
  int64_t suffix_length = 0;
};

bool ParseSpec(std::string_view text, RangeSpec* spec) {
  const size_t dash = text.find('-');
  if (dash == std::string_view::npos) return false;
  std::string_view before = text.substr(0, dash);
  std::string_view after = text.substr(dash + 1);
  if (before.empty()) {
    spec->suffix = true;
    return ParseDigits(after, &spec->suffix_length);
  }
  if (!ParseDigits(before, &spec->first)) return false;
  if (after.empty()) return true;
  if (!ParseDigits(after, &spec->last)) return false;
  return spec->last >= spec->first;  // §14.1.2: otherwise the range-spec is invalid
}

}  // namespace

bool ByteRangeOptions::Check(std::string* why) const {
  if (max_ranges < 1) {
    *why = "max_ranges must be >= 1";
    return false;
  }
  return true;
}

ByteRangeSelection ParseByteRanges(std::string_view header, int64_t size, const ByteRangeOptions& options) {
  ByteRangeSelection ignore;
  header = TrimOws(header);
  const size_t equals = header.find('=');
  if (equals == std::string_view::npos) return ignore;
  // The range unit is case-insensitive (§14.1); any unit but bytes is ignored.
  if (!EqualsIgnoreCaseAscii(TrimOws(header.substr(0, equals)), "bytes")) return ignore;
  std::string_view set = header.substr(equals + 1);

  std::vector<ByteRange> satisfiable;
  bool any_spec = false;
  bool nonempty_suffix = false;
  while (true) {
    const size_t comma = set.find(',');
    std::string_view element = TrimOws(set.substr(0, comma));
    // The #rule allows empty list elements (", ,"); they name nothing.
    if (!element.empty()) {
      RangeSpec spec;
      if (!ParseSpec(element, &spec)) return ignore;
      any_spec = true;
      if (spec.suffix) {
        if (spec.suffix_length > 0) {
          nonempty_suffix = true;
          if (size > 0) satisfiable.push_back({std::max<int64_t>(0, size - spec.suffix_length), size - 1});
        }
      } else if (spec.first < size) {
        satisfiable.push_back({spec.first, std::min(spec.last, size - 1)});
      }
    }
    if (comma == std::string_view::npos) break;
    set.remove_prefix(comma + 1);
  }
  if (!any_spec) return ignore;
  if (size == 0 && nonempty_suffix) return ignore;
  if (satisfiable.empty()) return {RangeOutcome::kUnsatisfiable, {}};

  std::sort(satisfiable.begin(), satisfiable.end(),
            [](const ByteRange& a, const ByteRange& b) { return a.first < b.first; });
  std::vector<ByteRange> merged;
  for (const ByteRange& r : satisfiable) {
    // Overlapping or adjacent (next starts at most one past the end): one range.
    if (!merged.empty() && r.first <= merged.back().last + 1) {
      merged.back().last = std::max(merged.back().last, r.last);
    } else {
      merged.push_back(r);
    }
  }
  if (static_cast<int>(merged.size()) > options.max_ranges) return ignore;
  return {RangeOutcome::kSatisfiable, std::move(merged)};
}

std::string ContentRangeValue(const ByteRange& range, int64_t size) {
  return absl::StrCat("bytes ", range.first, "-", range.last, "/", size);
}

std::string UnsatisfiedRangeValue(int64_t size) { return absl::StrCat("bytes */", size); }

MultipartLayout MultipartByteranges(const std::vector<ByteRange>& ranges, int64_t size,
                                    std::string_view part_content_type, std::string_view boundary) {
  MultipartLayout layout;
  layout.content_type = absl::StrCat("multipart/byteranges; boundary=", std::string(boundary));
  for (const ByteRange& range : ranges) {
    MultipartPart part;
    part.prefix = absl::StrCat("\r\n--", std::string(boundary), "\r\n");
    if (!part_content_type.empty())
      absl::StrAppend(&part.prefix, "Content-Type: ", std::string(part_content_type), "\r\n");
    absl::StrAppend(&part.prefix, "Content-Range: ", ContentRangeValue(range, size), "\r\n\r\n");
    part.range = range;
    layout.content_length += static_cast<int64_t>(part.prefix.size()) + range.length();
    layout.parts.push_back(std::move(part));
  }
  layout.trailer = absl::StrCat("\r\n--", std::string(boundary), "--\r\n");
  layout.content_length += static_cast<int64_t>(layout.trailer.size());
  return layout;
}

bool EqualsIgnoreCaseAscii(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    const auto lower = [](char c) { return c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : c; };
    if (lower(a[i]) != lower(b[i])) return false;
  }
  return true;
}

}  // namespace rgbd::server::http
