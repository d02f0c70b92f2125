#pragma once
// A fixed array whose memory is reserved once but becomes resident only where it is written.
// The refinement sizes its map pool and scan buffers for the largest map and scan (tens of MB a
// refiner), of which a frame touches a small part; a std::vector's value-initialisation writes
// every page, so all of it would count in the process's resident memory from the start (and
// twice while the de-skew decision runs two refiners: bench/PROFILE.md section 13). Anonymous
// pages (mmap) are zero and not resident until touched; where mmap is not available, calloc.
// For element types whose every use writes before it reads (the pool's voxels are set when
// created), or whose zero bytes are their initial state.
#include <cstddef>
#include <cstdlib>
#include <new>
#include <type_traits>
#include <utility>

#if defined(__unix__) || defined(__APPLE__)
#include <sys/mman.h>
#define DSLO_PAGED_ARRAY_MMAP 1
#endif

namespace dslo::refine {

template <class T>
class PagedArray {
  static_assert(std::is_trivially_copyable_v<T> && std::is_trivially_destructible_v<T>,
                "PagedArray holds plain data only");

 public:
  PagedArray() = default;
  /// n zero elements. Throws std::bad_alloc.
  explicit PagedArray(std::size_t n) : size_(n) {
    if (n == 0) return;
    bytes_ = n * sizeof(T);
#ifdef DSLO_PAGED_ARRAY_MMAP
    void* p = mmap(nullptr, bytes_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p != MAP_FAILED) {
      data_ = static_cast<T*>(p);
      mapped_ = true;
      return;
    }
#endif
    data_ = static_cast<T*>(std::calloc(n, sizeof(T)));
    if (data_ == nullptr) throw std::bad_alloc();
  }
  PagedArray(const PagedArray&) = delete;
  PagedArray& operator=(const PagedArray&) = delete;
  PagedArray(PagedArray&& other) noexcept { swap(other); }
  PagedArray& operator=(PagedArray&& other) noexcept {
    PagedArray(std::move(other)).swap(*this);
    return *this;
  }
  ~PagedArray() { release(); }

  [[nodiscard]] std::size_t size() const noexcept { return size_; }
  [[nodiscard]] T* data() noexcept { return data_; }
  [[nodiscard]] const T* data() const noexcept { return data_; }
  T* begin() noexcept { return data_; }
  T* end() noexcept { return data_ + size_; }
  const T* begin() const noexcept { return data_; }
  const T* end() const noexcept { return data_ + size_; }
  T& operator[](std::size_t i) noexcept { return data_[i]; }
  const T& operator[](std::size_t i) const noexcept { return data_[i]; }

 private:
  void swap(PagedArray& other) noexcept {
    std::swap(data_, other.data_);
    std::swap(size_, other.size_);
    std::swap(bytes_, other.bytes_);
    std::swap(mapped_, other.mapped_);
  }
  void release() noexcept {
    if (data_ == nullptr) return;
#ifdef DSLO_PAGED_ARRAY_MMAP
    if (mapped_) {
      munmap(data_, bytes_);
      data_ = nullptr;
      return;
    }
#endif
    std::free(data_);
    data_ = nullptr;
  }

  T* data_ = nullptr;
  std::size_t size_ = 0, bytes_ = 0;
  bool mapped_ = false;
};

}  // namespace dslo::refine
