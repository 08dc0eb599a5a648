// The body of one Eigen SGEMM variant; included by exactly one translation unit per ISA, which defines
// OMNILOC_EIGEN_NAMESPACE (a name for Eigen's namespace in that unit) and OMNILOC_EIGEN_SGEMM (the function).
//
// Why the namespace is renamed: Eigen is header-only, so every unit that multiplies matrices instantiates the
// same inline templates (Eigen::internal::general_matrix_matrix_product<...>::run, ...) under the same mangled
// names. Compiled with different -m flags these copies differ, and the linker keeps one of them for all
// callers: the SSE2 reference could end up running AVX-512 code (a crash on an older CPU), or the AVX-512 one
// SSE2 code (the unfair figure this file exists to avoid). With `Eigen` a macro for another name, each unit's
// instantiations are its own symbols. (`#include <Eigen/...>` header names are not macro-expanded.)
#ifndef OMNILOC_EIGEN_NAMESPACE
#error "define OMNILOC_EIGEN_NAMESPACE and OMNILOC_EIGEN_SGEMM before including eigen_sgemm_ref_impl.h"
#endif

#define Eigen OMNILOC_EIGEN_NAMESPACE
#include <Eigen/Core>

#include "bench/eigen_sgemm_ref.h"

namespace omniloc::bench {

void OMNILOC_EIGEN_SGEMM(const EigenSgemmArgs& args) {
  using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::setNbThreads(args.threads);
  Eigen::Map<const RowMajor> a(args.a, args.m, args.k), b(args.b, args.k, args.n);
  Eigen::Map<RowMajor> c(args.c, args.m, args.n);
  c.noalias() = a * b;
}

}  // namespace omniloc::bench

#undef Eigen
