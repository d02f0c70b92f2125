#include "cli.hpp"

#include <algorithm>
#include <cstdio>
#include <cstdlib>

namespace dslo::tools {
namespace {

// Levenshtein distance (the few option names of a tool: no need to be clever).
std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = up;
    }
  }
  return row[b.size()];
}

}  // namespace

ArgParser::ArgParser(std::string program, std::string help)
    : program_(std::move(program)), help_(std::move(help)) {}

void ArgParser::flag(const std::string& name, bool* out) { specs_.push_back({name, out, nullptr}); }

void ArgParser::option(const std::string& name, std::string* out) {
  specs_.push_back({name, nullptr, out});
}

std::string ArgParser::suggestion(const std::string& arg) const {
  // The closest declared name, when a typo (at most 2 edits, and fewer than half the name) away.
  const Spec* best = nullptr;
  std::size_t best_distance = 3;
  for (const auto& s : specs_) {
    const std::size_t d = edit_distance(arg, s.name);
    if (d < best_distance && 2 * d < s.name.size()) best = &s, best_distance = d;
  }
  return best != nullptr ? " (did you mean " + best->name + "?)" : "";
}

bool ArgParser::parse(int argc, const char* const* argv, std::vector<std::string>& positional,
                      std::size_t min_positional, std::size_t max_positional) {
  positional.clear();
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::fputs(help_.c_str(), stdout);
      return false;
    }
    if (arg.size() > 1 && arg[0] == '-' && !(arg[1] >= '0' && arg[1] <= '9')) {
      std::string value;
      bool has_inline_value = false;
      if (const auto eq = arg.find('='); eq != std::string::npos) {  // --name=value
        value = arg.substr(eq + 1);
        arg = arg.substr(0, eq);
        has_inline_value = true;
      }
      const Spec* spec = nullptr;
      for (const auto& s : specs_) {
        if (s.name == arg) spec = &s;
      }
      if (spec == nullptr) throw UsageError("unknown option " + arg + suggestion(arg));
      if (spec->flag != nullptr) {
        if (has_inline_value) throw UsageError(arg + " takes no value");
        *spec->flag = true;
      } else {
        if (!has_inline_value) {
          if (i + 1 >= argc) throw UsageError(arg + " needs a value");
          value = argv[++i];
        }
        *spec->value = value;
      }
      continue;
    }
    positional.push_back(arg);
  }
  if (positional.size() < min_positional || positional.size() > max_positional) {
    const std::string expected =
        min_positional == max_positional
            ? std::to_string(min_positional)
            : std::to_string(min_positional) + " to " + std::to_string(max_positional);
    throw UsageError("expected " + expected + " argument(s), got " +
                     std::to_string(positional.size()));
  }
  return true;
}

long parse_long(const std::string& option, const std::string& value, long lo, long hi) {
  char* end = nullptr;
  const long v = std::strtol(value.c_str(), &end, 10);
  if (value.empty() || *end != '\0' || v < lo || v > hi) {
    throw UsageError(option + " expects an integer in [" + std::to_string(lo) + ", " +
                     std::to_string(hi) + "], got '" + value + "'");
  }
  return v;
}

double parse_double(const std::string& option, const std::string& value, double lo, double hi) {
  char* end = nullptr;
  const double v = std::strtod(value.c_str(), &end);
  if (value.empty() || *end != '\0' || !(v >= lo && v <= hi)) {
    throw UsageError(option + " expects a number in [" + std::to_string(lo) + ", " +
                     std::to_string(hi) + "], got '" + value + "'");
  }
  return v;
}

int run_tool(const std::string& program, const std::function<int()>& body) {
  try {
    return body();
  } catch (const UsageError& e) {
    std::fprintf(stderr, "%s: %s\nTry '%s --help'.\n", program.c_str(), e.what(), program.c_str());
    return 2;
  } catch (const std::exception& e) {
    // dslo::Error prefixes "dslo: "; the program name already says where the message is from.
    std::string what = e.what();
    if (what.rfind("dslo: ", 0) == 0) what = what.substr(6);
    std::fprintf(stderr, "%s: error: %s\n", program.c_str(), what.c_str());
    return 1;
  }
}

}  // namespace dslo::tools
