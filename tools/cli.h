// The omniloc command line: each tools/cmd_<name>.cpp defines one subcommand and registers it with
//   static const omniloc::cli::Command kCommand{{ .name = "flops", .summary = "...", .usage = "...",
//                                                .run = run_flops }};
// Arguments are parsed with ArgParser, which rejects unknown options with a clear message.
#pragma once

#include <functional>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace omniloc::cli {

// Thrown for bad arguments: main() prints the message and the command's usage and exits with 2.
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CommandSpec {
  std::string name;
  std::string summary;  // one line, for `omniloc --help`
  std::string usage;    // full help text, for `omniloc NAME --help`
  std::function<int(const std::vector<std::string>& args)> run;  // args exclude the command name
};

struct Command {
  explicit Command(CommandSpec spec);
};

const std::map<std::string, CommandSpec>& commands();

// --key value / --key=value options, --flag switches and positionals.
class ArgParser {
 public:
  // `options` take a value, `flags` do not. Names are given without the leading dashes.
  ArgParser(const std::vector<std::string>& args, const std::vector<std::string>& options,
            const std::vector<std::string>& flags = {});

  bool has(const std::string& name) const;
  std::string get(const std::string& name, const std::string& fallback) const;
  std::string required(const std::string& name) const;
  std::optional<std::string> optional(const std::string& name) const;
  int get_int(const std::string& name, int fallback) const;
  int64_t get_int64(const std::string& name, int64_t fallback) const;
  double get_double(const std::string& name, double fallback) const;
  bool flag(const std::string& name) const;
  const std::vector<std::string>& positionals() const { return positionals_; }

 private:
  std::map<std::string, std::string> values_;
  std::vector<std::string> flags_set_;
  std::vector<std::string> positionals_;
};

// Applies --threads (if given) to the engine's thread count.
void apply_threads(const ArgParser& args);
// Applies --precision fp32|bf16 (if given): the precision the model's convolutions pack their weights in
// (engine/kernels/gemm_bf16.h). Call it before the model runs its first inference.
void apply_precision(const ArgParser& args);
// Applies --winograd on|off (if given): whether the inference path may run 3x3 stride-1 convolutions by
// Winograd F(2x2, 3x3) (engine/kernels/conv2d_winograd.h; on by default, OMNILOC_WINOGRAD=0 switches it off
// for any program). Off keeps the im2col GEMM and 16/9 less memory for those layers' weights.
void apply_winograd(const ArgParser& args);
// Applies the --int8-linear flag (if given): inference Linear layers quantise their weights to INT8, per-row
// scales, FP32 activations (engine/kernels/linear_int8.h; OMNILOC_LINEAR_INT8=1 for any program). The
// convolutions keep --precision. Call it before the model runs its first inference.
void apply_int8_linear(const ArgParser& args);

}  // namespace omniloc::cli
