#pragma once
#include <stdexcept>
#include <string>

namespace dslo {
/// Every exception libdslo throws. what() is "dslo: " + the message, which names the file (where
/// there is one) and the problem; problem() is the message alone.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& problem)
      : std::runtime_error("dslo: " + problem), problem_(problem) {}
  [[nodiscard]] const std::string& problem() const noexcept { return problem_; }

 private:
  std::string problem_;
};
}  // namespace dslo
