// Eigen's SGEMM compiled with AVX2 + FMA (OMNILOC_AVX2_FLAGS); see eigen_sgemm_ref_impl.h.
#define OMNILOC_EIGEN_NAMESPACE omniloc_eigen_avx2
#define OMNILOC_EIGEN_SGEMM eigen_sgemm_avx2
#include "bench/eigen_sgemm_ref_impl.h"
