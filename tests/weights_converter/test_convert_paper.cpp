// The paper's six backbones through the converter and `omniloc infer` (issue 4): alexnet, resnet152,
// resnext101_64x4d, mobilenet_v3_large, efficientnet_v2_l and convnext_large, with torchvision random weights,
// saved in the zip format, the legacy format, as a whole pickled model and as safetensors. All four convert to
// byte-identical omniloc models (the SHA-256 of each output), holding the checkpoint's tensors bit for bit
// (num_batches_tracked above 2^24 included) under torchvision's keys in arch-keys order; `omniloc infer
// --logits --descriptor` on the converted model at 3x128x512 matches float64 PyTorch.
//
// The checkpoints are up to 748 MB each (ConvNeXt-L), so tests/python/ref_checkpoints.py --paper does the
// file work as it goes: per model it writes the four formats one after another, runs `omniloc convert` on each
// at once and deletes it, keeps only the zip-converted model, compares it with the state_dict through a memory
// map, runs `omniloc infer` on it and deletes it; paper_manifest.json records exit codes, outputs, hashes, the
// model's names and metadata, and the names whose bytes differ. Peak disk: three files of the largest model
// (~2.3 GB). This test asserts on all of it and compares the .npy outputs with the reference.
//
// Weights: ref_models2.randomise, the well-conditioned draw of the EfficientNetV2 / ConvNeXt parity test (every
// bias and affine random, BN statistics calibrated at 128x512 and mildly perturbed, small branch-closing
// gammas, unit-gain Linear weights, gain 4 on the logits layer: logits 2..13, descriptors O(1)). Reference:
// PyTorch in float64; the oracle refuses a draw on which float32 PyTorch is > 2e-5 x max(1, max|ref|) off it
// (measured 4e-7..5e-6) or whose outputs reach 1e3. Tolerance: the max|diff| <= 1e-4 x max(1, max|ref|)
// and the same top-1 (float32 summation order and BN folding drift a few 1e-6 relative per layer over up to
// ~150 layers; a wrong tensor or mapping is O(1e-2..1) of the scale). Measured: 1.5e-7..7.8e-6.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "common/test_util.h"
#include "engine/npy.h"
#include "engine/safetensors.h"

namespace omniloc {
namespace {

const std::vector<std::string> kPaperArchs = {"alexnet",           "resnet152",         "resnext101_64x4d",
                                              "mobilenet_v3_large", "efficientnet_v2_l", "convnext_large"};
// The global descriptor sizes (the flattened global average pool).
const std::map<std::string, int64_t> kDescriptorSize = {{"alexnet", 9216},          {"resnet152", 2048},
                                                        {"resnext101_64x4d", 2048}, {"mobilenet_v3_large", 960},
                                                        {"efficientnet_v2_l", 1280}, {"convnext_large", 1536}};
const std::vector<std::string> kFormats = {"zip.pth", "legacy.pth", "whole.pth", "safetensors"};

// The worst |a - b| relative to max(1, max|b|), for the log (close_to_scale does the asserting).
double relative_error(const Tensor& a, const Tensor& b) {
  const auto av = a.to_vector(), bv = b.to_vector();
  double scale = 1.0, worst = 0.0;
  for (float v : bv) scale = std::max(scale, static_cast<double>(std::fabs(v)));
  for (size_t i = 0; i < av.size() && i < bv.size(); ++i)
    worst = std::max(worst, std::fabs(static_cast<double>(av[i]) - bv[i]));
  return worst / scale;
}

std::vector<std::string> arch_key_names(const std::string& arch) {
  // CI lays shared/ beside the clone, as here.
  std::ifstream f(std::string(OMNILOC_SOURCE_DIR) + "/../shared/arch-keys/" + arch + ".keys.txt");
  EXPECT_TRUE(f.good()) << "missing shared/arch-keys/" << arch << ".keys.txt";
  std::vector<std::string> names;
  std::string line;
  while (std::getline(f, line))
    if (!line.empty() && line[0] != '#') names.push_back(line.substr(0, line.find(' ')));
  return names;
}

TEST(ConvertPaperBackbones, FourFormatsConvertIdenticallyAndInferMatchesPyTorch) {
  ASSERT_TRUE(test::have_torch());
  const std::string dir = test::temp_dir("convert_paper");
  std::string archs;
  for (const auto& a : kPaperArchs) archs += (archs.empty() ? "" : ",") + a;
  // Its output (the conditioning margins, seconds per model) goes to the log: this is the suite's biggest job.
  std::printf("%s", test::run_python("ref_checkpoints.py", {dir, "--paper", archs, "--omniloc", OMNILOC_BIN}).c_str());
  std::ifstream manifest_file(dir + "/paper_manifest.json");
  ASSERT_TRUE(manifest_file.good()) << "the oracle wrote no manifest";
  const nlohmann::json manifest = nlohmann::json::parse(manifest_file);

  for (const auto& arch : kPaperArchs) {
    SCOPED_TRACE(arch);
    const std::string tag = dir + "/paper_" + arch;
    ASSERT_TRUE(manifest.contains(arch));
    const auto& entry = manifest.at(arch);
    for (const auto& fmt : kFormats) {
      SCOPED_TRACE(fmt);
      ASSERT_TRUE(entry.contains(fmt));
      const auto& run = entry.at(fmt);
      const std::string log = run.at("log").get<std::string>();
      EXPECT_EQ(run.at("exit_code").get<int>(), 0) << log;
      EXPECT_NE(log.find("classifier: 9 classes, from the checkpoint"), std::string::npos) << log;
      EXPECT_EQ(run.at("sha256").get<std::string>().size(), 64u) << "no converted output";
      EXPECT_EQ(run.at("sha256"), entry.at("zip.pth").at("sha256")) << fmt << " converts differently from zip";
    }
    EXPECT_NE(entry.at("whole.pth").at("log").get<std::string>().find("(whole pickled model)"), std::string::npos);
    std::printf("%s: checkpoint %.0f MB (zip), model %.0f MB\n", arch.c_str(),
                entry.at("zip.pth").at("checkpoint_bytes").get<double>() / (1 << 20),
                entry.value("model_bytes", 0.0) / (1 << 20));

    // torchvision's keys in arch-keys order, with the checkpoint's dtypes, shapes and bytes, and the metadata.
    ASSERT_TRUE(entry.contains("model_tensors")) << "no converted model";
    EXPECT_EQ(entry.at("model_tensors").get<std::vector<std::string>>(), arch_key_names(arch));
    EXPECT_EQ(entry.at("differing_tensors").get<std::vector<std::string>>(), std::vector<std::string>{});
    const auto& meta = entry.at("model_metadata");
    EXPECT_EQ(meta.value("omniloc.arch", ""), arch);
    EXPECT_EQ(meta.value("omniloc.num_classes", ""), "9");
    EXPECT_EQ(meta.value("omniloc.input_size", ""), "3x128x512");
    EXPECT_EQ(meta.value("omniloc.normalization", ""), "none");

    const std::string infer_log = entry.at("infer").at("log").get<std::string>();
    ASSERT_EQ(entry.at("infer").at("exit_code").get<int>(), 0) << infer_log;
    EXPECT_NE(infer_log.find("\"arch\":\"" + arch + "\""), std::string::npos) << infer_log;
    const SafetensorsFile ref = read_safetensors(tag + ".ref.safetensors");
    const Tensor ref_logits = test::oracle(ref, "logits"), ref_descriptor = test::oracle(ref, "descriptor");
    const Tensor logits = read_npy(tag + ".logits.npy"), descriptor = read_npy(tag + ".descriptor.npy");
    ASSERT_EQ(test::oracle(ref, "input").shape(), (Shape{1, 3, 128, 512}));
    ASSERT_EQ(logits.shape(), (Shape{1, 9}));
    ASSERT_EQ(descriptor.shape(), ref_descriptor.shape());
    EXPECT_EQ(descriptor.size(1), kDescriptorSize.at(arch));
    EXPECT_TRUE(test::close_to_scale(logits, ref_logits, 1e-4));
    EXPECT_TRUE(test::close_to_scale(descriptor, ref_descriptor, 1e-4));
    EXPECT_EQ(test::argmax_row(logits, 0), test::argmax_row(ref_logits, 0));
    std::printf("%s: omniloc infer vs float64 PyTorch, logits %.2g, descriptor %.2g of max(1, max|ref|)\n",
                arch.c_str(), relative_error(logits, ref_logits), relative_error(descriptor, ref_descriptor));
  }
  // Nothing big is left behind: every checkpoint and converted model was deleted as soon as it was used.
  for (const auto& f : std::filesystem::directory_iterator(dir))
    EXPECT_LT(f.file_size(), 4u << 20) << f.path() << " left behind";
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace omniloc
