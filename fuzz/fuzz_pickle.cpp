// libFuzzer target: the pickle VM on arbitrary bytes must either build a value tree or throw CheckpointError,
// and extracting a state_dict from whatever it built (with storages of fuzzed size) must do the same.
#include <cstddef>
#include <cstdint>

#include "weights_converter/checkpoint.h"
#include "weights_converter/errors.h"

namespace {
// Every storage resolves to the same 4 KiB zero buffer, so tensor bounds checks are exercised.
class FixedStorages : public omniloc::convert::StorageResolver {
 public:
  omniloc::convert::StorageBytes bytes_of(const omniloc::convert::PyValue&) override { return {buf_, sizeof buf_}; }

 private:
  uint8_t buf_[4096] = {};
};
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace omniloc::convert;
  try {
    PickleOptions opt;
    opt.limits.max_values = 1 << 20;
    PickleResult r = run_pickle(data, size, opt);
    FixedStorages storages;
    Checkpoint ck;
    extract_state_dict(*r.root, storages, "fuzz", ck);
  } catch (const CheckpointError&) {
  } catch (const omniloc::SafetensorsError&) {  // a tensor byte size that overflows
  }
  return 0;
}
