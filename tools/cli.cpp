#include "tools/cli.h"

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <optional>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/linear_int8.h"
#include "engine/threading.h"

namespace omniloc::cli {

namespace {
std::map<std::string, CommandSpec>& registry() {
  static std::map<std::string, CommandSpec> r;
  return r;
}

template <class T>
T parse_number(const std::string& name, const std::string& text) {
  T value{};
  const char* end = text.data() + text.size();
  auto [ptr, ec] = std::from_chars(text.data(), end, value);
  if (ec != std::errc() || ptr != end || text.empty())
    throw UsageError("--" + name + ": '" + text + "' is not a valid number");
  return value;
}
}  // namespace

Command::Command(CommandSpec spec) { registry()[spec.name] = std::move(spec); }

const std::map<std::string, CommandSpec>& commands() { return registry(); }

ArgParser::ArgParser(const std::vector<std::string>& args, const std::vector<std::string>& options,
                     const std::vector<std::string>& flags) {
  auto is = [](const std::vector<std::string>& v, const std::string& s) {
    return std::find(v.begin(), v.end(), s) != v.end();
  };
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a.size() > 2 && a.rfind("--", 0) == 0) {
      std::string name = a.substr(2), value;
      const auto eq = name.find('=');
      const bool inline_value = eq != std::string::npos;
      if (inline_value) {
        value = name.substr(eq + 1);
        name = name.substr(0, eq);
      }
      if (is(flags, name)) {
        if (inline_value) throw UsageError("--" + name + " takes no value");
        flags_set_.push_back(name);
      } else if (is(options, name)) {
        if (!inline_value) {
          if (i + 1 >= args.size()) throw UsageError("--" + name + " needs a value");
          value = args[++i];
        }
        values_[name] = value;
      } else {
        throw UsageError("unknown option --" + name);
      }
    } else {
      positionals_.push_back(a);
    }
  }
}

bool ArgParser::has(const std::string& name) const { return values_.count(name) > 0; }

std::string ArgParser::get(const std::string& name, const std::string& fallback) const {
  auto it = values_.find(name);
  return it == values_.end() ? fallback : it->second;
}

std::string ArgParser::required(const std::string& name) const {
  auto it = values_.find(name);
  if (it == values_.end()) throw UsageError("missing required option --" + name);
  return it->second;
}

std::optional<std::string> ArgParser::optional(const std::string& name) const {
  auto it = values_.find(name);
  if (it == values_.end()) return std::nullopt;
  return it->second;
}

int ArgParser::get_int(const std::string& name, int fallback) const {
  auto it = values_.find(name);
  return it == values_.end() ? fallback : parse_number<int>(name, it->second);
}

int64_t ArgParser::get_int64(const std::string& name, int64_t fallback) const {
  auto it = values_.find(name);
  return it == values_.end() ? fallback : parse_number<int64_t>(name, it->second);
}

double ArgParser::get_double(const std::string& name, double fallback) const {
  auto it = values_.find(name);
  if (it == values_.end()) return fallback;
  try {
    size_t used = 0;
    const double v = std::stod(it->second, &used);
    if (used != it->second.size()) throw std::invalid_argument("trailing");
    return v;
  } catch (const std::exception&) {
    throw UsageError("--" + name + ": '" + it->second + "' is not a valid number");
  }
}

bool ArgParser::flag(const std::string& name) const {
  return std::find(flags_set_.begin(), flags_set_.end(), name) != flags_set_.end();
}

void apply_precision(const ArgParser& args) {
  if (!args.has("precision")) return;
  const std::string name = args.get("precision", "fp32");
  const std::optional<kernels::Precision> p = kernels::parse_precision(name);
  if (!p) throw UsageError("--precision: '" + name + "' is not fp32 or bf16");
  if (*p == kernels::Precision::Bf16 && !kernels::bf16_hardware())
    std::fprintf(stderr, "warning: this CPU has no AVX512_BF16; --precision bf16 runs a plain loop with the same "
                         "rounding, much slower than fp32\n");
  kernels::set_packing_precision(*p);
}

void apply_winograd(const ArgParser& args) {
  if (!args.has("winograd")) return;
  const std::string v = args.get("winograd", "on");
  if (v != "on" && v != "off" && v != "lean")
    throw UsageError("--winograd: '" + v + "' is not on, lean or off");
  kernels::set_conv_winograd(v != "off");
  kernels::set_conv_winograd_lean(v == "lean");
}

void apply_int8_linear(const ArgParser& args) {
  if (args.flag("int8-linear")) kernels::set_linear_int8(true);
}

void apply_threads(const ArgParser& args) {
  if (args.has("threads")) {
    const int t = args.get_int("threads", 1);
    if (t < 1) throw UsageError("--threads must be at least 1");
    set_num_threads(t);
  }
}

}  // namespace omniloc::cli
