// expected_state_dict against torchvision's key lists, the model file round trip (omniloc -> PyTorch strict
// load -> same logits), .npy round trips with NumPy, and the errors of bad files.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "engine/autograd.h"
#include "engine/npy.h"
#include "engine/random.h"
#include "engine/safetensors.h"
#include "layers/conv2d.h"
#include "models/backbone.h"
#include "models/model_file.h"
#include "models/state_dict.h"
#include "test_util.h"

namespace omniloc {
namespace {

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(StateDict, ExpectedKeysEqualTorchvisionsListsExactly) {
  for (const std::string arch : {"alexnet", "resnet152", "resnext101_64x4d", "mobilenet_v3_large"}) {
    SCOPED_TRACE(arch);
    const std::string path = std::string(OMNILOC_SOURCE_DIR) + "/../shared/arch-keys/" + arch + ".keys.txt";
    std::string want = read_text(path);
    ASSERT_FALSE(want.empty()) << "cannot read " << path;
    want = want.substr(want.find('\n') + 1);  // drop the "# arch ..." summary line
    auto net = create_backbone(arch, 9);
    EXPECT_EQ(format_state_entries(expected_state_dict(*net)), want);
  }
}

TEST(ModelFile, SavedModelLoadsInPyTorchStrictAndGivesTheSameLogits) {
  ASSERT_TRUE(test::have_torch());
  const std::string dir = test::temp_dir();
  Rng rng(9);
  std::string spec = "{\"models\": [";
  const std::vector<std::string> archs = {"resnet18", "mobilenet_v3_large"};
  std::vector<Tensor> logits;
  for (size_t i = 0; i < archs.size(); ++i) {
    auto net = create_backbone(archs[i], 5);
    net->reset_parameters(100 + i);
    // A trained-looking state: one training pass moves the running stats and counts a batch.
    net->train();
    net->forward(Tensor::uniform({2, 3, 64, 96}, rng, 0.0f, 1.0f));
    clear_tape();
    net->eval();
    const Tensor x = Tensor::uniform({2, 3, 64, 96}, rng, 0.0f, 1.0f);
    {
      NoGradGuard g;
      logits.push_back(net->forward(x).logits);
    }
    ModelMetadata meta{.arch = archs[i], .num_classes = 5, .class_names = {"a", "b", "c", "d", "e"},
                       .input_height = 64, .input_width = 96};
    const std::string file = dir + "/" + archs[i] + ".safetensors", input = dir + "/in" + std::to_string(i) + ".safetensors";
    save_model(file, *net, meta);
    SafetensorsFile io;
    io.tensors.emplace_back("x", RawTensor::from_tensor(x));
    write_safetensors(input, io);
    spec += std::string(i ? "," : "") + "{\"file\": \"" + file + "\", \"input\": \"" + input + "\"}";
    // And it loads back here with the same metadata and outputs.
    LoadedModel back = load_model(file);
    EXPECT_EQ(back.meta.class_names, meta.class_names);
    EXPECT_EQ(back.meta.input_width, 96);
    NoGradGuard g;
    EXPECT_TRUE(test::close_to_scale(back.net->forward(x).logits, logits.back(), 1e-6));
  }
  spec += "]}";
  std::ofstream(dir + "/spec.json") << spec;
  test::run_python("ref_models.py", {"load", dir + "/spec.json", dir});
  for (size_t i = 0; i < archs.size(); ++i) {
    SCOPED_TRACE(archs[i]);
    const auto f = read_safetensors(dir + "/load_" + std::to_string(i) + ".safetensors");
    // PyTorch's eval forward of the same weights (BN unfolded there): 1e-4 of scale as the parity tests.
    EXPECT_TRUE(test::close_to_scale(logits[i], f.find("logits")->to_float_tensor(), 1e-4));
  }
}

TEST(ModelFile, ErrorsNameTheFileAndListBadKeys) {
  const std::string dir = test::temp_dir();
  auto net = create_backbone("mobilenet_v3_small", 3);
  SafetensorsFile f = state_dict_to_safetensors(*net, model_metadata_strings({.arch = "mobilenet_v3_small", .num_classes = 3}));
  f.tensors.erase(f.tensors.begin());                       // drop features.0.0.weight
  f.tensors.back().second = RawTensor::from_tensor(Tensor::zeros({4}));  // classifier.3.bias: wrong shape
  f.tensors.emplace_back("bogus.weight", RawTensor::from_tensor(Tensor::zeros({1})));
  write_safetensors(dir + "/bad.safetensors", f);
  try {
    load_model(dir + "/bad.safetensors");
    FAIL() << "loaded a bad file";
  } catch (const std::invalid_argument& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(dir + "/bad.safetensors"), std::string::npos) << m;
    EXPECT_NE(m.find("features.0.0.weight"), std::string::npos) << m;
    EXPECT_NE(m.find("bogus.weight"), std::string::npos) << m;
    EXPECT_NE(m.find("classifier.3.bias (expected [3] float32, got [4] F32)"), std::string::npos) << m;
  }
  SafetensorsFile no_meta = state_dict_to_safetensors(*net);
  write_safetensors(dir + "/nometa.safetensors", no_meta);
  EXPECT_THROW(load_model(dir + "/nometa.safetensors"), std::invalid_argument);
}

TEST(ModelFile, LoadsTensorByTensorInAnyFloatDtypeAndInferenceOnlyRefusesExport) {
  const std::string dir = test::temp_dir();
  const ModelMetadata meta{.arch = "mobilenet_v3_small", .num_classes = 3, .input_height = 32, .input_width = 64};
  auto net = create_backbone("mobilenet_v3_small", 3);
  net->reset_parameters(3);
  // Non-trivial BatchNorm statistics and a counter, so every kind of tensor is checked.
  Rng rng(4);
  for (auto& [name, t] : net->named_buffers())
    if (name.find("running_var") != std::string::npos) t->copy_(Tensor::uniform(t->shape(), rng, 0.5f, 2.0f));
    else if (name.find("running_mean") != std::string::npos) t->copy_(Tensor::randn(t->shape(), rng, 0.0f, 0.1f));
    else t->fill_(7.0f);
  net->eval();
  save_model(dir + "/m.safetensors", *net, meta);
  // Half precision too: the streaming loader converts a tensor at a time.
  SafetensorsFile half = state_dict_to_safetensors(*net, model_metadata_strings(meta));
  for (auto& [name, raw] : half.tensors)
    if (raw.dtype == DType::F32) raw = RawTensor::from_tensor(raw.to_float_tensor(), DType::F16);
  write_safetensors(dir + "/half.safetensors", half);

  LoadedModel loaded = load_model(dir + "/m.safetensors");
  LoadedModel loaded_half = load_model(dir + "/half.safetensors");
  auto mine = net->named_tensors();
  auto theirs = loaded.net->named_tensors();
  auto halves = loaded_half.net->named_tensors();
  ASSERT_EQ(mine.size(), theirs.size());
  for (size_t i = 0; i < mine.size(); ++i) {
    EXPECT_EQ(mine[i].second->to_vector(), theirs[i].second->to_vector()) << mine[i].first;  // bit for bit
    EXPECT_EQ(halves[i].second->to_vector(), half.find(mine[i].first)->to_float_tensor().to_vector())
        << mine[i].first;
  }

  Rng xr(9);
  const Tensor x = Tensor::uniform({1, 3, 32, 64}, xr, 0.0f, 1.0f);
  NoGradGuard no_grad;
  const Tensor want = net->forward(x).logits;
  EXPECT_EQ(loaded.net->forward(x).logits.to_vector(), want.to_vector());
  loaded.net->prepare_inference();
  // The same kernels on the same folded weights (the squeeze-excitation convs' GEMV on their plain weights
  // too): the same bits.
  EXPECT_EQ(loaded.net->forward(x).logits.to_vector(), want.to_vector());
  for (auto& [name, m] : loaded.net->named_modules()) {
    if (auto* c = dynamic_cast<Conv2d*>(m)) {
      // A squeeze-excitation's convs keep their plain weights (for the GEMV, Conv2dConfig::vector_input) and
      // pack nothing; panels or the BN-folded copy replace every other conv weight.
      EXPECT_EQ(c->weight.has_storage(), c->config().vector_input) << name;
    }
  }
  EXPECT_THROW(save_model(dir + "/again.safetensors", *loaded.net, meta), std::logic_error);
  EXPECT_THROW(loaded.net->train(), std::logic_error);
  EXPECT_THROW(loaded.net->reset_parameters(1), std::logic_error);
}

TEST(Npy, RoundTripsAndRejectsWhatItCannotRead) {
  const std::string dir = test::temp_dir();
  Rng rng(2);
  const Tensor t = Tensor::randn({2, 3, 4, 5}, rng);
  write_npy(dir + "/t.npy", t);
  const Tensor back = read_npy(dir + "/t.npy");
  EXPECT_EQ(back.shape(), t.shape());
  EXPECT_EQ(back.to_vector(), t.to_vector());
  write_npy(dir + "/s.npy", Tensor::full({}, 2.5f));
  EXPECT_EQ(read_npy(dir + "/s.npy").shape(), Shape{});
  std::vector<uint8_t> bytes = serialize_npy(t);
  bytes.resize(bytes.size() - 4);  // truncated data
  EXPECT_THROW(parse_npy(bytes.data(), bytes.size(), "cut"), NpyError);
  std::string h = "\x93NUMPY\x01\x00";
  std::string dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), }\n";
  h += static_cast<char>(dict.size());
  h += '\0';
  h += dict + std::string(8, '\0');
  EXPECT_THROW(parse_npy(reinterpret_cast<const uint8_t*>(h.data()), h.size(), "f8"), NpyError);
  EXPECT_THROW(read_npy(dir + "/missing.npy"), NpyError);
}

TEST(InferCommand, WritesTheNetworksLogitsAndDescriptorsAndReportsBadInput) {
  const std::string dir = test::temp_dir();
  Rng rng(12);
  auto net = create_backbone("mobilenet_v3_small", 4);
  net->reset_parameters(7);
  net->eval();
  save_model(dir + "/m.safetensors", *net, {.arch = "mobilenet_v3_small", .num_classes = 4, .input_height = 64,
                                            .input_width = 96});
  const Tensor x = Tensor::uniform({2, 3, 64, 96}, rng, 0.0f, 1.0f);
  write_npy(dir + "/x.npy", x);
  std::string out;
  ASSERT_EQ(test::run_omniloc({"infer", "--model", dir + "/m.safetensors", "--input", dir + "/x.npy", "--logits",
                               dir + "/l.npy", "--descriptor", dir + "/d.npy", "--json", "--top", "2"},
                              &out),
            0)
      << out;
  EXPECT_NE(out.find("\"arch\":\"mobilenet_v3_small\""), std::string::npos) << out;
  BackboneOutput ref;
  {
    NoGradGuard g;
    ref = net->forward(x);
  }
  // Same code, same weights (loaded from the file): equal up to float32 noise of thread scheduling.
  EXPECT_TRUE(test::close_to_scale(read_npy(dir + "/l.npy"), ref.logits, 1e-6));
  EXPECT_TRUE(test::close_to_scale(read_npy(dir + "/d.npy"), ref.descriptor, 1e-6));
  write_npy(dir + "/bad.npy", Tensor::zeros({2, 4, 8, 8}));
  EXPECT_NE(test::run_omniloc({"infer", "--model", dir + "/m.safetensors", "--input", dir + "/bad.npy"}, &out), 0);
  EXPECT_NE(out.find("expected [N, 3, H, W]"), std::string::npos) << out;
  EXPECT_NE(test::run_omniloc({"infer", "--model", dir + "/missing.safetensors", "--input", dir + "/x.npy"}, &out), 0);
}

}  // namespace
}  // namespace omniloc
