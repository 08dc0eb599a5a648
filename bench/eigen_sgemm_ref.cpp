// Eigen's SGEMM compiled with the project's flags (x86-64 baseline: SSE2); see eigen_sgemm_ref_impl.h.
#define OMNILOC_EIGEN_NAMESPACE omniloc_eigen_baseline
#define OMNILOC_EIGEN_SGEMM eigen_sgemm_baseline
#include "bench/eigen_sgemm_ref_impl.h"
