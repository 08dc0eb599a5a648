// The GEMV driver, ISA-neutral: which form a vector problem takes (gemv.h), gathering a strided vector, the
// OpenMP split over blocks of outputs, and the epilogue. The sums themselves come from the active ISA's kernels
// (gemv_avx2.cpp, gemv_avx512.cpp; the scalar ones are the reference loops of gemv.h).
#include "engine/kernels/gemv.h"

#include <omp.h>

#include <algorithm>
#include <vector>

#include "engine/kernels/cpu_features.h"
#include "engine/threading.h"

namespace omniloc::kernels {

namespace gemv_detail {
const GemvKernels& scalar_gemv_kernels() {
  static const GemvKernels k{dot_reference<float>, axpy_reference<float>, panel_reference<float>};
  return k;
}
}  // namespace gemv_detail

namespace {

using gemv_detail::GemvKernels;

const GemvKernels& kernels_for(Isa isa) {
  switch (isa) {
    case Isa::Avx512: return gemv_detail::avx512_gemv_kernels();
    case Isa::Avx2: return gemv_detail::avx2_gemv_kernels();
    case Isa::Scalar: break;
  }
  return gemv_detail::scalar_gemv_kernels();
}

// Outputs per block (the unit of the OpenMP split and the size of the on-stack sum buffer): the dot form's
// rows are independent, 256 is plenty; the axpy form re-reads its block of sums once per 4 matrix rows, so its
// block is as wide as stays in L1 (8 KiB).
constexpr int64_t kMaxDotBlock = 256, kMaxAxpyBlock = 2048;
// Below this many matrix elements (256 KiB of floats, ~15 us at one core's share of memory bandwidth) one thread
// streams the matrix faster than waking another costs; above it, each thread gets at least half of this. (At
// 1 MiB, EfficientNetV2-L's squeeze-excitation 1x1 convs, 96x2304 and 56x1344, ran on one thread: their 2-thread
// time 3.8-4.3 -> 3.1-3.7 ms with this threshold, two alternating runs under load.)
constexpr int64_t kParallelMinElements = int64_t(1) << 16;

// One vector problem in the dot or axpy form of gemv.h, with where its outputs go.
struct VectorProblem {
  bool dot = true;
  const float* mat = nullptr;
  int64_t ld = 0;
  int64_t outputs = 0, k = 0;
  const float* x = nullptr;      // contiguous, k values
  float* out = nullptr;
  int64_t out_stride = 1;        // 1 for m == 1 (a row of C), ldc for n == 1 (a column)
  float alpha = 1.0f, beta = 0.0f;
  // The epilogue's biases, advanced by their step per output: row_bias steps 1 along a column of C (n == 1)
  // and 0 along its one row (m == 1), col_bias the other way round.
  const float* row_bias = nullptr;
  const float* col_bias = nullptr;
  int64_t row_bias_step = 0, col_bias_step = 0;
  const float* residual = nullptr;  // residual[i * ldr + j]: stepped by ldr along a column, 1 along the row
  int64_t residual_step = 0;
  bool relu = false;
};

// C = act(alpha * sum + beta * C + row_bias + col_bias + residual), in the order of the GEMM's epilogue.
void finish_block(const VectorProblem& vp, int64_t first, int64_t count, const float* sums) {
  for (int64_t r = 0; r < count; ++r) {
    float& c = vp.out[(first + r) * vp.out_stride];
    float v = vp.alpha * sums[r];
    if (vp.beta != 0.0f) v += vp.beta * c;
    if (vp.row_bias) v += vp.row_bias[(first + r) * vp.row_bias_step];
    if (vp.col_bias) v += vp.col_bias[(first + r) * vp.col_bias_step];
    if (vp.residual) v += vp.residual[(first + r) * vp.residual_step];
    if (vp.relu && v < 0.0f) v = 0.0f;  // NaN stays NaN, as torch.relu
    c = v;
  }
}

void run_block(const GemvKernels& kern, const VectorProblem& vp, int64_t first, int64_t count) {
  float sums[kMaxAxpyBlock];
  if (vp.dot) kern.dot(vp.mat + first * vp.ld, vp.ld, count, vp.x, vp.k, sums);
  else kern.axpy(vp.mat + first, vp.ld, count, vp.x, vp.k, sums);
  finish_block(vp, first, count, sums);
}

// Threads worth waking for a matrix of `elements` floats (kParallelMinElements above).
int threads_for(int64_t elements) {
  if (omp_in_parallel() || elements < kParallelMinElements) return 1;
  return static_cast<int>(std::min<int64_t>(num_threads(), elements / (kParallelMinElements / 2)));
}

// body(b) for b in [0, blocks), on min(threads, blocks) threads handing the blocks out dynamically.
template <class Body>
void for_blocks(int threads, int64_t blocks, Body body) {
  threads = static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(threads, blocks)));
  if (threads == 1) {
    for (int64_t b = 0; b < blocks; ++b) body(b);
    return;
  }
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
  for (int64_t b = 0; b < blocks; ++b) body(b);
}

// The kernels read x contiguously: a strided vector (a column of a row-major matrix) is copied once into a
// per-thread buffer.
const float* contiguous_vector(const float* v, int64_t stride, int64_t k) {
  if (stride == 1) return v;
  static thread_local std::vector<float> gathered;
  gathered.resize(static_cast<size_t>(k));
  for (int64_t p = 0; p < k; ++p) gathered[static_cast<size_t>(p)] = v[p * stride];
  return gathered.data();
}

void run(const GemvKernels& kern, const VectorProblem& vp) {
  const int threads = threads_for(vp.outputs * vp.k);
  // Blocks of whole 16-float vectors, about four per thread so a delayed thread does not hold the rest up.
  const int64_t max_block = vp.dot ? kMaxDotBlock : kMaxAxpyBlock;
  int64_t block = max_block;
  if (threads > 1) {
    const int64_t want = (vp.outputs + 4 * threads - 1) / (4 * threads);
    block = std::clamp<int64_t>((want + 15) / 16 * 16, 16, max_block);
  }
  const int64_t blocks = (vp.outputs + block - 1) / block;
  for_blocks(threads, blocks,
             [&](int64_t b) { run_block(kern, vp, b * block, std::min(block, vp.outputs - b * block)); });
}

// A non-empty operand whose rows are `cols` wide: it must exist and its leading dimension cover a row.
bool operand_ok(const void* ptr, int64_t cols, int64_t ld) { return ptr != nullptr && ld >= cols; }

}  // namespace

bool sgemv_if_vector(const GemmShape& s, float alpha, const float* a, const float* b, float beta, float* c,
                     const GemmEpilogue& epilogue) {
  if (s.m <= 0 || s.n <= 0 || s.k <= 0 || (s.m != 1 && s.n != 1)) return false;
  if (!operand_ok(a, s.trans_a ? s.m : s.k, s.lda) || !operand_ok(b, s.trans_b ? s.k : s.n, s.ldb) ||
      !operand_ok(c, s.n, s.ldc))
    return false;

  VectorProblem vp;
  vp.k = s.k;
  vp.alpha = alpha;
  vp.beta = beta;
  vp.relu = epilogue.activation == GemmActivation::Relu;
  vp.row_bias = epilogue.row_bias;
  vp.col_bias = epilogue.col_bias;
  vp.residual = epilogue.residual;
  // The vector operand: element p and its stride in memory.
  const float* vec;
  int64_t vec_stride;
  if (s.n == 1 && !(s.m == 1 && s.trans_a)) {
    // Outputs are the M rows of op(A), the vector is op(B)'s one column. (For a 1x1 result with trans_a, the
    // m == 1 branch below reads A contiguously instead.)
    vp.dot = !s.trans_a;
    vp.mat = a;
    vp.ld = s.lda;
    vp.outputs = s.m;
    vec = b;
    vec_stride = s.trans_b ? 1 : s.ldb;
    vp.out = c;
    vp.out_stride = s.ldc;
    vp.row_bias_step = 1;
    vp.residual_step = epilogue.ldr;
  } else {
    // m == 1: outputs are the N columns of op(B), the vector is op(A)'s one row.
    vp.dot = s.trans_b;
    vp.mat = b;
    vp.ld = s.ldb;
    vp.outputs = s.n;
    vec = a;
    vec_stride = s.trans_a ? s.lda : 1;
    vp.out = c;
    vp.out_stride = 1;
    vp.col_bias_step = 1;
    vp.residual_step = 1;
  }
  vp.x = contiguous_vector(vec, vec_stride, s.k);
  run(kernels_for(active_isa()), vp);
  return true;
}

void sgemv_packed_panels(const PackedPanelsView& a, const float* b, int64_t b_stride, float alpha, float beta,
                         float* c, int64_t ldc, const GemmEpilogue& epilogue) {
  if (a.m <= 0 || a.k <= 0) return;
  VectorProblem vp;  // for finish_block: the outputs are the m rows, down C's column
  vp.outputs = a.m;
  vp.k = a.k;
  vp.out = c;
  vp.out_stride = ldc;
  vp.alpha = alpha;
  vp.beta = beta;
  vp.row_bias = epilogue.row_bias;
  vp.row_bias_step = 1;
  vp.col_bias = epilogue.col_bias;  // one column: the same bias for every row
  vp.residual = epilogue.residual;
  vp.residual_step = epilogue.ldr;
  vp.relu = epilogue.activation == GemmActivation::Relu;
  const float* x = contiguous_vector(b, b_stride, a.k);
  const GemvKernels& kern = kernels_for(active_isa());
  const int64_t m_padded = (a.m + a.mr - 1) / a.mr * a.mr;
  // Blocks of whole panels, at most kMaxDotBlock rows (the sum buffer) and about four per thread.
  const int threads = threads_for(a.m * a.k);
  const int64_t max_panels = std::max<int64_t>(1, kMaxDotBlock / a.mr), panels = m_padded / a.mr;
  const int64_t per_block = std::clamp<int64_t>((panels + 4 * threads - 1) / (4 * threads), 1, max_panels);
  const int64_t blocks = (panels + per_block - 1) / per_block;
  for_blocks(threads, blocks, [&](int64_t blk) {
    float sums[kMaxDotBlock + 64];
    const int64_t r0 = blk * per_block, r1 = std::min(panels, r0 + per_block);
    std::fill(sums, sums + (r1 - r0) * a.mr, 0.0f);
    for (int64_t pc = 0; pc < a.k; pc += a.kc) {
      const int64_t kc = std::min(a.kc, a.k - pc);
      for (int64_t r = r0; r < r1; ++r)
        kern.panel(a.panels + pc * m_padded + r * a.mr * kc, a.mr, x + pc, kc, sums + (r - r0) * a.mr);
    }
    const int64_t first = r0 * a.mr;
    finish_block(vp, first, std::min(a.m, r1 * a.mr) - first, sums);
  });
}

}  // namespace omniloc::kernels
