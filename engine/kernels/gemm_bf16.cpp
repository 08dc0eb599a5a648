// The BF16 GEMM driver (gemm_bf16.h): packing A into bfloat16 pairs once, the loop nest with B's panels
// rounded to bfloat16 as they are packed, the OpenMP split, and the plain micro-kernel used where the CPU has
// no AVX512_BF16. Loop nest per thread, innermost last:
//   jc (NC cols) -> pc (KC deep: pack B's FP32 panels, convert to pairs) -> ic (MC rows) -> jr (NR) -> ir (MR)
#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <new>
#include <optional>
#include <stdexcept>
#include <string>

#include "engine/balanced_range.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/gemm_bf16_microkernel.h"
#include "engine/kernels/scratch_buffer.h"
#include "engine/kernels/silu_simd.h"
#include "engine/threading.h"

namespace omniloc::kernels {

using gemm_bf16_detail::kMr;
using gemm_bf16_detail::kNr;
using gemm_detail::TileStore;

struct PackedABf16Access {
  static const uint32_t* panels(const PackedA& p) { return p.bf16_panels_.get(); }
  static int64_t kc(const PackedA& p) { return p.kc_; }
  static PackedA make(std::shared_ptr<const uint32_t> panels, int64_t m, int64_t k, int64_t kc, Isa isa) {
    PackedA out;
    out.bf16_panels_ = std::move(panels);
    out.m_ = m;
    out.k_ = k;
    out.kc_ = kc;
    out.isa_ = isa;
    return out;
  }
};

namespace {

// OMNILOC_PRECISION=fp32|bf16 sets the starting value (as OMNILOC_ISA does the ISA), so any program, the
// benchmarks included, can be switched without a flag.
std::atomic<Precision>& packing_precision_state() {
  static std::atomic<Precision> state{[] {
    const char* env = std::getenv("OMNILOC_PRECISION");
    if (!env || !*env) return Precision::Fp32;
    const std::optional<Precision> p = parse_precision(env);
    if (!p) throw std::runtime_error(std::string("OMNILOC_PRECISION: unknown value '") + env + "' (fp32 or bf16)");
    return *p;
  }()};
  return state;
}

int64_t round_up(int64_t x, int64_t to) { return (x + to - 1) / to * to; }

// K blocks of at most 1024 values (512 pairs): a B micro-panel is then 64 KiB and an A panel of 14 rows 28 KiB,
// the same bytes as the FP32 kernel's at 512 deep. Equal blocks, each a multiple of 8 (so of 2).
constexpr int64_t kKcMax = 1024;
int64_t k_block(int64_t k) {
  const int64_t blocks = std::max<int64_t>(1, (k + kKcMax - 1) / kKcMax);
  return std::max<int64_t>(2, round_up((k + blocks - 1) / blocks, 8));
}
constexpr int64_t kAblockBytes = 768 << 10, kNcMax = 1024;

// The plain micro-kernel: the same sums in FP32, the high element of each pair added first as VDPBF16PS does.
void plain_tile(int64_t kp, const uint32_t* a, const uint32_t* b, float* c, int64_t ldc, int mr, int nr,
                const TileStore& s, bool silu) {
  float acc[kMr][kNr] = {};
  for (int64_t p = 0; p < kp; ++p, a += kMr, b += kNr)
    for (int i = 0; i < kMr; ++i) {
      const float a_lo = bf16_to_float(static_cast<uint16_t>(a[i])), a_hi = bf16_to_float(static_cast<uint16_t>(a[i] >> 16));
      for (int j = 0; j < kNr; ++j) {
        float v = acc[i][j] + a_hi * bf16_to_float(static_cast<uint16_t>(b[j] >> 16));
        acc[i][j] = v + a_lo * bf16_to_float(static_cast<uint16_t>(b[j]));
      }
    }
  for (int i = 0; i < mr; ++i)
    for (int j = 0; j < nr; ++j) {
      const float v = gemm_detail::store_one(s, acc[i][j], c[i * ldc + j], i, j);
      c[i * ldc + j] = silu ? silu_detail::silu(v) : v;
    }
}

void plain_convert_b(const float* src, int64_t kc, uint32_t* dst) {
  for (int64_t p = 0; p < kc; p += 2, src += 2 * kNr, dst += kNr)
    for (int j = 0; j < kNr; ++j) {
      const uint32_t lo = float_to_bf16(src[j]), hi = p + 1 < kc ? float_to_bf16(src[kNr + j]) : 0u;
      dst[j] = lo | hi << 16;
    }
}

void plain_convert_rows(const float* src, int64_t ld, int64_t kc, int live, uint32_t* dst) {
  for (int64_t p = 0; p < kc; p += 2, src += 2 * ld, dst += kNr)
    for (int j = 0; j < kNr; ++j) {
      const uint32_t lo = j < live ? float_to_bf16(src[j]) : 0u;
      const uint32_t hi = j < live && p + 1 < kc ? float_to_bf16(src[ld + j]) : 0u;
      dst[j] = lo | hi << 16;
    }
}

const gemm_bf16_detail::Bf16MicroKernel& micro_kernel_for(Isa isa) {
  if (isa == Isa::Avx512) return gemm_bf16_detail::bf16_avx512_micro_kernel();
  return gemm_bf16_detail::bf16_plain_micro_kernel();
}

// A transposed op(B) (B stored [N, K]) for sgemm_packed_a's plain form, gathered into FP32 panels (the BPanelSource
// contract of gemm.h); a row-major B is instead rounded straight from the matrix (Problem::b_rows).
class TransposedMatrixPanels : public BPanelSource {
 public:
  TransposedMatrixPanels(const float* b, int64_t ldb) : b_(b), ldb_(ldb) {}
  void pack(int64_t p0, int64_t kc, int64_t j0, int64_t cols, int nr, float* dst) const override {
    for (int64_t q = 0; q < cols; q += nr, dst += nr * kc) {
      const int live = static_cast<int>(std::min<int64_t>(nr, cols - q));
      for (int64_t p = 0; p < kc; ++p) {
        float* out = dst + p * nr;
        for (int j = 0; j < live; ++j) out[j] = b_[(j0 + q + j) * ldb_ + p0 + p];
        for (int j = live; j < nr; ++j) out[j] = 0.0f;
      }
    }
  }

 private:
  const float* b_;
  int64_t ldb_;
};

struct Problem {
  const gemm_bf16_detail::Bf16MicroKernel* kernel;
  int64_t m, n, k, kc;
  float alpha, beta;
  const uint32_t* a;  // packed: K blocks of kc, each every MR-row panel of the whole M
  const BPanelSource* b;
  const float* b_rows;  // when set, op(B) is this row-major matrix (leading dimension ldb), read in place
  int64_t ldb;
  float* c;
  int64_t ldc;
  GemmEpilogue epilogue;
};

// C[m0:m1, n0:n1] on the calling thread; m0 a multiple of MR.
void run_tile_range(const Problem& pr, int64_t m0, int64_t m1, int64_t n0, int64_t n1) {
  // Pairs of B (kp x NR uint32 per micro-panel) and the FP32 panels they come from, per thread.
  static thread_local BasicScratchBuffer<float> f_scratch;
  static thread_local BasicScratchBuffer<uint32_t> b_scratch;
  const int64_t kp_max = pr.kc / 2;
  const int64_t mc_max = std::max<int64_t>(kMr, kAblockBytes / 4 / kp_max / kMr * kMr);
  // As the FP32 driver: when every row fits one A block, a B block small enough to stay in L2 beside it.
  int64_t nc_max = kNcMax;
  if (m1 - m0 <= mc_max) {
    const int64_t fit = (kAblockBytes - round_up(m1 - m0, kMr) * kp_max * 4) / (kp_max * 4) / kNr * kNr;
    nc_max = std::clamp<int64_t>(fit, 4 * kNr, kNcMax);
  }
  const int64_t nc_cap = round_up(std::min(nc_max, n1 - n0), kNr);
  // A source is asked for several panels at once: its per-call setup (Im2colPanels' tap table) is then shared
  // by them, while the FP32 staging stays within 512 KiB.
  const int64_t group = std::clamp<int64_t>((int64_t(128) << 10) / (pr.kc * kNr), 1, 8);
  float* fbuf = pr.b_rows ? nullptr : f_scratch.get(pr.kc * kNr * group);
  uint32_t* bbuf = b_scratch.get(kp_max * nc_cap);
  const int64_t m_padded = round_up(pr.m, kMr);
  for (int64_t jc = n0; jc < n1; jc += nc_max) {
    const int64_t nc = std::min(nc_max, n1 - jc);
    for (int64_t pc = 0; pc < std::max<int64_t>(pr.k, 1); pc += pr.kc) {
      const int64_t kc = std::min(pr.kc, pr.k - pc), kp = (kc + 1) / 2;
      const bool last_k = pc + kc >= pr.k;
      const bool silu = last_k && pr.epilogue.activation == GemmActivation::Silu;
      if (pr.b_rows) {
        for (int64_t q = 0; q < nc; q += kNr)
          pr.kernel->convert_rows(pr.b_rows + pc * pr.ldb + jc + q, pr.ldb, kc,
                                  static_cast<int>(std::min<int64_t>(kNr, nc - q)), bbuf + q * kp);
      } else {
        for (int64_t q = 0; q < nc; q += group * kNr) {
          const int64_t cols = std::min(group * kNr, nc - q);
          if (kc > 0) pr.b->pack(pc, kc, jc + q, cols, kNr, fbuf);
          for (int64_t t = 0; t < cols; t += kNr) pr.kernel->convert_b(fbuf + t * kc, kc, bbuf + (q + t) * kp);
        }
      }
      const uint32_t* a_block = pr.a + pc / 2 * m_padded;
      for (int64_t ic = m0; ic < m1; ic += mc_max) {
        const int64_t mc = std::min(mc_max, m1 - ic);
        for (int64_t jr = 0; jr < nc; jr += kNr) {
          const int nr = static_cast<int>(std::min<int64_t>(kNr, nc - jr));
          for (int64_t ir = 0; ir < mc; ir += kMr) {
            const int mr = static_cast<int>(std::min<int64_t>(kMr, mc - ir));
            const TileStore store =
                gemm_detail::tile_store(pr.epilogue, pr.alpha, pr.beta, pc, last_k, ic + ir, jc + jr);
            pr.kernel->run(kp, a_block + (ic + ir) * kp, bbuf + jr * kp, pr.c + (ic + ir) * pr.ldc + jc + jr, pr.ldc,
                           mr, nr, store, silu);
          }
        }
      }
      if (pr.k == 0) break;
    }
  }
}

// Below this many multiply-adds one thread: twice the FP32 driver's threshold, a BF16 multiply-add taking about
// half the time (MobileNetV3-L, BF16, two threads, alternating: 2.75 -> 2.1-2.4 ms when it was lowered from 2^24).
constexpr int64_t kSerialBelowMacs = int64_t(1) << 22;

// Chunks of whole micro-tiles, a contiguous share per thread, along N when M <= N (each chunk converts only its own B
// columns), along M otherwise (each chunk converts all of B: the late, small-N layers, where B is small).
void run_parallel(const Problem& pr) {
  int threads = 1;
  if (!omp_in_parallel() && pr.m * pr.n * pr.k >= kSerialBelowMacs) threads = num_threads();
  // As the FP32 driver with its pre-packed A: along N too whenever N gives every thread 4 micro-tiles (a chunk
  // of rows would convert all of B again).
  // (The FP32 driver's rule for widening layers, along M, made ResNet-152 slower here: 43.2 -> 47.9 ms on two
  // threads.)
  const bool split_n = pr.m <= pr.n || (pr.n + kNr - 1) / kNr >= 4 * threads;
  const int64_t unit = split_n ? kNr : kMr, extent = split_n ? pr.n : pr.m;
  const int64_t units = (extent + unit - 1) / unit;
  threads = static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(threads, units)));
  if (threads == 1) return run_tile_range(pr, 0, pr.m, 0, pr.n);
  // Up to three chunks per thread of at least 4 micro-tiles (a chunk of rows converts all of B: the FP32
  // driver's eight of 2 made EfficientNetV2-L slower here), a multiple of the thread count, sizes within one unit
  // of each other, handed out by BalancedRange: each thread starts on its own share (it keeps its part of the
  // image from one layer to the next: a dynamic schedule lost EfficientNetV2-L 57.9-58.4 -> 62.8-63.6 ms on two
  // threads), and a thread that is done takes chunks off the end of the other's share.
  const int64_t per_thread = std::clamp<int64_t>(units / (4 * threads), 1, 3);
  const int64_t chunks = threads * per_thread;
  BalancedRange range(chunks, threads);
#pragma omp parallel num_threads(threads)
  range.run(omp_get_thread_num(), [&](int64_t chunk) {
    const int64_t lo = chunk * units / chunks * unit, hi = std::min(extent, (chunk + 1) * units / chunks * unit);
    if (split_n) run_tile_range(pr, 0, pr.m, lo, hi);
    else run_tile_range(pr, lo, hi, 0, pr.n);
  });
}

}  // namespace

std::optional<Precision> parse_precision(const std::string& name) {
  if (name == "fp32") return Precision::Fp32;
  if (name == "bf16") return Precision::Bf16;
  return std::nullopt;
}

bool bf16_hardware() {
  const CpuFeatures& f = cpu_features();
  return f.avx512_bf16 && f.avx512f && f.avx512bw;
}

Precision packing_precision() { return packing_precision_state().load(std::memory_order_relaxed); }
void set_packing_precision(Precision p) { packing_precision_state().store(p, std::memory_order_relaxed); }

namespace gemm_bf16_detail {

const Bf16MicroKernel& bf16_plain_micro_kernel() {
  static const Bf16MicroKernel k{plain_tile, plain_convert_b, plain_convert_rows};
  return k;
}

// Layout: for each K block pc (of kc, the last one shorter), every MR-row panel of the whole M, each
// ceil(kc/2) x MR pairs; block pc starts at pc / 2 * round_up(M, MR) uint32, panel r of it at + r * MR * kp.
PackedA pack_a_bf16(const PackAShape& shape, const float* a) {
  const int64_t kc_max = k_block(shape.k);
  const int64_t m_padded = round_up(shape.m, kMr);
  int64_t words = 0;
  for (int64_t pc = 0; pc < shape.k; pc += kc_max) words += m_padded * ((std::min(kc_max, shape.k - pc) + 1) / 2);
  words = std::max<int64_t>(words, 1);
  uint32_t* data = static_cast<uint32_t*>(std::aligned_alloc(64, static_cast<size_t>(round_up(words * 4, 64))));
  if (!data) throw std::bad_alloc();
  std::shared_ptr<const uint32_t> panels(data, [](const uint32_t* p) { std::free(const_cast<uint32_t*>(p)); });
  auto at = [&](int64_t i, int64_t p) -> uint32_t {
    if (i >= shape.m || p >= shape.k) return 0;
    return float_to_bf16(shape.trans_a ? a[p * shape.lda + i] : a[i * shape.lda + p]);
  };
  for (int64_t pc = 0; pc < shape.k; pc += kc_max) {
    const int64_t kp = (std::min(kc_max, shape.k - pc) + 1) / 2;
    uint32_t* block = data + pc / 2 * m_padded;
    const int64_t end = std::min(kc_max, shape.k - pc) + pc;  // the block's last K value + 1
    for (int64_t r = 0; r < m_padded; r += kMr)
      for (int64_t q = 0; q < kp; ++q)
        for (int i = 0; i < kMr; ++i) {
          const int64_t p = pc + 2 * q;
          block[r * kp + q * kMr + i] = at(r + i, p) | (p + 1 < end ? at(r + i, p + 1) : 0u) << 16;
        }
  }
  const Isa isa = bf16_hardware() && active_isa() == Isa::Avx512 ? Isa::Avx512 : Isa::Scalar;
  return PackedABf16Access::make(std::move(panels), shape.m, shape.k, kc_max, isa);
}

const Bf16MicroKernel& bf16_micro_kernel_for(const PackedA& a) { return micro_kernel_for(a.isa()); }

const uint32_t* bf16_single_block_panels(const PackedA& a) {
  if (a.precision() != Precision::Bf16 || PackedABf16Access::kc(a) < a.k()) return nullptr;
  return PackedABf16Access::panels(a);
}

void sgemm_packed_a_bf16(const PackedA& a, int64_t n, const BPanelSource& b, float alpha, float beta, float* c,
                         int64_t ldc, const GemmEpilogue& epilogue) {
  Problem pr{&micro_kernel_for(a.isa()), a.m(), n, a.k(), PackedABf16Access::kc(a), alpha, beta,
             PackedABf16Access::panels(a), &b, nullptr, 0, c, ldc, epilogue};
  run_parallel(pr);
}

void sgemm_packed_a_bf16(const PackedA& a, const PackedGemmShape& s, float alpha, const float* b, float beta,
                         float* c, const GemmEpilogue& epilogue) {
  const TransposedMatrixPanels panels(b, s.ldb);
  Problem pr{&micro_kernel_for(a.isa()), a.m(), s.n, a.k(), PackedABf16Access::kc(a), alpha, beta,
             PackedABf16Access::panels(a), &panels, s.trans_b ? nullptr : b, s.ldb, c, s.ldc, epilogue};
  run_parallel(pr);
}

}  // namespace gemm_bf16_detail

}  // namespace omniloc::kernels
