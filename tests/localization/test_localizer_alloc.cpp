// Issue 6: "no allocation per call after the first". Every global operator new of this test binary goes
// through a counter that counts only while g_counting is set (the flag is one relaxed atomic load, so the
// other localization tests pay nothing measurable). A Localizer is built on each backbone (see
// backbones_to_test: random weights, a 3x64x96 input, a 6-image map), localize(image, out) runs twice to
// warm the caches up, and then the next three calls must make exactly zero heap allocations (operator new,
// every variant, in any thread) with bit-identical results (same weights, same input, deterministic
// kernels: exact equality is the right tolerance).
#include <execinfo.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <new>

#include "engine/kernels/conv2d.h"
#include "engine/kernels/linear_int8.h"
#include "engine/random.h"
#include "localization/localizer.h"
#include "models/backbone.h"

namespace {

std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};
// OMNILOC_ALLOC_TRACE=1: print the call stack of every counted allocation to stderr (resolve the addresses
// with addr2line -f -C -e test_localization), to find what still allocates.
const bool g_trace = std::getenv("OMNILOC_ALLOC_TRACE") != nullptr;
thread_local bool t_in_trace = false;

void trace_allocation() {
  if (t_in_trace) return;
  t_in_trace = true;
  void* frames[24];
  const int n = backtrace(frames, 24);
  backtrace_symbols_fd(frames, n, 2);
  (void)!write(2, "--\n", 3);
  t_in_trace = false;
}

void* counted_alloc(std::size_t size, std::size_t align) {
  if (g_counting.load(std::memory_order_relaxed)) {
    g_allocations.fetch_add(1, std::memory_order_relaxed);
    if (g_trace) trace_allocation();
  }
  if (size == 0) size = 1;
  void* p = nullptr;
  if (align <= alignof(std::max_align_t)) {
    p = std::malloc(size);
  } else {
    // aligned_alloc wants a size that is a multiple of the alignment.
    p = std::aligned_alloc(align, (size + align - 1) / align * align);
  }
  return p;
}

}  // namespace

void* operator new(std::size_t size) {
  if (void* p = counted_alloc(size, 0)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) {
  if (void* p = counted_alloc(size, 0)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t size, const std::nothrow_t&) noexcept { return counted_alloc(size, 0); }
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept { return counted_alloc(size, 0); }
void* operator new(std::size_t size, std::align_val_t align) {
  if (void* p = counted_alloc(size, static_cast<std::size_t>(align))) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size, std::align_val_t align) {
  if (void* p = counted_alloc(size, static_cast<std::size_t>(align))) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t size, std::align_val_t align, const std::nothrow_t&) noexcept {
  return counted_alloc(size, static_cast<std::size_t>(align));
}
void* operator new[](std::size_t size, std::align_val_t align, const std::nothrow_t&) noexcept {
  return counted_alloc(size, static_cast<std::size_t>(align));
}
// malloc and aligned_alloc blocks are both released by free. GCC cannot see that the replaced operator new
// above returns malloc's blocks, and warns that free() does not match it: here it does.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
#pragma GCC diagnostic pop

namespace omniloc {
namespace {

constexpr int kHeight = 64, kWidth = 96, kRooms = 3;

// RAII: counts the allocations of its scope.
class AllocationCounter {
 public:
  AllocationCounter() {
    g_allocations.store(0);
    g_counting.store(true);
  }
  ~AllocationCounter() { g_counting.store(false); }
  long count() const { return g_allocations.load(); }
};

Localizer make_localizer(const std::string& arch) {
  LoadedModel model;
  model.net = create_backbone(arch, kRooms);  // initialised as torchvision does, with a fixed seed
  model.net->eval();
  model.meta.arch = arch;
  model.meta.num_classes = kRooms;
  model.meta.input_height = kHeight;
  model.meta.input_width = kWidth;
  VisualMap map(arch, model_fingerprint(*model.net), model.net->descriptor_size(), {"r0", "r1", "r2"});
  Rng rng(11);
  std::vector<float> d(static_cast<size_t>(model.net->descriptor_size()));
  for (int i = 0; i < 6; ++i) {
    for (auto& v : d) v = rng.uniform(0.0f, 1.0f);
    map.add({"map" + std::to_string(i) + ".jpeg", i % kRooms, float(i), float(2 * i)}, d.data());
  }
  return Localizer(std::move(model), std::move(map));
}

Image random_image(int width, int height, uint64_t seed) {
  Image img = Image::blank(width, height);
  Rng rng(seed);
  for (auto& p : img.pixels) p = static_cast<uint8_t>(rng.uniform(0.0f, 255.99f));
  return img;
}

void expect_same(const Localization& a, const Localization& b) {
  EXPECT_EQ(a.room, b.room);
  EXPECT_EQ(a.room_name, b.room_name);
  EXPECT_EQ(a.probability, b.probability);
  EXPECT_EQ(a.map_index, b.map_index);
  EXPECT_EQ(a.map_image, b.map_image);
  EXPECT_EQ(a.x, b.x);
  EXPECT_EQ(a.y, b.y);
  EXPECT_EQ(a.distance, b.distance);
  EXPECT_EQ(a.probabilities, b.probabilities);
}

void expect_no_allocation_once_warm(const std::string& arch) {
  SCOPED_TRACE(arch);
  Localizer loc = make_localizer(arch);
  // At the model's input size, as a robot's camera delivers it, and at twice it (the demo's 512x128 panoramas
  // for a 256x64 model): resized into the localizer's own buffer, which must not allocate either once warm.
  for (const int scale : {1, 2}) {
    const Image image = random_image(kWidth * scale, kHeight * scale, 5);
    Localization first, out;
    if (g_trace) trace_allocation();  // backtrace() loads its unwinder on first use: not while counting
    loc.localize(image, first);
    loc.localize(image, out);  // warm: caches and out's capacity are now sized
    ASSERT_GE(first.room, 0);
    ASSERT_GE(first.map_index, 0);
    long allocations = 0;
    for (int call = 0; call < 3; ++call) {
      {
        AllocationCounter counter;
        loc.localize(image, out);
        allocations += counter.count();
      }
      expect_same(first, out);
    }
    EXPECT_EQ(allocations, 0) << arch << ": heap allocations over 3 warm localize() calls, image "
                              << image.width << "x" << image.height;
  }
  // The returning overload gives the same answer (it allocates its result, by design).
  const Image image = random_image(kWidth, kHeight, 5);
  Localization reused;
  loc.localize(image, reused);
  expect_same(reused, loc.localize(image));
}

class LocalizerAllocation : public ::testing::TestWithParam<std::string> {};

TEST_P(LocalizerAllocation, NoHeapAllocationPerCallOnceWarm) { expect_no_allocation_once_warm(GetParam()); }

// Lean Winograd (U made at each forward into per-thread scratch, PackedA views over it): no allocation either,
// on the two families with Winograd layers (AlexNet's 3x3s and 5x5, ResNet's bottleneck 3x3s).
TEST(LocalizerAllocationLeanWinograd, NoHeapAllocationPerCallOnceWarm) {
  const bool previous = kernels::conv_winograd_lean();
  kernels::set_conv_winograd_lean(true);
  for (const char* arch : {"alexnet", "resnet50"}) expect_no_allocation_once_warm(arch);
  kernels::set_conv_winograd_lean(previous);
}

// INT8 linear layers (--int8-linear: quantised once at prepare_inference, then read in place): no allocation,
// on AlexNet (three big Linear layers) and MobileNetV3-L (two, and its whole-block fused kernels).
TEST(LocalizerAllocationInt8Linear, NoHeapAllocationPerCallOnceWarm) {
  const bool previous = kernels::linear_int8_enabled();
  kernels::set_linear_int8(true);
  for (const char* arch : {"alexnet", "mobilenet_v3_large"}) expect_no_allocation_once_warm(arch);
  kernels::set_linear_int8(previous);
}

// By default one member per block type (every layer class the registry uses: AlexNet's plain convs and
// pools, BasicBlock, Bottleneck, grouped Bottleneck, MobileNetV3's SE blocks small and large, EfficientNetV2's
// (Fused)MBConv, ConvNeXt's CNBlock), which is cheap: building a large network with random weights costs
// seconds of CPU, the whole registry about two minutes. OMNILOC_ALLOC_ALL_BACKBONES=1 runs every registered
// backbone (all 20 pass).
std::vector<std::string> backbones_to_test() {
  const bool all = std::getenv("OMNILOC_ALLOC_ALL_BACKBONES") != nullptr;
  const std::vector<std::string> one_per_block_type = {"alexnet", "resnet18", "resnet50", "resnext50_32x4d",
                                                       "mobilenet_v3_small", "mobilenet_v3_large",
                                                       "efficientnet_v2_s", "convnext_tiny"};
  std::vector<std::string> names;
  for (const auto& info : backbone_registry())
    if (all || std::find(one_per_block_type.begin(), one_per_block_type.end(), info.name) !=
                   one_per_block_type.end())
      names.push_back(info.name);
  return names;
}

INSTANTIATE_TEST_SUITE_P(EveryBackbone, LocalizerAllocation, ::testing::ValuesIn(backbones_to_test()),
                         [](const ::testing::TestParamInfo<std::string>& info) { return info.param; });

}  // namespace
}  // namespace omniloc
