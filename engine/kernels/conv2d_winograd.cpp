// Winograd F(2x2, 3x3) driver: the weight transform and packing, the blocking over tile rows, the threading
// and the 16 GEMMs per block. The transforms themselves are in conv2d_winograd_impl.h.
#include "engine/kernels/conv2d_winograd.h"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <stdexcept>

#include "engine/kernels/conv2d_winograd_impl.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/pointwise.h"
#include "engine/kernels/scratch_buffer.h"
#include "engine/balanced_range.h"
#include "engine/threading.h"

namespace omniloc::kernels {

namespace {

// V and M of one block (16 x (Cin + Cout) x tiles floats) are kept near this size so they stay in L2 while
// the 16 GEMMs stream the packed weights past them. Measured (one thread, CPU clock, ResNet-152, AlexNet and
// EfficientNetV2-L 3x3 layers): 256 KiB to 2 MiB within noise of each other; at least 64 tiles per block (the
// GEMMs' N, a micro-tile is 32 wide) matters more: AlexNet's 7x31 maps at one 16-tile row per block ran 1.8x
// slower. 32 rather than 64: on two threads ResNet-152's layer3 (64 tiles) then splits into one block per thread
// (wall time 507 -> 455 us, idle machine), on one thread within noise.
constexpr int64_t kBlockBytes = 512 << 10;
constexpr int64_t kMinTiles = 32;

struct Plan {
  const ConvGeometry& g;
  const float* x;
  const std::vector<PackedA>& u;
  const float* bias;
  const float* residual;
  float* y;
  ConvActivation act;
  WinogradTransforms transforms;
  int64_t rows_per_block, blocks_per_image;
  int64_t tile = 2;     // F(tile x tile, 3x3)
  int positions = 16;   // (tile + 2)^2 matrices U_xi, V_xi, M_xi
  // u holds output channels [co_base, co_base + rows): all of them, or one chunk of U made on the fly.
  int64_t co_base = 0, rows = 0;

  // The distance between the matrices of V (and of M): the channels' rows of tiles, padded (conv2d_winograd.h).
  int64_t v_stride(const WinogradBlock& b) const { return winograd_matrix_stride(g.in_channels * b.tiles()); }
  int64_t m_stride(const WinogradBlock& b) const { return winograd_matrix_stride(rows * b.tiles()); }
  WinogradBlock block(int64_t job) const { return winograd_block(g, rows_per_block, blocks_per_image, job, tile); }
  WinogradInputFn input_fn() const {
    return g.kernel_h == 5 ? transforms.input25 : tile == 4 ? transforms.input4 : transforms.input;
  }
  WinogradOutputFn output_fn() const {
    return g.kernel_h == 5 ? transforms.output25 : tile == 4 ? transforms.output4 : transforms.output;
  }
  const float* input_plane(int64_t job, int64_t c) const {
    return x + ((job / blocks_per_image) * g.in_channels + c) * g.in_h * g.in_w;
  }
  int64_t output_offset(int64_t job, int64_t co) const {
    return ((job / blocks_per_image) * g.out_channels + co) * g.out_h() * g.out_w();
  }
  void input(int64_t job, const WinogradBlock& b, int64_t c, float* v, float* scratch) const {
    input_fn()(b, input_plane(job, c), v + c * b.tiles(), v_stride(b), scratch);
  }
  void gemm(const WinogradBlock& b, int xi, const float* v, float* m) const {
    const int64_t t = b.tiles();
    sgemm_packed_a(u[xi], PackedGemmShape{.n = t, .trans_b = false, .ldb = t, .ldc = t}, 1.0f,
                   v + xi * v_stride(b), 0.0f, m + xi * m_stride(b));
  }
  void gemm_rows(const WinogradBlock& b, int xi, int64_t co0, int64_t co1, const float* v, float* m) const {
    const int64_t t = b.tiles();
    sgemm_packed_a_rows(u[xi], co0, co1, PackedGemmShape{.n = t, .trans_b = false, .ldb = t, .ldc = t}, 1.0f,
                        v + xi * v_stride(b), 0.0f, m + xi * m_stride(b));
  }
  // Row `co` of u: output channel co_base + co.
  void output(int64_t job, const WinogradBlock& b, int64_t co, const float* m, float* scratch) const {
    const int64_t off = output_offset(job, co_base + co);
    output_fn()(b, m + co * b.tiles(), m_stride(b), bias ? bias[co_base + co] : 0.0f,
                residual ? residual + off : nullptr, act == ConvActivation::Relu, y + off, scratch);
  }
};

// Two or three blocks on two threads (ResNet-152's layer3, 64 tiles): each thread takes a share of the output
// channels for the whole map as one block, computing the input transform of the whole map itself. Redundant
// work, yet faster than either alternative: one block per thread streams all of U past each thread for half the
// tiles, and sharing one transformed input means each core reading what the other wrote. Idle machine, two
// threads, the 35 layer3 3x3s: one block per thread 19.9-20.0 ms, channel split 18.9-19.2 ms; one shared input
// transform (split by channels, a barrier) made the network 4 ms slower. One block only (layer4's 16 tiles)
// stays on the shared scheme, which measured 6 % faster there. F(2x2) only: the six-point variants' input
// transform (36 values a tile, two passes) costs more done twice than U streamed past both threads; one block per
// thread instead, two threads, four alternating profile runs: ResNet-152's seven layer2 3x3s (F(4x4), two
// blocks) 3.68-3.80 -> 3.39-3.44 ms, EfficientNetV2-L's six 96 -> 384 on 16x64 5.49-5.64 -> 5.06-5.20 ms (one
// outlier 5.62), the layers' sums 71.6-72.5 -> 71.0-71.6 and 85.0-85.8 -> 84.2-84.6 ms (session 12). For F(2x2)
// the split still wins: one block per thread took ResNet-152's 35 layer3 3x3s 17.5-17.9 -> 19.1-19.3 ms (four
// alternating profile runs, the same session).
void forward_split_output_channels(const Plan& plan, int threads) {
  const ConvGeometry& g = plan.g;
  const int P = plan.positions;
  Plan whole = plan;
  whole.rows_per_block = (g.out_h() + plan.tile - 1) / plan.tile;  // all the tile rows in one block
  whole.blocks_per_image = 1;
  const WinogradBlock b = whole.block(0);
  const int64_t vm_floats = P * (whole.v_stride(b) + whole.m_stride(b));
  const int64_t m_offset = P * whole.v_stride(b);
  const int64_t transform_floats = winograd_transform_scratch(b);
  const int64_t mr = packed_a_row_panel(plan.u[0]), panels = (plan.rows + mr - 1) / mr;
#pragma omp parallel num_threads(threads)
  {
    static thread_local ScratchBuffer vm_scratch, transform_scratch;
    float* vm = vm_scratch.get(vm_floats);
    float* tmp = transform_scratch.get(transform_floats);
    const int t = omp_get_thread_num(), nt = omp_get_num_threads();
    const int64_t co0 = std::min(plan.rows, t * panels / nt * mr);
    const int64_t co1 = std::min(plan.rows, (t + 1) * panels / nt * mr);
    const int first_xi = P * t / nt;  // the threads start on different parts of U, as below
    for (int64_t image = 0; image < g.batch; ++image) {
      for (int64_t c = 0; c < g.in_channels; ++c) whole.input(image, b, c, vm, tmp);
      for (int i = 0; i < P; ++i) whole.gemm_rows(b, (first_xi + i) % P, co0, co1, vm, vm + m_offset);
      for (int64_t co = co0; co < co1; ++co) whole.output(image, b, co, vm + m_offset, tmp);
    }
  }
}

// U_xi = (G g G^T)_xi of the two variants on six points, F(4x4, 3x3) and F(2x2, 5x5), for an r x r kernel
// (r = 3 or 5): G [6, r] has rows c_j [1, p_j, ..., p_j^(r-1)] at the points p = 0, 1, -1, 2, -2 with
// c = 1/4, -1/6, -1/6, 1/24, 1/24 (Lavin and Gray's F(4x4, 3x3) scaling, which gives both variants the same B^T),
// and [0 ... 0 1]. Computed in double, rounded once, packed FP32.
std::vector<PackedA> pack_weights_six_points(const ConvGeometry& g, const float* w) {
  static constexpr double kPoints[5] = {0, 1, -1, 2, -2};
  static constexpr double kScale[5] = {1.0 / 4, -1.0 / 6, -1.0 / 6, 1.0 / 24, 1.0 / 24};
  const int r = static_cast<int>(g.kernel_h);
  double G[6][5] = {};
  for (int j = 0; j < 5; ++j)
    for (int k = 0; k < r; ++k) G[j][k] = kScale[j] * std::pow(kPoints[j], k);
  G[5][r - 1] = 1;
  const int64_t cout = g.out_channels, cin = g.in_channels, pairs = cout * cin;
  std::vector<float> u(static_cast<size_t>(36 * pairs));
  for (int64_t p = 0; p < pairs; ++p) {
    const float* k = w + r * r * p;  // [r][r] of (co, ci) = p
    double h[6][5];                  // G g
    for (int i = 0; i < 6; ++i)
      for (int s = 0; s < r; ++s) {
        double acc = 0;
        for (int t = 0; t < r; ++t) acc += G[i][t] * k[r * t + s];
        h[i][s] = acc;
      }
    for (int i = 0; i < 6; ++i)  // (G g) G^T
      for (int j = 0; j < 6; ++j) {
        double acc = 0;
        for (int t = 0; t < r; ++t) acc += h[i][t] * G[j][t];
        u[(6 * i + j) * pairs + p] = static_cast<float>(acc);
      }
  }
  std::vector<PackedA> packed;
  packed.reserve(36);
  for (int xi = 0; xi < 36; ++xi)
    packed.push_back(pack_a({.m = cout, .k = cin, .trans_a = false, .lda = cin}, u.data() + xi * pairs));
  return packed;
}

}  // namespace

WinogradTransforms winograd_transforms() {
  switch (active_isa()) {
    case Isa::Avx512: return winograd_transforms_avx512();
    case Isa::Avx2: return winograd_transforms_avx2();
    case Isa::Scalar: break;
  }
  return winograd_transforms_scalar();
}

WinogradBlock winograd_block(const ConvGeometry& g, int64_t rows_per_block, int64_t blocks_per_image, int64_t job,
                             int64_t tile) {
  WinogradBlock b;
  b.in_h = g.in_h, b.in_w = g.in_w, b.pad_h = g.pad_h, b.pad_w = g.pad_w;
  b.out_h = g.out_h(), b.out_w = g.out_w(), b.tile = tile, b.kernel = g.kernel_h;
  b.tiles_w = (g.out_w() + tile - 1) / tile;
  b.first_row = (job % blocks_per_image) * rows_per_block;
  b.rows = std::min(rows_per_block, (g.out_h() + tile - 1) / tile - b.first_row);
  return b;
}

WinogradTransforms winograd_transforms_scalar() {
  return {winograd_detail::input_transform,   winograd_detail::output_transform,
          winograd_detail::input_transform4,  winograd_detail::output_transform4,
          winograd_detail::input_transform25, winograd_detail::output_transform25,
          winograd_detail::weight_transform};
}

// F(2x2): a padded row and 4 rows' even and odd halves (input), 4 output vectors and a row (output). F(4x4): a
// padded row, 6 rows' four phases and 36 intermediate rows (input); 16 output vectors, a row and 24
// intermediate rows (output).
// F(2x2, 5x5): a padded row, 6 rows' even and odd halves and 36 intermediate rows (input); 4 output vectors,
// a row and 12 intermediate rows (output).
int64_t winograd_transform_scratch(const WinogradBlock& b) {
  if (b.kernel == 5) return 52 * (b.tiles_w + 2) + 32;
  return (b.tile == 4 ? 64 : 10) * (b.tiles_w + 1) + 32;
}

namespace {
// On unless the environment sets `name` to 0.
bool on_unless_zero(const char* name) {
  const char* env = std::getenv(name);
  return !(env && env[0] == '0' && env[1] == '\0');
}
std::atomic<bool> f4_enabled{on_unless_zero("OMNILOC_WINOGRAD_F4")};
std::atomic<bool> f25_enabled{on_unless_zero("OMNILOC_WINOGRAD_5X5")};
}  // namespace

bool winograd_f4_enabled() { return f4_enabled.load(); }
void set_winograd_f4(bool enabled) { f4_enabled.store(enabled); }
bool winograd_5x5_enabled() { return f25_enabled.load(); }
void set_winograd_5x5(bool enabled) { f25_enabled.store(enabled); }

int winograd_tile(const ConvGeometry& g, const std::vector<PackedA>& u) {
  return g.kernel_h != 5 && u.size() == 36 ? 4 : 2;
}

bool winograd5_supports(const ConvGeometry& g) {
  return g.kernel_h == 5 && g.kernel_w == 5 && g.stride_h == 1 && g.stride_w == 1 && g.dilation_h == 1 &&
         g.dilation_w == 1 && g.groups == 1 && g.pad_h <= 4 && g.pad_w <= 4;
}

bool winograd_supports(const ConvGeometry& g) {
  return g.kernel_h == 3 && g.kernel_w == 3 && g.stride_h == 1 && g.stride_w == 1 && g.dilation_h == 1 &&
         g.dilation_w == 1 && g.groups == 1 && g.pad_h <= 2 && g.pad_w <= 2;
}

std::vector<PackedA> winograd_pack_weights(const ConvGeometry& g, const float* w, Precision precision, int tile) {
  if (winograd5_supports(g)) {
    if (precision != Precision::Fp32 || tile != 2)
      throw std::invalid_argument("winograd_pack_weights: F(2x2, 5x5) is FP32 with tile 2 only");
    return pack_weights_six_points(g, w);
  }
  if (!winograd_supports(g)) throw std::invalid_argument("winograd_pack_weights: cannot run " + g.to_string());
  if (tile != 2 && tile != 4)
    throw std::invalid_argument("winograd_pack_weights: tile must be 2 or 4, got " + std::to_string(tile));
  if (tile == 4 && precision != Precision::Fp32)
    throw std::invalid_argument("winograd_pack_weights: F(4x4, 3x3) is FP32 only");
  const int64_t cout = g.out_channels, cin = g.in_channels, pairs = cout * cin;
  if (tile == 4) return pack_weights_six_points(g, w);
  std::vector<float> u(static_cast<size_t>(16 * pairs));
  for (int64_t p = 0; p < pairs; ++p) {
    const float* k = w + 9 * p;  // [3][3] of (co, ci) = p
    float h[4][3];               // G g
    for (int s = 0; s < 3; ++s) {
      h[0][s] = k[s];
      h[1][s] = 0.5f * (k[s] + k[3 + s] + k[6 + s]);
      h[2][s] = 0.5f * (k[s] - k[3 + s] + k[6 + s]);
      h[3][s] = k[6 + s];
    }
    for (int i = 0; i < 4; ++i) {  // (G g) G^T
      const float uu[4] = {h[i][0], 0.5f * (h[i][0] + h[i][1] + h[i][2]), 0.5f * (h[i][0] - h[i][1] + h[i][2]),
                           h[i][2]};
      for (int j = 0; j < 4; ++j) u[(4 * i + j) * pairs + p] = uu[j];
    }
  }
  std::vector<PackedA> packed;
  packed.reserve(16);
  for (int xi = 0; xi < 16; ++xi)
    packed.push_back(
        pack_a({.m = cout, .k = cin, .trans_a = false, .lda = cin}, u.data() + xi * pairs, precision));
  return packed;
}

void winograd_forward(const ConvGeometry& g, const float* x, const std::vector<PackedA>& u, const float* bias,
                      float* y, ConvActivation act, const float* residual) {
  if (winograd_bf16_direct_enabled() && winograd_bf16_direct_supports(u))
    return winograd_forward_bf16(g, x, u, bias, y, act, residual, winograd_transforms());
  winograd_forward(g, x, u, bias, y, act == ConvActivation::Relu, residual);
  // Hardswish and SiLU: one pass over the whole output after the blocks. (Per block, right after each plane's
  // rows were written, was slower: one unary_forward call per 2 rows of a plane, e.g. 256 floats on
  // EfficientNetV2-L's 64 -> 256 layers, costs more in calls than the cache saves; BF16 profile under load:
  // 15.3 -> 16.7 ms for its six such layers against 1.1 ms of SiLU pass.)
  if (act == ConvActivation::Hardswish || act == ConvActivation::Silu)
    unary_forward(act == ConvActivation::Silu ? Unary::Silu : Unary::Hardswish, y, y,
                  g.batch * g.out_channels * g.out_h() * g.out_w());
}

void winograd_forward_rows(const ConvGeometry& g, const float* x, const std::vector<PackedA>& u, int64_t co_base,
                           const float* bias, float* y, ConvActivation act, const float* residual) {
  const int tile = winograd_tile(g, u), P = static_cast<int>(u.size());
  const int64_t tiles_h = (g.out_h() + tile - 1) / tile, tiles_w = (g.out_w() + tile - 1) / tile;
  const int64_t rows = u[0].m();
  const int64_t row_bytes = P * (g.in_channels + rows) * tiles_w * static_cast<int64_t>(sizeof(float));
  // As many tile rows as fit the budget but at least kMinTiles tiles (the GEMMs' N: a micro-tile is 32
  // wide), then evened out so the last block is not a sliver.
  // (F(4x4) measured the same way, EfficientNetV2-L, one thread: 32 tiles best, 64-256 up to 1.3x slower.)
  const int64_t rows_wanted =
      std::clamp<int64_t>(std::max(kBlockBytes / row_bytes, (kMinTiles + tiles_w - 1) / tiles_w), 1, tiles_h);
  const int64_t blocks = (tiles_h + rows_wanted - 1) / rows_wanted;
  const int64_t rows_per_block = (tiles_h + blocks - 1) / blocks;
  const Plan plan{g,
                  x,
                  u,
                  bias,
                  residual,
                  y,
                  act,
                  winograd_transforms(),
                  rows_per_block,
                  (tiles_h + rows_per_block - 1) / rows_per_block,
                  tile,
                  P,
                  co_base,
                  rows};
  const int64_t jobs = g.batch * plan.blocks_per_image;
  WinogradBlock widest = plan.block(0);
  const int64_t block_floats = P * (plan.v_stride(widest) + plan.m_stride(widest));
  const int64_t vm_offset = P * plan.v_stride(widest);  // M after V in one buffer
  const int64_t transform_floats = winograd_transform_scratch(widest);
  const int threads = omp_in_parallel() ? 1 : std::max(1, num_threads());
  if (threads > 1 && jobs > 1 && jobs < 2 * threads && u[0].precision() == Precision::Fp32 && P == 16)
    return forward_split_output_channels(plan, threads);
  if (threads == 1 || jobs >= 2 * threads || jobs % threads == 0) {
    // Enough blocks: each thread transforms, multiplies and writes back whole blocks on its own scratch (each
    // streams all of U, but no barriers), starting on a contiguous share of them: thread t keeps the part of
    // the map it had in the layer before (see the GEMM driver's run_parallel) but for what a faster core takes
    // off its end (BalancedRange, docs/threading.md).
    BalancedRange range(jobs, threads);
#pragma omp parallel num_threads(threads) if (threads > 1)
    {
      static thread_local ScratchBuffer vm_scratch, transform_scratch;
      float* vm = vm_scratch.get(block_floats);
      float* tmp = transform_scratch.get(transform_floats);
      // Each thread starts its 16 GEMMs at its own share of U (thread t of T at matrix 16t/T): the threads then
      // pull different parts of U from memory at the same time and find the rest in the shared cache, instead
      // of all waiting on the same lines. Idle machine, two threads, ResNet-152's layer3 3x3s (64 tiles, one
      // block per thread): 23.5 -> 21.0 ms in all, the whole network 80.1 -> 77.6 ms (three alternating runs).
      const int first_xi = P * omp_get_thread_num() / omp_get_num_threads();
      range.run(omp_get_thread_num(), [&](int64_t job) {
        const WinogradBlock b = plan.block(job);
        for (int64_t c = 0; c < g.in_channels; ++c) plan.input(job, b, c, vm, tmp);
        for (int i = 0; i < P; ++i) plan.gemm(b, (first_xi + i) % P, vm, vm + vm_offset);
        for (int64_t co = 0; co < rows; ++co) plan.output(job, b, co, vm + vm_offset, tmp);
      });
    }
    return;
  }
  // Few blocks (small maps, wide layers): all threads work on one block at a time, splitting the channels of
  // the transforms and the 16 GEMMs between them.
  static thread_local ScratchBuffer shared_scratch;
  float* vm = shared_scratch.get(block_floats);
#pragma omp parallel num_threads(threads)
  {
    static thread_local ScratchBuffer transform_scratch;
    float* tmp = transform_scratch.get(transform_floats);
    for (int64_t job = 0; job < jobs; ++job) {
      const WinogradBlock b = plan.block(job);
#pragma omp for schedule(static)
      for (int64_t c = 0; c < g.in_channels; ++c) plan.input(job, b, c, vm, tmp);
#pragma omp for schedule(static)
      for (int xi = 0; xi < P; ++xi) plan.gemm(b, xi, vm, vm + vm_offset);
#pragma omp for schedule(static)
      for (int64_t co = 0; co < rows; ++co) plan.output(job, b, co, vm + vm_offset, tmp);
    }
  }
}

void winograd_forward(const ConvGeometry& g, const float* x, const std::vector<PackedA>& u, const float* bias,
                      float* y, bool relu, const float* residual) {
  const ConvActivation act = relu ? ConvActivation::Relu : ConvActivation::None;
  const bool fits = winograd5_supports(g) ? u.size() == 36 : winograd_supports(g) && (u.size() == 16 || u.size() == 36);
  if (!fits || u[0].m() != g.out_channels || u[0].k() != g.in_channels)
    throw std::invalid_argument("winograd_forward: weights that do not fit " + g.to_string());
  if (winograd_bf16_direct_enabled() && winograd_bf16_direct_supports(u))
    return winograd_forward_bf16(g, x, u, bias, y, act, residual, winograd_transforms());
  winograd_forward_rows(g, x, u, 0, bias, y, act, residual);
}

}  // namespace omniloc::kernels
