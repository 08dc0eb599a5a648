// Which SIMD kernels run: detected once from CPUID, overridable with OMNILOC_ISA=scalar|avx2|avx512
// (tests and benchmarks run every path the CPU has by calling set_active_isa()).
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace omniloc::kernels {

enum class Isa { Scalar = 0, Avx2 = 1, Avx512 = 2 };

const char* isa_name(Isa isa);
std::optional<Isa> parse_isa(const std::string& name);

struct CpuFeatures {
  bool avx2 = false, fma = false, f16c = false;
  bool avx512f = false, avx512bw = false, avx512vl = false, avx512dq = false, avx512_bf16 = false,
       avx512_vnni = false;
};
const CpuFeatures& cpu_features();

Isa best_supported_isa();                 // the fastest the CPU (and OS) can run
std::vector<Isa> supported_isas();        // Scalar first, then every faster one the CPU can run
Isa active_isa();                         // what the kernels use now
void set_active_isa(Isa isa);             // throws if the CPU cannot run it

// RAII switch for tests: runs a scope with another ISA, then restores the previous one.
class ScopedIsa {
 public:
  explicit ScopedIsa(Isa isa) : previous_(active_isa()) { set_active_isa(isa); }
  ~ScopedIsa() { set_active_isa(previous_); }

 private:
  Isa previous_;
};

}  // namespace omniloc::kernels
