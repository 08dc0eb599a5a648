// The lean Winograd driver (conv2d.h set_conv_winograd_lean; docs/convolution.md "Lean mode"): FP32 weights
// kept as the plain kernels (WinogradSource) and U made from them at every forward, a chunk of whole row panels
// of output channels at a time, at most kWinogradUChunkBytes, into a per-thread scratch in the GEMM's own panel
// layout (packed_a_layout / packed_a_view); then the held-U driver (winograd_forward_rows) runs on that chunk.
// Thread t makes the panels it multiplies when that driver splits the output channels, so each core reads the U
// it wrote. The weight transform does the packing's operations (F(2x2, 3x3): the same bits as held U).
//
// Tried and not kept (session 12): a driver that made U one row panel at a time right before that panel's
// products (the micro-kernel on its own panels, V written straight into the B panels, M per panel), so U never
// leaves L2: ResNet-152's 3x3s no faster than the chunks in --profile (51.9 against 52.8 ms, one thread) and
// the network within noise over three alternating pairs on one and on two threads.
#include <omp.h>

#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

#include "engine/kernels/conv2d_winograd.h"
#include "engine/kernels/pointwise.h"
#include "engine/kernels/scratch_buffer.h"
#include "engine/threading.h"

namespace omniloc::kernels {

namespace {

// ReLU or no activation (the caller runs SiLU and Hardswish over the output afterwards).
void forward_chunked(const ConvGeometry& g, const float* x, const WinogradSource& w, const float* bias, float* y,
                     ConvActivation act, const float* residual) {
  const int P = w.positions(), kind = w.kernel == 5 ? 25 : w.tile;
  const int64_t mr = w.mr, cin = w.in_channels, taps = int64_t(w.kernel) * w.kernel;
  const int64_t panels = (w.out_channels + mr - 1) / mr;
  // Chunks of whole panels, as few as keep U within kWinogradUChunkBytes, evened out.
  const int64_t panel_bytes = P * mr * cin * static_cast<int64_t>(sizeof(float));
  const int64_t wanted = std::clamp<int64_t>(kWinogradUChunkBytes / panel_bytes, 1, panels);
  const int64_t chunks = (panels + wanted - 1) / wanted, per_chunk = (panels + chunks - 1) / chunks;
  // The P matrices a cache line apart beyond their size, as V and M: the transform writes all of them at once.
  const int64_t u_stride = winograd_matrix_stride(packed_a_layout(per_chunk * mr, cin, w.isa).floats());
  static thread_local ScratchBuffer u_scratch;
  static thread_local std::vector<PackedA> u;
  float* ubuf = u_scratch.get(P * u_stride);
  u.resize(static_cast<size_t>(P));
  const WinogradWeightFn transform = winograd_transforms().weights;
  const int threads = omp_in_parallel() ? 1 : std::max(1, num_threads());
  for (int64_t r0 = 0; r0 < panels; r0 += per_chunk) {
    const int64_t n = std::min(per_chunk, panels - r0), co0 = r0 * mr;
    const PackedALayout layout = packed_a_layout(std::min(w.out_channels, (r0 + n) * mr) - co0, cin, w.isa);
    // Thread t makes panels [n t / T, n (t + 1) / T): the ones it multiplies when the driver splits the output
    // channels (forward_split_output_channels' share), so each core reads the U it wrote.
#pragma omp parallel num_threads(threads) if (threads > 1 && n > 1)
    {
      const int t = omp_get_thread_num(), nt = omp_get_num_threads();
      for (int64_t r = n * t / nt; r < n * (t + 1) / nt; ++r)
        for (int64_t pc = 0; pc < cin; pc += layout.kc)
          transform(kind, static_cast<int>(mr), w.taps.data() + ((r0 + r) * cin + pc) * taps * mr,
                    std::min(layout.kc, cin - pc), ubuf + layout.panel_offset(r, pc), u_stride);
    }
    for (int xi = 0; xi < P; ++xi) u[static_cast<size_t>(xi)] = packed_a_view(layout, ubuf + xi * u_stride);
    winograd_forward_rows(g, x, u, co0, bias, y, act, residual);
  }
}

}  // namespace

WinogradSource winograd_prepare_source(const ConvGeometry& g, const float* w, int tile) {
  const bool five = winograd5_supports(g);
  if (!five && !winograd_supports(g))
    throw std::invalid_argument("winograd_prepare_source: cannot run " + g.to_string());
  if (tile != 2 && !(tile == 4 && !five))
    throw std::invalid_argument("winograd_prepare_source: tile " + std::to_string(tile) + " for " + g.to_string());
  WinogradSource s;
  s.out_channels = g.out_channels, s.in_channels = g.in_channels;
  s.kernel = static_cast<int>(g.kernel_h), s.tile = tile;
  s.isa = active_isa();
  s.mr = static_cast<int>(packed_a_layout(1, 1, s.isa).mr);
  const int64_t taps = g.kernel_h * g.kernel_w, mr = s.mr, cin = s.in_channels;
  const int64_t panels = (s.out_channels + mr - 1) / mr;
  s.taps.assign(static_cast<size_t>(panels * cin * taps * mr), 0.0f);
  for (int64_t co = 0; co < s.out_channels; ++co)
    for (int64_t ci = 0; ci < cin; ++ci)
      for (int64_t t = 0; t < taps; ++t)
        s.taps[static_cast<size_t>((((co / mr) * cin + ci) * taps + t) * mr + co % mr)] = w[(co * cin + ci) * taps + t];
  return s;
}

void winograd_forward(const ConvGeometry& g, const float* x, const WinogradSource& w, const float* bias, float* y,
                      ConvActivation act, const float* residual) {
  const bool geometry = w.kernel == 5 ? winograd5_supports(g) : winograd_supports(g) && g.kernel_h == w.kernel;
  if (w.empty() || !geometry || w.out_channels != g.out_channels || w.in_channels != g.in_channels)
    throw std::invalid_argument("winograd_forward: weights that do not fit " + g.to_string());
  forward_chunked(g, x, w, bias, y, act == ConvActivation::Relu ? act : ConvActivation::None, residual);
  if (act == ConvActivation::Hardswish || act == ConvActivation::Silu)
    unary_forward(act == ConvActivation::Silu ? Unary::Silu : Unary::Hardswish, y, y,
                  g.batch * g.out_channels * g.out_h() * g.out_w());
}

}  // namespace omniloc::kernels
