#pragma once
// The small command-line layer every tool shares: declared flags and options, --help,
// and one exit-code policy: 0 ok, 2 usage error, 1 runtime error (file, data, model).
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

namespace dslo::tools {

/// A command-line mistake: printed with a pointer to --help, exit code 2.
class UsageError : public std::runtime_error {
 public:
  explicit UsageError(const std::string& what) : std::runtime_error(what) {}
};

class ArgParser {
 public:
  /// `help` is printed verbatim for --help / -h.
  ArgParser(std::string program, std::string help);

  void flag(const std::string& name, bool* out);
  void option(const std::string& name, std::string* out);

  /// Parses argv. Returns false when --help was asked (help already printed to stdout).
  /// Throws UsageError for unknown options (naming the closest declared one when it is a typo
  /// away), missing values, or a positional count outside [min_positional, max_positional].
  bool parse(int argc, const char* const* argv, std::vector<std::string>& positional,
             std::size_t min_positional, std::size_t max_positional);

  [[nodiscard]] const std::string& program() const noexcept { return program_; }

 private:
  [[nodiscard]] std::string suggestion(const std::string& arg) const;  // " (did you mean X?)"
  struct Spec {
    std::string name;
    bool* flag = nullptr;
    std::string* value = nullptr;
  };
  std::string program_, help_;
  std::vector<Spec> specs_;
};

/// Integer option value in [lo, hi]; throws UsageError naming the option otherwise.
long parse_long(const std::string& option, const std::string& value, long lo, long hi);

/// Finite number option value in [lo, hi]; throws UsageError naming the option otherwise.
double parse_double(const std::string& option, const std::string& value, double lo, double hi);

/// Runs a tool's body with the exit-code policy: UsageError -> message + hint, 2;
/// any other std::exception -> message, 1.
int run_tool(const std::string& program, const std::function<int()>& body);

}  // namespace dslo::tools
