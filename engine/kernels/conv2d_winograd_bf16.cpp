// The BF16 Winograd driver (conv2d_winograd.h, winograd_forward_bf16). Per block of tile rows:
//   1. input transform, two channels at a time into a small FP32 stage, each pair of channels converted at once
//      into the micro-kernel's bfloat16 pair layout: Vp[xi][32-tile panel][Cin / 2][32] (no FP32 V of the block);
//   2. for each panel of MR = 14 output channels: the 16 products U_xi[panel] x Vp[xi] into a local
//      M [16][14][tiles], then those 14 channels' output transforms while M is still in L1/L2.
// The FP32 path (and BF16 through sgemm_packed_a) writes M for all output channels, [16][Cout][tiles], before
// any output transform: at EfficientNetV2-L's 64 -> 256 layers that is 1 MiB per 64-tile block, which together
// with V and U does not stay in L2. The tile sums are the GEMM path's (one K block, same micro-kernel, alpha 1,
// beta 0), so the output is the same bit for bit.
#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

#include "engine/balanced_range.h"
#include "engine/kernels/conv2d_winograd.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/gemm_bf16_microkernel.h"
#include "engine/kernels/pointwise.h"
#include "engine/kernels/scratch_buffer.h"
#include "engine/threading.h"

namespace omniloc::kernels {

namespace {

using gemm_bf16_detail::kMr;
using gemm_bf16_detail::kNr;

bool direct_from_environment() {
  const char* env = std::getenv("OMNILOC_WINOGRAD_BF16_DIRECT");
  return !(env && std::strcmp(env, "0") == 0);
}
std::atomic<bool> direct_enabled{direct_from_environment()};

// Vp of a block near this size (it is read once per panel of 14 output channels, so it should stay in L2 next
// to the local M and the U panels streaming past).
constexpr int64_t kVpBytes = 256 << 10;

struct Layer {
  const ConvGeometry& g;
  const float* x;
  const std::vector<PackedA>& u;
  const float* bias;
  const float* residual;
  float* y;
  ConvActivation act;
  const WinogradTransforms& transforms;
  const gemm_bf16_detail::Bf16MicroKernel& kernel;
  const uint32_t* a[16];  // U_xi's pair panels
  int64_t kp;             // pairs along Cin
  int64_t rows_per_block, blocks_per_image;
  int64_t max_tiles;      // of the widest block: the scratch strides

  WinogradBlock block(int64_t job) const { return winograd_block(g, rows_per_block, blocks_per_image, job); }
  int64_t panels(const WinogradBlock& b) const { return (b.tiles() + kNr - 1) / kNr; }
  // Vp floats' worth of uint32 for a block: 16 x panels x kp x NR.
  int64_t vp_words() const { return 16 * ((max_tiles + kNr - 1) / kNr) * kp * kNr; }

  // Channels 2q and 2q + 1 (the second absent for an odd Cin) into pair q of every Vp panel.
  void input_pair(int64_t job, const WinogradBlock& b, int64_t q, uint32_t* vp, float* stage, float* tmp) const {
    const int64_t t = b.tiles(), np = panels(b), image = job / blocks_per_image;
    const int64_t c0 = 2 * q, count = std::min<int64_t>(2, g.in_channels - c0);
    for (int64_t c = 0; c < count; ++c)
      transforms.input(b, x + (image * g.in_channels + c0 + c) * g.in_h * g.in_w, stage + c * t, 2 * t, tmp);
    for (int xi = 0; xi < 16; ++xi)
      for (int64_t p = 0; p < np; ++p)
        kernel.convert_rows(stage + xi * 2 * t + p * kNr, t, count,
                            static_cast<int>(std::min<int64_t>(kNr, t - p * kNr)),
                            vp + ((xi * np + p) * kp + q) * kNr);
  }

  // Output channels [co, co + mr): the 16 products into m [16][MR][tiles], then their output transforms.
  void panel(int64_t job, const WinogradBlock& b, int64_t co, const uint32_t* vp, float* m, float* tmp) const {
    const int64_t t = b.tiles(), np = panels(b);
    const int mr = static_cast<int>(std::min<int64_t>(kMr, g.out_channels - co));
    const gemm_detail::TileStore store;  // alpha 1, beta 0: the GEMM path's store of a single K block
    for (int xi = 0; xi < 16; ++xi)
      for (int64_t p = 0; p < np; ++p)
        kernel.run(kp, a[xi] + co * kp, vp + (xi * np + p) * kp * kNr, m + xi * kMr * t + p * kNr, t, mr,
                   static_cast<int>(std::min<int64_t>(kNr, t - p * kNr)), store, false);
    const int64_t image = job / blocks_per_image;
    // Hardswish and SiLU on each channel's rows of the block right after its output transform, while they are in
    // L1 (the GEMM path makes one pass over the whole output afterwards, from L3 or memory).
    const int64_t first = 2 * b.first_row * g.out_w();
    const int64_t count = std::min(2 * b.rows, g.out_h() - 2 * b.first_row) * g.out_w();
    for (int i = 0; i < mr; ++i) {
      const int64_t off = (image * g.out_channels + co + i) * g.out_h() * g.out_w();
      transforms.output(b, m + i * t, kMr * t, bias ? bias[co + i] : 0.0f, residual ? residual + off : nullptr,
                        act == ConvActivation::Relu, y + off, tmp);
      if (act == ConvActivation::Silu || act == ConvActivation::Hardswish)
        unary_forward(act == ConvActivation::Silu ? Unary::Silu : Unary::Hardswish, y + off + first, y + off + first,
                      count);
    }
  }
};

}  // namespace

bool winograd_bf16_direct_enabled() { return direct_enabled.load(); }
void set_winograd_bf16_direct(bool enabled) { direct_enabled.store(enabled); }

bool winograd_bf16_direct_supports(const std::vector<PackedA>& u) {
  if (u.size() != 16) return false;
  for (const PackedA& p : u)
    if (p.precision() != Precision::Bf16 || !gemm_bf16_detail::bf16_single_block_panels(p)) return false;
  return true;
}

void winograd_forward_bf16(const ConvGeometry& g, const float* x, const std::vector<PackedA>& u, const float* bias,
                           float* y, ConvActivation act, const float* residual, const WinogradTransforms& transforms) {
  if (!winograd_supports(g) || !winograd_bf16_direct_supports(u) || u[0].m() != g.out_channels ||
      u[0].k() != g.in_channels)
    throw std::invalid_argument("winograd_forward_bf16: weights that do not fit " + g.to_string());
  const int64_t tiles_h = (g.out_h() + 1) / 2, tiles_w = (g.out_w() + 1) / 2, kp = (g.in_channels + 1) / 2;
  // As many tile rows as keep Vp near kVpBytes, but at least a full NR-tile panel of tiles, then evened out so
  // the last block is not a sliver. (With one row of 16 tiles per block, AlexNet's 384 -> 256 on 7x31 ran each
  // micro-kernel call half empty: 1.23-1.26 ms one thread, against 0.66 with two rows; its 256 -> 256 0.50 ->
  // 0.46.)
  const int64_t row_bytes = 16 * kp * 2 * tiles_w * static_cast<int64_t>(sizeof(uint16_t));
  const int64_t min_rows = (kNr + tiles_w - 1) / tiles_w;
  const int64_t rows_wanted = std::clamp<int64_t>(std::max(kVpBytes / row_bytes, min_rows), 1, tiles_h);
  const int64_t blocks = (tiles_h + rows_wanted - 1) / rows_wanted;
  const int64_t rows_per_block = (tiles_h + blocks - 1) / blocks;
  const int64_t blocks_per_image = (tiles_h + rows_per_block - 1) / rows_per_block;
  Layer layer{g, x, u, bias, residual, y, act, transforms, gemm_bf16_detail::bf16_micro_kernel_for(u[0]), {}, kp,
              rows_per_block, blocks_per_image, rows_per_block * tiles_w};
  for (int xi = 0; xi < 16; ++xi) layer.a[xi] = gemm_bf16_detail::bf16_single_block_panels(u[xi]);
  const int64_t jobs = g.batch * layer.blocks_per_image;
  const int64_t panels_m = (g.out_channels + kMr - 1) / kMr;
  const int64_t stage_floats = 16 * 2 * layer.max_tiles, m_floats = 16 * kMr * layer.max_tiles;
  const int64_t transform_floats = winograd_transform_scratch(layer.block(0));
  const int threads = omp_in_parallel() ? 1 : std::max(1, num_threads());

  if (threads == 1 || jobs >= 2 * threads || jobs % threads == 0) {
    // Whole blocks per thread, each thread starting on its own contiguous share (BalancedRange, as the FP32
    // driver); each thread starts at its own share of the output-channel panels so the threads pull different
    // parts of U at the same time.
    BalancedRange range(jobs, threads);
#pragma omp parallel num_threads(threads) if (threads > 1)
    {
      static thread_local BasicScratchBuffer<uint32_t> vp_scratch;
      static thread_local ScratchBuffer stage_scratch, m_scratch, transform_scratch;
      uint32_t* vp = vp_scratch.get(layer.vp_words());
      float* stage = stage_scratch.get(stage_floats);
      float* m = m_scratch.get(m_floats);
      float* tmp = transform_scratch.get(transform_floats);
      const int64_t first = panels_m * omp_get_thread_num() / omp_get_num_threads();
      range.run(omp_get_thread_num(), [&](int64_t job) {
        const WinogradBlock b = layer.block(job);
        for (int64_t q = 0; q < kp; ++q) layer.input_pair(job, b, q, vp, stage, tmp);
        for (int64_t i = 0; i < panels_m; ++i) layer.panel(job, b, (first + i) % panels_m * kMr, vp, m, tmp);
      });
    }
    return;
  }
  // Few blocks: all threads on one block at a time, splitting the channel pairs of the input transform, then
  // the output-channel panels (each on its own local M).
  static thread_local BasicScratchBuffer<uint32_t> shared_vp;
  uint32_t* vp = shared_vp.get(layer.vp_words());
#pragma omp parallel num_threads(threads)
  {
    static thread_local ScratchBuffer stage_scratch, m_scratch, transform_scratch;
    float* stage = stage_scratch.get(stage_floats);
    float* m = m_scratch.get(m_floats);
    float* tmp = transform_scratch.get(transform_floats);
    for (int64_t job = 0; job < jobs; ++job) {
      const WinogradBlock b = layer.block(job);
#pragma omp for schedule(static)
      for (int64_t q = 0; q < kp; ++q) layer.input_pair(job, b, q, vp, stage, tmp);
#pragma omp for schedule(dynamic, 1)
      for (int64_t i = 0; i < panels_m; ++i) layer.panel(job, b, i * kMr, vp, m, tmp);
    }
  }
}

}  // namespace omniloc::kernels
