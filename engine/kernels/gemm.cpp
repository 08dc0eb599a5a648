// The SGEMM driver, ISA-neutral: argument checks, the GotoBLAS/BLIS loop nest (NC columns of B, KC deep,
// MC rows of A), packing into micro-panels, the OpenMP split, and the pre-packed A operand. The register-tiled
// micro-kernels live in gemm_scalar.cpp / gemm_avx2.cpp / gemm_avx512.cpp (each with its own ISA flags) behind
// gemm_microkernel.h. Loop nest per thread, innermost last:
//   jc (NC cols) -> pc (KC deep: pack B panel) -> ic (MC rows: pack A block) -> jr (NR) -> ir (MR): micro-kernel
#include <omp.h>
#include <xmmintrin.h>  // SSE, part of x86-64 itself: the 4x4 transposes of the packing

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <new>
#include <stdexcept>
#include <string>

#include "engine/balanced_range.h"
#include "engine/kernels/cpu_features.h"
#include "engine/kernels/gemm.h"
#include "engine/kernels/gemm_bf16.h"
#include "engine/kernels/gemm_bf16_microkernel.h"
#include "engine/kernels/gemm_microkernel.h"
#include "engine/kernels/gemv.h"
#include "engine/kernels/scratch_buffer.h"
#include "engine/page_memory.h"
#include "engine/threading.h"

namespace omniloc::kernels {

using gemm_detail::MicroKernel;
using gemm_detail::TileStore;

struct PackedAAccess {
  static const float* panels(const PackedA& p) { return p.panels_.get(); }
  static int64_t kc(const PackedA& p) { return p.kc_; }
  static PackedA make(std::shared_ptr<const float> panels, int64_t m, int64_t k, int64_t kc, Isa isa) {
    PackedA out;
    out.panels_ = std::move(panels);
    out.m_ = m, out.k_ = k, out.kc_ = kc, out.isa_ = isa;
    return out;
  }
};

namespace {

const MicroKernel& micro_kernel_for(Isa isa) {
  switch (isa) {
    case Isa::Avx512: return gemm_detail::avx512_micro_kernel();
    case Isa::Avx2: return gemm_detail::avx2_micro_kernel();
    case Isa::Scalar: break;
  }
  return gemm_detail::scalar_micro_kernel();
}

int64_t round_up(int64_t x, int64_t to) { return (x + to - 1) / to * to; }

// K is cut into equal blocks of at most blocks.kc (a multiple of 8). Few, long K blocks matter more than an
// L1-resident B micro-panel here: each extra K block is another read-modify-write pass over C, which measured
// 10-15 % slower at 1024^3 on Zen 5 (docs/gemm.md).
int64_t k_block(const MicroKernel& mk, int64_t k) {
  const int64_t blocks = std::max<int64_t>(1, (k + mk.blocks.kc - 1) / mk.blocks.kc);
  return std::max<int64_t>(1, round_up((k + blocks - 1) / blocks, 8));
}

// As many MR-row panels as keep the MC x KC block of A near its L2 budget.
int64_t m_block(const MicroKernel& mk, int64_t kc) {
  const int64_t rows = mk.blocks.a_block_bytes / static_cast<int64_t>(sizeof(float)) / kc;
  return std::max<int64_t>(mk.mr, rows / mk.mr * mk.mr);
}

// One GEMM problem as the loop nest sees it. A is either raw (a, trans_a, lda) or pre-packed (a_packed: K
// blocks of kc, each holding every MR-row panel of the whole M, see pack_a_panels); likewise B (b_packed: K
// blocks, each holding every NR-column panel of the whole N).
struct Problem {
  const MicroKernel* kernel;
  int64_t m, n, k, kc;
  float alpha, beta;
  const float* a;
  bool trans_a;
  int64_t lda;
  const float* a_packed;
  const float* b;
  bool trans_b;
  int64_t ldb;
  const float* b_packed;
  const BPanelSource* b_source;  // when set, op(B) comes from it (b, trans_b, ldb unused)
  float* c;
  int64_t ldc;
  GemmEpilogue epilogue;
};

// dst[p * panel + i] = src[i * ld + p] for i < live, p < kc: one panel from `live` rows read along their
// length (A not transposed, or B transposed). 4 x 4 blocks go through SSE registers, which is ~4x faster than
// element by element and matters: packing A is ~10 % of a 1024 x 256 x 256 product otherwise.
void pack_transposed(const float* src, int64_t ld, int live, int64_t kc, int panel, float* dst) {
  int i = 0;
  for (; i + 4 <= live; i += 4) {
    const float* r0 = src + i * ld;
    const float* r1 = r0 + ld;
    const float* r2 = r1 + ld;
    const float* r3 = r2 + ld;
    int64_t p = 0;
    for (; p + 4 <= kc; p += 4) {
      __m128 x0 = _mm_loadu_ps(r0 + p), x1 = _mm_loadu_ps(r1 + p), x2 = _mm_loadu_ps(r2 + p),
             x3 = _mm_loadu_ps(r3 + p);
      _MM_TRANSPOSE4_PS(x0, x1, x2, x3);
      float* out = dst + p * panel + i;
      _mm_storeu_ps(out, x0);
      _mm_storeu_ps(out + panel, x1);
      _mm_storeu_ps(out + 2 * panel, x2);
      _mm_storeu_ps(out + 3 * panel, x3);
    }
    for (; p < kc; ++p) {
      float* out = dst + p * panel + i;
      out[0] = r0[p];
      out[1] = r1[p];
      out[2] = r2[p];
      out[3] = r3[p];
    }
  }
  // Two rows left (MR = 14 leaves 12 and 13): interleaved pairwise, two floats per store.
  for (; i + 2 <= live; i += 2) {
    const float* r0 = src + i * ld;
    const float* r1 = r0 + ld;
    int64_t p = 0;
    for (; p + 4 <= kc; p += 4) {
      const __m128 x0 = _mm_loadu_ps(r0 + p), x1 = _mm_loadu_ps(r1 + p);
      const __m128 lo = _mm_unpacklo_ps(x0, x1), hi = _mm_unpackhi_ps(x0, x1);
      float* out = dst + p * panel + i;
      _mm_storel_pi(reinterpret_cast<__m64*>(out), lo);
      _mm_storeh_pi(reinterpret_cast<__m64*>(out + panel), lo);
      _mm_storel_pi(reinterpret_cast<__m64*>(out + 2 * panel), hi);
      _mm_storeh_pi(reinterpret_cast<__m64*>(out + 3 * panel), hi);
    }
    for (; p < kc; ++p) {
      dst[p * panel + i] = r0[p];
      dst[p * panel + i + 1] = r1[p];
    }
  }
  for (; i < live; ++i) {
    const float* row = src + i * ld;
    for (int64_t p = 0; p < kc; ++p) dst[p * panel + i] = row[p];
  }
  for (i = live; i < panel; ++i)
    for (int64_t p = 0; p < kc; ++p) dst[p * panel + i] = 0.0f;
}

// op(A)[i0 : i0+rows, p0 : p0+kc] into ceil(rows/MR) panels of kc x MR, zero-padded past the last row.
void pack_a_panels(const float* a, bool trans_a, int64_t lda, int64_t i0, int64_t rows, int64_t p0, int64_t kc,
                   int mr, float* dst) {
  for (int64_t r = 0; r < rows; r += mr, dst += mr * kc) {
    const int live = static_cast<int>(std::min<int64_t>(mr, rows - r));
    if (trans_a) {
      for (int64_t p = 0; p < kc; ++p) {
        const float* src = a + (p0 + p) * lda + i0 + r;
        float* out = dst + p * mr;
        for (int i = 0; i < live; ++i) out[i] = src[i];
        for (int i = live; i < mr; ++i) out[i] = 0.0f;
      }
    } else {
      pack_transposed(a + (i0 + r) * lda + p0, lda, live, kc, mr, dst);
    }
  }
}

// op(B)[p0 : p0+kc, j0 : j0+cols] into ceil(cols/NR) panels of kc x NR, zero-padded past the last column.
void pack_b_panels(const float* b, bool trans_b, int64_t ldb, int64_t p0, int64_t kc, int64_t j0, int64_t cols,
                   int nr, float* dst) {
  for (int64_t q = 0; q < cols; q += nr, dst += nr * kc) {
    const int live = static_cast<int>(std::min<int64_t>(nr, cols - q));
    if (trans_b) {
      pack_transposed(b + (j0 + q) * ldb + p0, ldb, live, kc, nr, dst);
    } else {
      if (live == 32 && nr == 32) {
        // The full AVX-512 panel: a fixed-size copy the compiler inlines (no memcpy call per 128-byte row).
        for (int64_t p = 0; p < kc; ++p) std::memcpy(dst + p * 32, b + (p0 + p) * ldb + j0 + q, 32 * sizeof(float));
        continue;
      }
      for (int64_t p = 0; p < kc; ++p) {
        const float* src = b + (p0 + p) * ldb + j0 + q;
        float* out = dst + p * nr;
        std::memcpy(out, src, sizeof(float) * live);
        for (int j = live; j < nr; ++j) out[j] = 0.0f;
      }
    }
  }
}

// op(B)[p0 : p0+kc, j0 : j0+cols] of the problem into panels, from its matrix or its source.
void pack_b(const Problem& pr, int64_t p0, int64_t kc, int64_t j0, int64_t cols, int nr, float* dst) {
  if (pr.b_source) pr.b_source->pack(p0, kc, j0, cols, nr, dst);
  else pack_b_panels(pr.b, pr.trans_b, pr.ldb, p0, kc, j0, cols, nr, dst);
}

// The largest A packed whole by run_tile_range (16 MB: K up to ~20,000 at 196 rows).
constexpr int64_t kPackAOnceMaxFloats = int64_t(4) << 20;

// C[m0:m1, n0:n1] on the calling thread. m0 is a multiple of MR when A is pre-packed, n0 a multiple of NR
// when B is.
void run_tile_range(const Problem& pr, int64_t m0, int64_t m1, int64_t n0, int64_t n1) {
  static thread_local ScratchBuffer a_scratch, b_scratch;
  const MicroKernel& mk = *pr.kernel;
  const int64_t mc_max = m_block(mk, pr.kc), kc_max = pr.kc;
  // When all of this range's rows fit one A block, each B block meets that one A block only: a B block small
  // enough to stay in L2 beside it then beats a big one that spills to L3 between its packing and its use
  // (small-M convolutions: ResNet's 64- and 128-channel 3x3 layers, the stems).
  int64_t nc_max = mk.blocks.nc;
  if (m1 - m0 <= mc_max) {
    const int64_t l2_budget = 768 << 10, a_bytes = round_up(m1 - m0, mk.mr) * kc_max * 4;
    const int64_t fit = (l2_budget - a_bytes) / (kc_max * 4) / mk.nr * mk.nr;
    nc_max = std::clamp<int64_t>(fit, 4 * mk.nr, nc_max);
  }
  float* b_buf = pr.b_packed ? nullptr : b_scratch.get(kc_max * round_up(std::min(nc_max, n1 - n0), mk.nr));
  // One A block holding every row of the range, met by several B column blocks: A is packed once, all of K,
  // instead of once per column block (192 x 4096 x 768 on one thread packed its 590 KB A 32 times, once per
  // 128-column block: 0.83-0.86x OpenBLAS in session 10, 1.07x now). Bounded (16 MB) so a long-K product
  // keeps to its one-block scratch.
  const int64_t rows_padded = round_up(m1 - m0, mk.mr);
  const bool pack_a_once = !pr.a_packed && m1 - m0 <= mc_max && n1 - n0 > nc_max && pr.k > 0 &&
                           rows_padded * pr.k <= kPackAOnceMaxFloats;
  float* a_buf = pr.a_packed ? nullptr
                             : a_scratch.get(pack_a_once ? rows_padded * pr.k
                                                         : kc_max * round_up(std::min(mc_max, m1 - m0), mk.mr));
  if (pack_a_once)
    for (int64_t pc = 0; pc < pr.k; pc += kc_max)
      pack_a_panels(pr.a, pr.trans_a, pr.lda, m0, m1 - m0, pc, std::min(kc_max, pr.k - pc), mk.mr,
                    a_buf + pc * rows_padded);
  const int64_t m_padded = round_up(pr.m, mk.mr), n_padded = round_up(pr.n, mk.nr);
  for (int64_t jc = n0; jc < n1; jc += nc_max) {
    const int64_t nc = std::min(nc_max, n1 - jc);
    for (int64_t pc = 0; pc < pr.k; pc += kc_max) {
      const int64_t kc = std::min(kc_max, pr.k - pc);
      const bool last_k = pc + kc >= pr.k;
      const float* b_block;
      if (pr.b_packed) {
        b_block = pr.b_packed + pc * n_padded + jc * kc;
      } else {
        pack_b(pr, pc, kc, jc, nc, mk.nr, b_buf);
        b_block = b_buf;
      }
      for (int64_t ic = m0; ic < m1; ic += mc_max) {
        const int64_t mc = std::min(mc_max, m1 - ic);
        const float* a_block;
        if (pr.a_packed) {
          a_block = pr.a_packed + pc * m_padded + ic * kc;
        } else if (pack_a_once) {
          a_block = a_buf + pc * rows_padded;  // ic == m0: the range is one A block
        } else {
          pack_a_panels(pr.a, pr.trans_a, pr.lda, ic, mc, pc, kc, mk.mr, a_buf);
          a_block = a_buf;
        }
        for (int64_t jr = 0; jr < nc; jr += mk.nr) {
          const int nr = static_cast<int>(std::min<int64_t>(mk.nr, nc - jr));
          const float* b_panel = b_block + jr * kc;
          for (int64_t ir = 0; ir < mc; ir += mk.mr) {
            const int mr = static_cast<int>(std::min<int64_t>(mk.mr, mc - ir));
            const TileStore store =
                gemm_detail::tile_store(pr.epilogue, pr.alpha, pr.beta, pc, last_k, ic + ir, jc + jr);
            mk.run(kc, a_block + ir * kc, b_panel, pr.c + (ic + ir) * pr.ldc + jc + jr, pr.ldc, mr, nr, store);
          }
        }
      }
    }
  }
}

// K == 0: op(A)op(B) is all zeros, only beta*C and the epilogue remain.
void scale_only(const Problem& pr) {
  for (int64_t i = 0; i < pr.m; ++i)
    for (int64_t j = 0; j < pr.n; ++j) {
      float& out = pr.c[i * pr.ldc + j];
      float v = pr.beta == 0.0f ? 0.0f : pr.beta * out;
      if (pr.epilogue.row_bias) v += pr.epilogue.row_bias[i];
      if (pr.epilogue.col_bias) v += pr.epilogue.col_bias[j];
      if (pr.epilogue.residual) v += pr.epilogue.residual[i * pr.epilogue.ldr + j];
      if (pr.epilogue.activation == GemmActivation::Relu && v < 0.0f) v = 0.0f;
      out = v;
    }
}

// Below this many multiply-adds a problem runs on one thread: waking a second costs a few microseconds,
// about what 2^21 FMAs take on one core (measured with bench_gemm, docs/gemm.md). (At 2^23, MobileNetV3-L's
// 672 -> 160 projection on its 4x16 map, 6.9 M, ran on one thread: 0.09 ms, 0.05 ms on two.)
constexpr int64_t kSerialBelowMacs = int64_t(1) << 21;

// Splits C over threads along one dimension, each thread starting on a fixed, contiguous share (as a static
// schedule would give it; a faster core then takes chunks off the end of a slower one's share, BalancedRange):
// consecutive layers then give a thread the same part of the image, whose activations are still in its own
// L2. A dynamic hand-out let the threads swap halves from one layer to the next, every read then crossing to
// the other core: ResNet-152 on two threads, idle machine, three alternating runs, 75.7-76.2 -> 73.0-75.1 ms.
// Along N when M <= N: A, which every chunk needs, is first packed once for the whole problem (the threads
// share that work) and each chunk packs only its own columns of B. Along M otherwise, with B packed once.
// Chunks are whole micro-tiles, so no tile straddles two threads.
// A pre-packed A (conv weights) splits by the same rule when N gives every thread 4 micro-tiles: along N each
// thread reads all of A and its share of B, along M its share of A and all of B (packed jointly), so per
// thread M*K + K*N/T against M*K/T + K*N floats, i.e. along N exactly when M <= N. Along N there is then
// nothing to pack jointly and no barrier, each thread packing just its own B columns; along M each thread's
// share of A is one L2 block met by all of N. History, two threads, alternating runs: pre-packed products went
// along N, then the widening ones (M > K) along M, which took ResNet-152's 36 256 -> 1024 layers 13.9 -> 12.6
// ms and ConvNeXt-L 258 -> 248 ms; session 11 moved the square ones (ResNeXt-101's 45 1024 x 1024 on 8x32,
// 1.68x on two threads by --profile) to M too (the network 114.6-115.9 -> 109.0-110.3 ms), then this rule the
// narrowing layers on small maps (ConvNeXt-L's fc2 768 <- 3072 on 8x32 streamed its 9.4 MB of weights past
// both threads: 1.71x by --profile), ConvNeXt-L 244.6-246.0 -> 238.4-240.5 ms over four pairs, ResNet-152
// 72.9-73.4 -> 72.2-72.3, ResNeXt-101 110.3-112.1 -> 109.9, EfficientNetV2-L and MobileNetV3-L within noise.
// A pre-packed A this small (floats) splits along N even when M > N: it fits whole in each core's L1 or L2.
// (Written for the stems, 3 input channels, K of 27 to 363, when they split along M as widening layers and
// shared one B packed by both threads, half of it read across cores: EfficientNetV2-L's 3 -> 32 stem, two
// threads, bench_conv, slower than one thread, 304-322 against 254 us. M <= N sends them along N anyway.)
constexpr int64_t kSmallPackedA = 64 * 1024;

// Rows or columns per thread from which a product of two raw operands runs without a jointly packed operand
// (run_parallel).
constexpr int64_t kPrivateMinExtent = 1024;

void run_parallel(const Problem& pr) {
  const MicroKernel& mk = *pr.kernel;
  int threads = 1;
  if (!omp_in_parallel() && pr.m * pr.n * pr.k >= kSerialBelowMacs) threads = num_threads();
  const bool split_n = pr.a_packed ? (pr.n + mk.nr - 1) / mk.nr >= 4 * threads &&
                                         (pr.m <= pr.n || pr.m * pr.k <= kSmallPackedA)
                                   : pr.m <= pr.n;
  const int64_t unit = split_n ? mk.nr : mk.mr;
  const int64_t extent = split_n ? pr.n : pr.m;
  const int64_t units = (extent + unit - 1) / unit;
  threads = static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(threads, units)));
  if (threads == 1) {
    run_tile_range(pr, 0, pr.m, 0, pr.n);
    return;
  }
  // Up to eight chunks per thread, none narrower than 2 micro-tiles (64 columns / 28 rows with AVX-512) unless
  // the whole extent is, and always a multiple of the thread count with sizes differing by at most one unit:
  // equal threads then finish together, and a core that runs slower (docs/threading.md: this host's two are
  // not always equal) gives its last chunks to the other. (Chunks of a fixed size left a short last chunk, so
  // one thread did 18 of 32 units in ResNet-152's 512x1024x128 layer2 pointwise: 1.41x on two threads. Three
  // chunks per thread of at least 4 tiles were too coarse to hand over: a 4 % slower core still set the pace.)
  // Neither operand pre-packed and at least kPrivateMinExtent rows or columns per thread: one chunk per thread,
  // run as one thread would run it, packing the operand every chunk needs itself inside its own loop (twice the
  // packing of that operand in all, but overlapped with the arithmetic and with no barrier), where packing it
  // jointly first is a phase at memory speed before any arithmetic. Two threads, alternating: 2048^3 400-419 ->
  // 419-425 GFLOP/s (OpenBLAS 399-413 in the same minutes), 1024 x 4096 x 1024 and 4096 x 1024 x 1024 within
  // noise. With 512 per thread 1024^3 gained too (404-425 -> 420-428) but ResNet-152's training step lost 1.2 %
  // (5.42 -> 5.49 s); at 1024 it is unchanged (5.58-5.65 s both ways).
  const bool pack_privately = !pr.a_packed && !pr.b_packed && extent / threads >= kPrivateMinExtent;
  const int64_t per_thread = pack_privately ? 1 : std::clamp<int64_t>(units / (2 * threads), 1, 8);
  const int64_t chunks = threads * per_thread;

  // The shared operand, packed in full: K blocks of kc, each with every panel of the whole extent.
  static thread_local ScratchBuffer shared_scratch;
  Problem run = pr;
  const int shared_panel = split_n ? mk.mr : mk.nr;
  const int64_t shared_extent = split_n ? pr.m : pr.n;
  const int64_t shared_padded = round_up(shared_extent, shared_panel);
  const bool pack_shared = !pack_privately && (split_n ? pr.a_packed == nullptr : pr.b_packed == nullptr);
  float* shared = pack_shared ? shared_scratch.get(shared_padded * pr.k) : nullptr;
  if (pack_shared) (split_n ? run.a_packed : run.b_packed) = shared;
  const int64_t k_blocks = (pr.k + pr.kc - 1) / pr.kc;
  const int64_t shared_panels = shared_padded / shared_panel;

  BalancedRange range(chunks, threads);
#pragma omp parallel num_threads(threads)
  {
    if (pack_shared) {
#pragma omp for collapse(2) schedule(static)
      for (int64_t q = 0; q < k_blocks; ++q)
        for (int64_t r = 0; r < shared_panels; ++r) {
          const int64_t pc = q * pr.kc, kc = std::min(pr.kc, pr.k - pc);
          const int64_t first = r * shared_panel, rows = std::min<int64_t>(shared_panel, shared_extent - first);
          float* dst = shared + pc * shared_padded + first * kc;
          if (split_n) pack_a_panels(pr.a, pr.trans_a, pr.lda, first, rows, pc, kc, mk.mr, dst);
          else pack_b(pr, pc, kc, first, rows, mk.nr, dst);
        }
    }  // the implicit barrier of the omp for: the shared panels are complete
    auto body = [&](int64_t chunk) {
      const int64_t lo = chunk * units / chunks * unit, hi = std::min(extent, (chunk + 1) * units / chunks * unit);
      if (split_n) run_tile_range(run, 0, pr.m, lo, hi);
      else run_tile_range(run, lo, hi, 0, pr.n);
    };
    range.run(omp_get_thread_num(), body);
  }
}

void check_operand(const char* what, const void* ptr, int64_t rows, int64_t cols, int64_t ld) {
  if (rows == 0 || cols == 0) return;
  if (!ptr) throw std::invalid_argument(std::string("sgemm: ") + what + " is null for a " + std::to_string(rows) +
                                        "x" + std::to_string(cols) + " operand");
  if (ld < cols)
    throw std::invalid_argument(std::string("sgemm: leading dimension of ") + what + " is " + std::to_string(ld) +
                                ", less than its row width " + std::to_string(cols));
}

void check_shape(const GemmShape& s) {
  if (s.m < 0 || s.n < 0 || s.k < 0)
    throw std::invalid_argument("sgemm: negative dimension (m=" + std::to_string(s.m) + ", n=" +
                                std::to_string(s.n) + ", k=" + std::to_string(s.k) + ")");
}

void run(Problem& pr) {
  if (pr.m == 0 || pr.n == 0) return;
  if (pr.k == 0) return scale_only(pr);
  run_parallel(pr);
}

}  // namespace

void sgemm(const GemmShape& s, float alpha, const float* a, const float* b, float beta, float* c,
           const GemmEpilogue& epilogue) {
  check_shape(s);
  if (s.m == 0 || s.n == 0) return;
  if (s.k > 0) {
    check_operand("A", a, s.trans_a ? s.k : s.m, s.trans_a ? s.m : s.k, s.lda);
    check_operand("B", b, s.trans_b ? s.n : s.k, s.trans_b ? s.k : s.n, s.ldb);
  }
  check_operand("C", c, s.m, s.n, s.ldc);
  // A row or column vector (batch-1 linear layers, SE blocks' 1x1 convs): read the matrix once instead of
  // packing it for a tile that would be 13/14 or 31/32 padding (engine/kernels/gemv.h).
  if (sgemv_if_vector(s, alpha, a, b, beta, c, epilogue)) return;
  const MicroKernel& mk = micro_kernel_for(active_isa());
  Problem pr{&mk,    s.m,      s.n,       s.k,   k_block(mk, s.k), alpha, beta, a, s.trans_a, s.lda,
             nullptr, b,        s.trans_b, s.ldb, nullptr,          nullptr, c,  s.ldc, epilogue};
  run(pr);
}

void sgemm(const GemmShape& s, float alpha, const float* a, const float* b, float beta, float* c) {
  sgemm(s, alpha, a, b, beta, c, GemmEpilogue{});
}

// Layout: for each K block pc (of kc, the last one shorter), every MR-row panel of the whole M, each kc x MR;
// block pc starts at pc * round_up(M, MR), panel r of it at + r * MR * kc.
namespace {
void check_pack_shape(const char* what, const PackAShape& shape, const float* a) {
  if (shape.m < 0 || shape.k < 0)
    throw std::invalid_argument(std::string(what) + ": negative dimension (m=" + std::to_string(shape.m) + ", k=" +
                                std::to_string(shape.k) + ")");
  check_operand("A", a, shape.trans_a ? shape.k : shape.m, shape.trans_a ? shape.m : shape.k, shape.lda);
}

int64_t packed_floats(const MicroKernel& mk, const PackAShape& shape) {
  return round_up(std::max<int64_t>(1, round_up(shape.m, mk.mr) * shape.k), 16);
}

// The panels into `data`, panel by panel in parallel when there are many (a training step packs every
// convolution's weights again: ResNet-152's are 222 MB).
PackedA fill_packed_a(const PackAShape& shape, const float* a, Isa isa, std::shared_ptr<const float> panels) {
  const MicroKernel& mk = micro_kernel_for(isa);
  const int64_t m_padded = round_up(shape.m, mk.mr), panels_m = m_padded / mk.mr;
  float* data = const_cast<float*>(panels.get());
  const int64_t kc_max = k_block(mk, shape.k), k_blocks = (shape.k + kc_max - 1) / kc_max;
  PackedA out = PackedAAccess::make(std::move(panels), shape.m, shape.k, kc_max, isa);
#pragma omp parallel for collapse(2) schedule(static) if (!omp_in_parallel() && m_padded * shape.k >= (1 << 18))
  for (int64_t q = 0; q < k_blocks; ++q)
    for (int64_t r = 0; r < panels_m; ++r) {
      const int64_t pc = q * kc_max, kc = std::min(kc_max, shape.k - pc), i0 = r * mk.mr;
      pack_a_panels(a, shape.trans_a, shape.lda, i0, std::min<int64_t>(mk.mr, shape.m - i0), pc, kc, mk.mr,
                    data + pc * m_padded + i0 * kc);
    }
  return out;
}
}  // namespace

PackedA pack_a(const PackAShape& shape, const float* a) {
  check_pack_shape("pack_a", shape, a);
  const Isa isa = active_isa();
  // Whole pages from the kernel (huge ones from 2 MiB up, page_memory.h): weights are the biggest buffers.
  const size_t bytes = static_cast<size_t>(packed_floats(micro_kernel_for(isa), shape)) * 4;
  float* data = static_cast<float*>(map_pages(bytes));
  auto unmap = [bytes](const float* p) { unmap_pages(const_cast<float*>(p), bytes); };
  return fill_packed_a(shape, a, isa, std::shared_ptr<const float>(data, unmap));
}

int64_t pack_a_floats(const PackAShape& shape) { return packed_floats(micro_kernel_for(active_isa()), shape); }

PackedA pack_a_into(const PackAShape& shape, const float* a, float* buffer, int64_t buffer_floats) {
  check_pack_shape("pack_a_into", shape, a);
  const Isa isa = active_isa();
  const int64_t need = packed_floats(micro_kernel_for(isa), shape);
  if (!buffer || buffer_floats < need)
    throw std::invalid_argument("pack_a_into: a buffer of " + std::to_string(buffer_floats) + " floats for " +
                                std::to_string(need));
  return fill_packed_a(shape, a, isa, std::shared_ptr<const float>(buffer, [](const float*) {}));
}

int64_t PackedALayout::floats() const { return packed_floats(micro_kernel_for(isa), {.m = m, .k = k}); }

PackedALayout packed_a_layout(int64_t m, int64_t k, Isa isa) {
  if (m < 0 || k < 0)
    throw std::invalid_argument("packed_a_layout: negative dimension (m=" + std::to_string(m) + ", k=" +
                                std::to_string(k) + ")");
  const MicroKernel& mk = micro_kernel_for(isa);
  return {.m = m, .k = k, .mr = mk.mr, .kc = k_block(mk, k), .m_padded = round_up(m, mk.mr), .isa = isa};
}

PackedA packed_a_view(const PackedALayout& layout, const float* panels) {
  PackedA out;
  // The aliasing constructor with no owner: a non-owning pointer without a control block, so making a view
  // allocates nothing (the Winograd driver makes them at every forward).
  out.panels_ = std::shared_ptr<const float>(std::shared_ptr<const float>(), panels);
  out.m_ = layout.m, out.k_ = layout.k, out.kc_ = layout.kc, out.isa_ = layout.isa;
  return out;
}

PackedA pack_a(const PackAShape& shape, const float* a, Precision precision) {
  if (precision == Precision::Fp32) return pack_a(shape, a);
  check_pack_shape("pack_a", shape, a);
  return gemm_bf16_detail::pack_a_bf16(shape, a);
}

const char* precision_name(Precision p) { return p == Precision::Bf16 ? "bf16" : "fp32"; }

void sgemm_packed_a(const PackedA& a, const PackedGemmShape& s, float alpha, const float* b, float beta, float* c,
                    const GemmEpilogue& epilogue) {
  if (a.empty()) throw std::invalid_argument("sgemm_packed_a: the PackedA is empty (default-constructed)");
  if (s.n < 0) throw std::invalid_argument("sgemm_packed_a: negative n=" + std::to_string(s.n));
  if (a.m() == 0 || s.n == 0) return;
  if (a.k() > 0) check_operand("B", b, s.trans_b ? s.n : a.k(), s.trans_b ? a.k() : s.n, s.ldb);
  check_operand("C", c, a.m(), s.n, s.ldc);
  if (a.precision() == Precision::Bf16) return gemm_bf16_detail::sgemm_packed_a_bf16(a, s, alpha, b, beta, c, epilogue);
  const MicroKernel& mk = micro_kernel_for(a.isa());
  if (s.n == 1 && a.k() > 0)
    return sgemv_packed_panels({.panels = PackedAAccess::panels(a), .m = a.m(), .k = a.k(), .mr = mk.mr,
                                .kc = PackedAAccess::kc(a)},
                               b, s.trans_b ? 1 : s.ldb, alpha, beta, c, s.ldc, epilogue);
  Problem pr{&mk,    a.m(), s.n,       a.k(), PackedAAccess::kc(a), alpha, beta, nullptr, false, 0,
             PackedAAccess::panels(a), b,     s.trans_b, s.ldb, nullptr, nullptr, c, s.ldc, epilogue};
  run(pr);
}

int64_t packed_a_row_panel(const PackedA& a) {
  if (a.precision() == Precision::Bf16) return gemm_bf16_detail::kMr;
  return micro_kernel_for(a.isa()).mr;
}

void sgemm_packed_a_rows(const PackedA& a, int64_t m_begin, int64_t m_end, const PackedGemmShape& s, float alpha,
                         const float* b, float beta, float* c, const GemmEpilogue& epilogue) {
  if (a.empty()) throw std::invalid_argument("sgemm_packed_a_rows: the PackedA is empty (default-constructed)");
  if (a.precision() != Precision::Fp32) throw std::invalid_argument("sgemm_packed_a_rows: a BF16 PackedA");
  const MicroKernel& mk = micro_kernel_for(a.isa());
  if (m_begin < 0 || m_end > a.m() || m_begin > m_end || m_begin % mk.mr != 0)
    throw std::invalid_argument("sgemm_packed_a_rows: rows [" + std::to_string(m_begin) + ", " +
                                std::to_string(m_end) + ") of " + std::to_string(a.m()) +
                                " (the first must be a multiple of " + std::to_string(mk.mr) + ")");
  if (s.n < 0) throw std::invalid_argument("sgemm_packed_a_rows: negative n=" + std::to_string(s.n));
  if (m_begin == m_end || s.n == 0) return;
  if (a.k() > 0) check_operand("B", b, s.trans_b ? s.n : a.k(), s.trans_b ? a.k() : s.n, s.ldb);
  check_operand("C", c, a.m(), s.n, s.ldc);
  Problem pr{&mk,    a.m(), s.n,       a.k(), PackedAAccess::kc(a), alpha, beta, nullptr, false, 0,
             PackedAAccess::panels(a), b,     s.trans_b, s.ldb, nullptr, nullptr, c, s.ldc, epilogue};
  if (pr.k == 0) {
    Problem rows = pr;
    rows.m = m_end - m_begin;
    rows.c = c + m_begin * s.ldc;
    if (epilogue.row_bias) rows.epilogue.row_bias += m_begin;
    if (epilogue.residual) rows.epilogue.residual += m_begin * epilogue.ldr;
    return scale_only(rows);
  }
  run_tile_range(pr, m_begin, m_end, 0, s.n);
}

void sgemm_packed_a(const PackedA& a, int64_t n, const BPanelSource& b, float alpha, float beta, float* c,
                    int64_t ldc, const GemmEpilogue& epilogue) {
  if (a.empty()) throw std::invalid_argument("sgemm_packed_a: the PackedA is empty (default-constructed)");
  if (n < 0) throw std::invalid_argument("sgemm_packed_a: negative n=" + std::to_string(n));
  if (a.m() == 0 || n == 0) return;
  check_operand("C", c, a.m(), n, ldc);
  if (a.precision() == Precision::Bf16)
    return gemm_bf16_detail::sgemm_packed_a_bf16(a, n, b, alpha, beta, c, ldc, epilogue);
  const MicroKernel& mk = micro_kernel_for(a.isa());
  Problem pr{&mk,    a.m(), n,     a.k(), PackedAAccess::kc(a), alpha, beta, nullptr, false, 0,
             PackedAAccess::panels(a), nullptr, false, 0, nullptr, &b, c, ldc, epilogue};
  run(pr);
}

}  // namespace omniloc::kernels
