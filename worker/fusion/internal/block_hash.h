// Internal: an open-addressing hash map from packed block (or edge) keys to int32 values, used by
// the TSDF volume and the mesher. Linear probing, power-of-two capacity, load factor <= 1/2, no
// deletion. Concurrent Find() calls are safe while nobody inserts.
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace rgbd::internal {

// Packs a block index with coordinates in [-2^20, 2^20) into 63 bits.
inline uint64_t PackBlockKey(int x, int y, int z) {
  constexpr int64_t kOffset = int64_t{1} << 20;
  constexpr uint64_t kMask = (uint64_t{1} << 21) - 1;
  return (static_cast<uint64_t>(x + kOffset) & kMask) |
         ((static_cast<uint64_t>(y + kOffset) & kMask) << 21) |
         ((static_cast<uint64_t>(z + kOffset) & kMask) << 42);
}
inline uint64_t PackBlockKey(const Eigen::Vector3i& index) {
  return PackBlockKey(index.x(), index.y(), index.z());
}

class KeyIndexMap {
 public:
  static constexpr uint64_t kEmpty = ~uint64_t{0};

  explicit KeyIndexMap(size_t expected = 1024) { Rehash(Capacity(expected)); }

  size_t size() const { return size_; }

  // The value stored for key, or -1.
  int32_t Find(uint64_t key) const {
    size_t slot = Slot(key);
    while (true) {
      const uint64_t k = keys_[slot];
      if (k == key) return values_[slot];
      if (k == kEmpty) return -1;
      slot = (slot + 1) & mask_;
    }
  }

  // Inserts key -> value unless key is present; returns the stored value (the old one if present).
  int32_t Insert(uint64_t key, int32_t value) {
    if (2 * (size_ + 1) > keys_.size()) Rehash(keys_.size() * 2);
    size_t slot = Slot(key);
    while (true) {
      const uint64_t k = keys_[slot];
      if (k == key) return values_[slot];
      if (k == kEmpty) {
        keys_[slot] = key;
        values_[slot] = value;
        ++size_;
        return value;
      }
      slot = (slot + 1) & mask_;
    }
  }

  void Clear() {
    std::fill(keys_.begin(), keys_.end(), kEmpty);
    size_ = 0;
  }

  void Reserve(size_t expected) {
    const size_t capacity = Capacity(expected);
    if (capacity > keys_.size()) Rehash(capacity);
  }

  size_t memory_bytes() const { return keys_.capacity() * (sizeof(uint64_t) + sizeof(int32_t)); }

 private:
  static size_t Capacity(size_t expected) {
    size_t capacity = 16;
    while (capacity < 2 * expected) capacity *= 2;
    return capacity;
  }
  size_t Slot(uint64_t key) const {
    // Fibonacci hashing: the multiplication spreads the packed coordinates over the high bits.
    return static_cast<size_t>((key * 0x9E3779B97F4A7C15ull) >> shift_);
  }
  void Rehash(size_t capacity) {
    std::vector<uint64_t> old_keys = std::move(keys_);
    std::vector<int32_t> old_values = std::move(values_);
    keys_.assign(capacity, kEmpty);
    values_.assign(capacity, -1);
    mask_ = capacity - 1;
    shift_ = 64;
    for (size_t c = capacity; c > 1; c >>= 1) --shift_;
    size_ = 0;
    for (size_t i = 0; i < old_keys.size(); ++i) {
      if (old_keys[i] != kEmpty) Insert(old_keys[i], old_values[i]);
    }
  }

  std::vector<uint64_t> keys_;
  std::vector<int32_t> values_;
  size_t mask_ = 0;
  int shift_ = 64;
  size_t size_ = 0;
};

}  // namespace rgbd::internal
