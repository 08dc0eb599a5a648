// Shared test helpers: running the PyTorch oracle, temporary folders, and the one tolerance rule.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/safetensors.h"
#include "engine/tensor.h"

namespace omniloc::test {

// A fresh, empty folder under the build tree's test_tmp/, unique per test (named after it).
std::string temp_dir(const std::string& tag = "");

// Runs `/usr/bin/python3 tests/python/<script> args...`; fails the test (with the script's output) on a
// non-zero exit. Returns the script's standard output.
std::string run_python(const std::string& script, const std::vector<std::string>& args);
// True if /usr/bin/python3 can import torch and torchvision (the oracle). Tests that need it fail, not skip,
// when it is missing: the oracle is a declared test dependency.
bool have_torch();

// Runs the omniloc CLI built in this tree; returns its exit code and fills `output` (stdout + stderr).
int run_omniloc(const std::vector<std::string>& args, std::string* output = nullptr);

// |a - b| <= atol + rtol * |b| element-wise (b is the reference). Reports the worst element.
::testing::AssertionResult all_close(const std::vector<float>& actual, const std::vector<float>& expected,
                                     double atol, double rtol);
::testing::AssertionResult all_close(const Tensor& actual, const Tensor& expected, double atol, double rtol);
// max |a - b| <= tol * max(1, max |b|): the backbones' rule (a relative tolerance on the output's scale).
::testing::AssertionResult close_to_scale(const Tensor& actual, const Tensor& expected, double tol);

// A tensor of an oracle's safetensors file as float32; throws naming the tensor when the oracle did not write it.
Tensor oracle(const SafetensorsFile& file, const std::string& name);
// The index of the largest entry of row `row` of a [N, C] tensor (the first on ties, as torch.argmax).
int64_t argmax_row(const Tensor& t, int64_t row);
// a . b / (|a| |b|) over all elements, in double: how issue 7 compares a lower precision's outputs to FP32's.
double cosine_similarity(const Tensor& a, const Tensor& b);

// Central differences of loss() in each of every `stride`-th entry of x (in double, x restored afterwards)
// against analytic[i]: |analytic - numeric| <= abs_tol + rel_tol * |numeric|.
struct CentralDifferences {
  double eps = 1e-5;
  double abs_tol = 0, rel_tol = 0;
  size_t stride = 1;
};
template <class T, class Loss>
void expect_central_differences(std::vector<double>& x, const std::vector<T>& analytic, Loss loss,
                                const CentralDifferences& c, const std::string& what = "x") {
  for (size_t i = 0; i < x.size(); i += c.stride) {
    const double keep = x[i];
    x[i] = keep + c.eps;
    const double up = loss();
    x[i] = keep - c.eps;
    const double down = loss();
    x[i] = keep;
    const double numeric = (up - down) / (2 * c.eps);
    EXPECT_NEAR(analytic[i], numeric, c.abs_tol + c.rel_tol * std::fabs(numeric)) << what << "[" << i << "]";
  }
}

std::vector<uint8_t> read_file_bytes(const std::string& path);
void write_file_bytes(const std::string& path, const std::vector<uint8_t>& bytes);

}  // namespace omniloc::test
