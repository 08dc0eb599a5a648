// Eigen's SGEMM compiled with AVX-512 (OMNILOC_AVX512_FLAGS); see eigen_sgemm_ref_impl.h.
#define OMNILOC_EIGEN_NAMESPACE omniloc_eigen_avx512
#define OMNILOC_EIGEN_SGEMM eigen_sgemm_avx512
#include "bench/eigen_sgemm_ref_impl.h"
