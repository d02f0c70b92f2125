#include "refine/voxel_hash.hpp"

#include <algorithm>

namespace dslo::refine {

void VoxelHash::reserve(int max_entries) {
  max_entries_ = std::max(max_entries, 1);
  std::size_t capacity = 16;
  while (capacity < 2 * static_cast<std::size_t>(max_entries_)) capacity *= 2;
  slots_.assign(capacity, Entry{});
  used_.assign(static_cast<std::size_t>(max_entries_), 0);
  mask_ = capacity - 1;
  size_ = 0;
}

void VoxelHash::clear() {
  for (int i = 0; i < size_; ++i) slots_[used_[static_cast<std::size_t>(i)]] = Entry{};
  size_ = 0;
}

}  // namespace dslo::refine
