// RVL (Wilson 2017, "Fast Lossless Depth Image Compression"), written from the paper's
// description: the image is scanned as one sequence; it alternates a run of zero pixels and a
// run of non-zero pixels, each run length written as a variable-length number, followed by the
// run's non-zero pixels, each as the zig-zag code of its difference to the previous non-zero
// pixel (0 before the first). A variable-length number is a sequence of nibbles, 3 value bits
// (least significant first) and a continuation bit (0x8). Nibbles fill 32-bit words from the
// high end; words are stored little-endian; the last word is zero-padded.
#include <cstring>

#include "absl/strings/str_cat.h"
#include "common/codec/internal/codecs.h"

namespace rgbd::codec::internal {
namespace {

class NibbleWriter {
 public:
  explicit NibbleWriter(std::string* out) : out_(out) {}

  void PutNumber(uint32_t value) {
    do {
      uint32_t nibble = value & 7u;
      value >>= 3;
      if (value != 0) nibble |= 8u;
      Put(nibble);
    } while (value != 0);
  }

  void Flush() {
    if (count_ == 0) return;
    word_ <<= 4 * (8 - count_);
    Emit();
  }

 private:
  void Put(uint32_t nibble) {
    word_ = (word_ << 4) | nibble;
    if (++count_ == 8) Emit();
  }
  void Emit() {
    const char bytes[4] = {static_cast<char>(word_), static_cast<char>(word_ >> 8), static_cast<char>(word_ >> 16),
                           static_cast<char>(word_ >> 24)};
    out_->append(bytes, 4);
    word_ = 0;
    count_ = 0;
  }

  std::string* out_;
  uint32_t word_ = 0;
  int count_ = 0;
};

class NibbleReader {
 public:
  NibbleReader(const unsigned char* data, size_t words) : data_(data), words_left_(words) {}

  // Reads a variable-length number; false when the input ends inside it or it has more than
  // kMaxNibbles nibbles (no valid number needs more: run lengths < 2^26, zig-zag deltas < 2^17).
  bool GetNumber(uint32_t* value) {
    static constexpr int kMaxNibbles = 10;
    uint64_t result = 0;
    for (int i = 0; i < kMaxNibbles; ++i) {
      if (left_in_word_ == 0) {
        if (words_left_ == 0) return false;
        word_ = uint32_t{data_[0]} | uint32_t{data_[1]} << 8 | uint32_t{data_[2]} << 16 | uint32_t{data_[3]} << 24;
        data_ += 4;
        --words_left_;
        left_in_word_ = 8;
      }
      const uint32_t nibble = word_ >> 28;
      word_ <<= 4;
      --left_in_word_;
      result |= uint64_t{nibble & 7u} << (3 * i);
      if ((nibble & 8u) == 0) {
        if (result > UINT32_MAX) return false;
        *value = static_cast<uint32_t>(result);
        return true;
      }
    }
    return false;
  }

  // True when every word was read and the unread nibbles of the last one are padding zeros.
  bool AtCleanEnd() const { return words_left_ == 0 && word_ == 0; }

 private:
  const unsigned char* data_;
  size_t words_left_;
  uint32_t word_ = 0;
  int left_in_word_ = 0;
};

}  // namespace

std::string EncodeRvl(const uint16_t* depth, int width, int height) {
  const size_t count = static_cast<size_t>(width) * static_cast<size_t>(height);
  std::string out;
  out.reserve(kDepthHeaderSize + count);  // typical output is well under a byte per pixel
  AppendDepthHeader({DepthCodec::kRvl, 0, static_cast<uint32_t>(width), static_cast<uint32_t>(height)}, &out);
  NibbleWriter writer(&out);
  const uint16_t* p = depth;
  const uint16_t* const end = depth + count;
  int previous = 0;
  while (p != end) {
    const uint16_t* run = p;
    while (p != end && *p == 0) ++p;
    writer.PutNumber(static_cast<uint32_t>(p - run));
    run = p;
    while (p != end && *p != 0) ++p;
    writer.PutNumber(static_cast<uint32_t>(p - run));
    for (; run != p; ++run) {
      const int32_t delta = static_cast<int32_t>(*run) - previous;
      previous = *run;
      writer.PutNumber((static_cast<uint32_t>(delta) << 1) ^ static_cast<uint32_t>(delta >> 31));
    }
  }
  writer.Flush();
  return out;
}

absl::Status DecodeRvl(std::string_view bytes, int width, int height, uint16_t* out) {
  uint8_t param = 0;
  std::string_view payload;
  if (auto status = ParseDepthHeader(bytes, DepthCodec::kRvl, width, height, &param, &payload); !status.ok()) {
    return status;
  }
  if (param != 0) return absl::DataLossError("rvl payload has a non-zero parameter byte");
  if (payload.size() % 4 != 0) {
    return absl::DataLossError(
        absl::StrCat("rvl payload body of ", payload.size(), " bytes is not whole 32-bit words"));
  }
  NibbleReader reader(reinterpret_cast<const unsigned char*>(payload.data()), payload.size() / 4);
  const size_t count = static_cast<size_t>(width) * static_cast<size_t>(height);
  size_t filled = 0;
  int32_t previous = 0;
  while (filled < count) {
    uint32_t zeros = 0, nonzeros = 0;
    if (!reader.GetNumber(&zeros) || !reader.GetNumber(&nonzeros)) {
      return absl::DataLossError(
          absl::StrCat("rvl payload is truncated or corrupt after ", filled, " of ", count, " pixels"));
    }
    if (uint64_t{zeros} + nonzeros > count - filled || (zeros == 0 && nonzeros == 0)) {
      return absl::DataLossError(
          absl::StrCat("rvl payload has a run of ", zeros, "+", nonzeros, " pixels at pixel ", filled, " of ", count));
    }
    std::memset(out + filled, 0, sizeof(uint16_t) * zeros);
    filled += zeros;
    for (uint32_t i = 0; i < nonzeros; ++i) {
      uint32_t code = 0;
      if (!reader.GetNumber(&code)) {
        return absl::DataLossError(
            absl::StrCat("rvl payload is truncated or corrupt at pixel ", filled, " of ", count));
      }
      const int64_t value = previous + (static_cast<int64_t>(code >> 1) ^ -static_cast<int64_t>(code & 1u));
      if (value < 1 || value > UINT16_MAX) {
        return absl::DataLossError(absl::StrCat("rvl payload decodes to an invalid value at pixel ", filled));
      }
      previous = static_cast<int32_t>(value);
      out[filled++] = static_cast<uint16_t>(value);
    }
  }
  if (!reader.AtCleanEnd()) {
    return absl::DataLossError("rvl payload has data after the last pixel");
  }
  return absl::OkStatus();
}

}  // namespace rgbd::codec::internal
