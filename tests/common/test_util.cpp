#include "test_util.h"

#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <filesystem>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace omniloc::test {

namespace fs = std::filesystem;

std::string temp_dir(const std::string& tag) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = info ? std::string(info->test_suite_name()) + "." + info->name() : "global";
  if (!tag.empty()) name += "." + tag;
  for (char& c : name)
    if (c == '/' || c == ' ') c = '_';
  const fs::path dir = fs::path(OMNILOC_TEST_TMP) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

namespace {
std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'') out += "'\\''";
    else out += c;
  }
  return out + "'";
}

int run_capture(const std::string& command, std::string* output) {
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (!pipe) return -1;
  std::array<char, 4096> buf;
  std::string out;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0) out.append(buf.data(), n);
  const int status = pclose(pipe);
  if (output) *output = out;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}
}  // namespace

std::string run_python(const std::string& script, const std::vector<std::string>& args) {
  std::string cmd = "/usr/bin/python3 " + shell_quote(std::string(OMNILOC_TEST_PY_DIR) + "/" + script);
  for (const auto& a : args) cmd += " " + shell_quote(a);
  std::string out;
  const int rc = run_capture(cmd, &out);
  EXPECT_EQ(rc, 0) << "python oracle failed: " << cmd << "\n" << out;
  return out;
}

bool have_torch() {
  static const bool ok = run_capture("/usr/bin/python3 -c 'import torch, torchvision'", nullptr) == 0;
  return ok;
}

int run_omniloc(const std::vector<std::string>& args, std::string* output) {
  std::string cmd = shell_quote(OMNILOC_BIN);
  for (const auto& a : args) cmd += " " + shell_quote(a);
  return run_capture(cmd, output);
}

::testing::AssertionResult all_close(const std::vector<float>& actual, const std::vector<float>& expected,
                                     double atol, double rtol) {
  if (actual.size() != expected.size())
    return ::testing::AssertionFailure() << "size " << actual.size() << " vs expected " << expected.size();
  double worst = -1;
  size_t worst_i = 0;
  size_t bad = 0;
  for (size_t i = 0; i < actual.size(); ++i) {
    const double a = actual[i], e = expected[i];
    const double err = std::fabs(a - e);
    const double lim = atol + rtol * std::fabs(e);
    if (!(err <= lim) || std::isnan(a) != std::isnan(e)) {
      ++bad;
      if (err - lim > worst || std::isnan(err)) {
        worst = std::isnan(err) ? 1e300 : err - lim;
        worst_i = i;
      }
    }
  }
  if (bad == 0) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << bad << " of " << actual.size() << " elements differ; worst at " << worst_i
                                       << ": " << actual[worst_i] << " vs expected " << expected[worst_i]
                                       << " (atol " << atol << ", rtol " << rtol << ")";
}

::testing::AssertionResult all_close(const Tensor& actual, const Tensor& expected, double atol, double rtol) {
  if (actual.shape() != expected.shape())
    return ::testing::AssertionFailure() << "shape " << shape_to_string(actual.shape()) << " vs expected "
                                         << shape_to_string(expected.shape());
  return all_close(actual.to_vector(), expected.to_vector(), atol, rtol);
}

::testing::AssertionResult close_to_scale(const Tensor& actual, const Tensor& expected, double tol) {
  if (actual.shape() != expected.shape())
    return ::testing::AssertionFailure() << "shape " << shape_to_string(actual.shape()) << " vs expected "
                                         << shape_to_string(expected.shape());
  const auto a = actual.to_vector(), e = expected.to_vector();
  double scale = 1.0, max_diff = 0.0;
  size_t at = 0;
  for (float v : e) scale = std::max(scale, static_cast<double>(std::fabs(v)));
  for (size_t i = 0; i < a.size(); ++i) {
    const double d = std::fabs(static_cast<double>(a[i]) - e[i]);
    if (!(d <= max_diff)) {
      max_diff = std::isnan(d) ? 1e300 : d;
      at = i;
    }
  }
  if (max_diff <= tol * scale) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "max |diff| " << max_diff << " at " << at << " (" << a[at] << " vs "
                                       << e[at] << ") exceeds " << tol << " x " << scale;
}

Tensor oracle(const SafetensorsFile& file, const std::string& name) {
  const RawTensor* t = file.find(name);
  if (!t) throw std::runtime_error("oracle file lacks " + name);
  return t->to_float_tensor();
}

int64_t argmax_row(const Tensor& t, int64_t row) {
  const int64_t c = t.size(1);
  const auto v = t.to_vector();
  int64_t best = 0;
  for (int64_t j = 1; j < c; ++j)
    if (v[row * c + j] > v[row * c + best]) best = j;
  return best;
}

double cosine_similarity(const Tensor& a, const Tensor& b) {
  const std::vector<float> va = a.to_vector(), vb = b.to_vector();
  double ab = 0, aa = 0, bb = 0;
  for (size_t i = 0; i < va.size() && i < vb.size(); ++i) {
    ab += double(va[i]) * vb[i];
    aa += double(va[i]) * va[i];
    bb += double(vb[i]) * vb[i];
  }
  return ab / std::sqrt(aa * bb);
}

std::vector<uint8_t> read_file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<uint8_t>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

void write_file_bytes(const std::string& path, const std::vector<uint8_t>& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}

}  // namespace omniloc::test
