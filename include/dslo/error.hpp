#pragma once
#include <stdexcept>
#include <string>

namespace dslo {
/// Every exception libdslo throws. The message names the file (where there is one) and the problem.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error("dslo: " + what) {}
};
}  // namespace dslo
