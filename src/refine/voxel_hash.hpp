#pragma once
// A fixed-capacity hash index from voxel coordinates to an int: open addressing, linear probing,
// no deletion (a user that drops entries clears and reinserts). Allocates in reserve() only.
#include <cmath>
#include <cstdint>
#include <vector>

namespace dslo::refine {

/// Voxel coordinates (floor of p / edge) packed into 63 bits, 21 a coordinate (two's complement,
/// wrapping beyond +-2^20 voxels: two voxels that far apart never share a map, which is bounded
/// in extent). Coordinates are clamped to int32 first, so any finite value is safe.
inline std::int64_t voxel_coordinate(double v) {
  const double f = std::floor(v);
  if (!(f > -2e9)) return -2000000000;  // also NaN: the caller has rejected non-finite values
  if (f > 2e9) return 2000000000;
  return static_cast<std::int64_t>(f);
}
inline std::uint64_t pack_voxel(std::int64_t x, std::int64_t y, std::int64_t z) {
  constexpr std::uint64_t mask = (1ull << 21) - 1;
  return (static_cast<std::uint64_t>(x) & mask) | ((static_cast<std::uint64_t>(y) & mask) << 21) |
         ((static_cast<std::uint64_t>(z) & mask) << 42);
}

class VoxelHash {
 public:
  static constexpr std::uint64_t kEmpty = ~0ull;  ///< never a packed key (bit 63 is 0 there)

  /// Room for `max_entries` entries at a load of at most 1/2. Allocates.
  void reserve(int max_entries);
  /// Forgets every entry: O(size), the slots used are remembered.
  void clear();

  /// The home slot of `key`: find_at(home(key), key) == find(key). With prefetch(), lets a caller
  /// start the memory access of a later lookup early.
  [[nodiscard]] std::size_t home(std::uint64_t key) const { return mix(key) & mask_; }
  void prefetch(std::size_t slot) const { __builtin_prefetch(&slots_[slot]); }

  /// The value stored for `key`, or -1.
  [[nodiscard]] std::int32_t find(std::uint64_t key) const { return find_at(home(key), key); }
  [[nodiscard]] std::int32_t find_at(std::size_t slot, std::uint64_t key) const {
    while (true) {
      const Entry& e = slots_[slot];
      if (e.key == key) return e.value;
      if (e.key == kEmpty) return -1;
      slot = (slot + 1) & mask_;
    }
  }
  /// The value stored for `key`; if there is none, stores `value` (when below max_entries) and
  /// returns -1, or returns -2 when full.
  std::int32_t find_or_insert(std::uint64_t key, std::int32_t value) {
    return find_or_insert_at(home(key), key, value);
  }
  std::int32_t find_or_insert_at(std::size_t slot, std::uint64_t key, std::int32_t value) {
    while (true) {
      Entry& e = slots_[slot];
      if (e.key == key) return e.value;
      if (e.key == kEmpty) {
        if (size_ >= max_entries_) return -2;
        e.key = key;
        e.value = value;
        used_[static_cast<std::size_t>(size_++)] = static_cast<std::uint32_t>(slot);
        return -1;
      }
      slot = (slot + 1) & mask_;
    }
  }

  [[nodiscard]] int size() const { return size_; }
  [[nodiscard]] int max_entries() const { return max_entries_; }

 private:
  struct Entry {
    std::uint64_t key = kEmpty;
    std::int32_t value = -1;
  };
  static std::uint64_t mix(std::uint64_t z) {  // SplitMix64's finaliser
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  std::vector<Entry> slots_;
  std::vector<std::uint32_t> used_;  ///< (max_entries) the slot of each entry, in insertion order
  std::size_t mask_ = 0;
  int size_ = 0;
  int max_entries_ = 0;
};

}  // namespace dslo::refine
