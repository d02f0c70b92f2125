#pragma once
// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320): the value Python's zlib.crc32 returns.
// The weights file stores it over its data section (weights_format.md, "dslo_checksum").
#include <cstddef>
#include <cstdint>

namespace dslo::weights {

/// CRC-32 of `size` bytes at `data`, continuing from `crc` (0 for a fresh checksum).
std::uint32_t crc32(const void* data, std::size_t size, std::uint32_t crc = 0) noexcept;

}  // namespace dslo::weights
