// `omniloc infer`: one forward pass of an omniloc model file on an image or a float32 NCHW .npy batch; writes
// the logits and descriptors as .npy and prints the top classes (softmax probabilities).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <numeric>

#include "engine/autograd.h"
#include "engine/npy.h"
#include "engine/ops.h"
#include "imaging/image.h"
#include "imaging/resize.h"
#include "models/model_file.h"
#include "tools/cli.h"

namespace {

using omniloc::Tensor;

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// The network input: a .npy is taken as is ([N, 3, H, W] or [3, H, W]); an image is resized to the model's
// input size (bilinear, align_corners=False), scaled to [0, 1] and normalised as the model file says.
Tensor load_input(const std::string& path, const omniloc::ModelMetadata& meta) {
  if (ends_with(path, ".npy")) {
    Tensor x = omniloc::read_npy(path);
    if (x.dim() == 3) x = x.view({1, x.size(0), x.size(1), x.size(2)});
    if (x.dim() != 4 || x.size(1) != 3 || x.size(0) < 1)
      throw std::invalid_argument("input " + path + ": shape " + omniloc::shape_to_string(x.shape()) +
                                  ", expected [N, 3, H, W] or [3, H, W] float32");
    return x;
  }
  omniloc::Image img = omniloc::read_image(path);
  if (img.width != meta.input_width || img.height != meta.input_height)
    img = omniloc::resize_bilinear(img, meta.input_width, meta.input_height);
  const auto norm = meta.normalization == "imagenet" ? omniloc::Normalization::ImageNet : omniloc::Normalization::None;
  Tensor x = omniloc::image_to_tensor(img, norm);
  return x.view({1, 3, x.size(1), x.size(2)});
}

int run_infer(const std::vector<std::string>& args) {
  omniloc::cli::ArgParser parsed(args, {"model", "input", "logits", "descriptor", "threads", "top", "precision", "winograd"}, {"json", "int8-linear"});
  if (!parsed.positionals().empty()) throw omniloc::cli::UsageError("unexpected argument " + parsed.positionals()[0]);
  omniloc::cli::apply_threads(parsed);
  omniloc::cli::apply_precision(parsed);
  omniloc::cli::apply_winograd(parsed);
  omniloc::cli::apply_int8_linear(parsed);
  const std::string model_path = parsed.required("model");
  const std::string input_path = parsed.required("input");
  const int top = parsed.get_int("top", 3);
  if (top < 1) throw omniloc::cli::UsageError("--top must be at least 1");

  omniloc::LoadedModel model = omniloc::load_model(model_path);
  // One forward pass: pack the weights layer by layer and drop the plain copies they replace, so the
  // process holds about one copy of the weights (issue 7's memory target).
  model.net->prepare_inference();
  const Tensor x = load_input(input_path, model.meta);
  omniloc::NoGradGuard no_grad;
  const auto start = std::chrono::steady_clock::now();
  omniloc::BackboneOutput out = model.net->forward(x);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (auto p = parsed.optional("logits")) omniloc::write_npy(*p, out.logits);
  if (auto p = parsed.optional("descriptor")) omniloc::write_npy(*p, out.descriptor);

  const Tensor probs = omniloc::ops::softmax(out.logits);
  const int64_t n = probs.size(0), classes = probs.size(1);
  const std::vector<float> p = probs.to_vector();
  const int k = static_cast<int>(std::min<int64_t>(top, classes));
  auto class_name = [&](int64_t c) {
    return c < static_cast<int64_t>(model.meta.class_names.size()) ? model.meta.class_names[c]
                                                                   : "class " + std::to_string(c);
  };
  nlohmann::json results = nlohmann::json::array();
  for (int64_t i = 0; i < n; ++i) {
    std::vector<int64_t> order(classes);
    std::iota(order.begin(), order.end(), 0);
    std::partial_sort(order.begin(), order.begin() + k, order.end(),
                      [&](int64_t a, int64_t b) { return p[i * classes + a] > p[i * classes + b]; });
    nlohmann::json row = nlohmann::json::array();
    for (int j = 0; j < k; ++j)
      row.push_back({{"class", order[j]}, {"name", class_name(order[j])}, {"probability", p[i * classes + order[j]]}});
    results.push_back({{"index", i}, {"top", row}});
  }
  if (parsed.flag("json")) {
    nlohmann::json j = {{"model", model_path},
                        {"arch", model.meta.arch},
                        {"input", input_path},
                        {"input_shape", x.shape()},
                        {"num_classes", model.meta.num_classes},
                        {"descriptor_size", out.descriptor.size(1)},
                        {"forward_seconds", seconds},
                        {"results", results}};
    if (auto q = parsed.optional("logits")) j["logits"] = *q;
    if (auto q = parsed.optional("descriptor")) j["descriptor"] = *q;
    std::printf("%s\n", j.dump().c_str());
  } else {
    std::printf("%s (%s), input %s %s, forward %.3f s\n", model_path.c_str(), model.meta.arch.c_str(),
                input_path.c_str(), omniloc::shape_to_string(x.shape()).c_str(), seconds);
    for (const auto& r : results) {
      std::printf("[%lld]", static_cast<long long>(r["index"].get<int64_t>()));
      for (const auto& t : r["top"])
        std::printf("  %s %.4f", t["name"].get<std::string>().c_str(), t["probability"].get<double>());
      std::printf("\n");
    }
  }
  return 0;
}

const omniloc::cli::Command kInfer{
    {"infer", "run a model file on an image or a .npy batch: top classes, logits and descriptors",
     "usage: omniloc infer --model M.safetensors --input X [--logits L.npy] [--descriptor D.npy]\n"
     "                     [--json] [--threads T] [--top K] [--precision fp32|bf16] [--winograd on|lean|off]\n"
     "                     [--int8-linear]\n"
     "  X is a JPEG/PNG image (resized to the model's input size, RGB / 255, normalised as the model file\n"
     "  says) or a float32 .npy of shape [N, 3, H, W] or [3, H, W] taken as the network input unchanged.\n"
     "  --logits / --descriptor write float32 .npy, batch first. Prints the top K classes (default 3) with\n"
     "  softmax probabilities; --json prints one JSON object instead. --precision bf16: GEMM convolutions and\n"
     "  linear layers in bfloat16 with FP32 sums (AVX512_BF16). --winograd off: 3x3 and 5x5 stride-1\n"
     "  convolutions by im2col GEMM instead of Winograd (slower; their weights 16/9 to 4x smaller); lean:\n"
     "  Winograd with its transformed weights made at each forward from the plain ones (as little memory as\n"
     "  off, a few per cent slower than on). --int8-linear: the linear layers in INT8 (weights with a scale per\n"
     "  output row, inputs with a scale per 64 at each call, int32 dot products, FP32 sums of the groups; a quarter\n"
     "  of FP32's bytes: AlexNet's classifier 218 -> 55 MB); the convolutions keep --precision.",
     run_infer}};

}  // namespace
