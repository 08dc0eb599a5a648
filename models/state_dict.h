// The state-dict layer shared by the model file, the weights converter and training: which tensors a
// backbone has, under torchvision's names, in torchvision's order, and their conversion to and from a
// SafetensorsFile.
//
//   auto keys = expected_state_dict(*net);            // every key incl. each BN's num_batches_tracked
//   SafetensorsFile f = state_dict_to_safetensors(*net, metadata);
//   load_state_dict_from_safetensors(*net, f, {.source = "model.safetensors"});
//
// BatchNorm's num_batches_tracked is PyTorch's int64 scalar (shape []): listed with DType::I64, written as I64
// and read back from any integer or float dtype. Every other tensor is float32; reading also accepts F16, BF16
// and F64 (converted), so a half-precision checkpoint loads.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "engine/safetensors.h"
#include "layers/module.h"

namespace omniloc {

struct StateEntry {
  std::string name;
  Shape shape;
  DType dtype = DType::F32;
};

std::vector<StateEntry> expected_state_dict(Module& net);
// "name [d0, d1] float32" / "name [] int64" lines: the format of /work/shared/arch-keys/<arch>.keys.txt.
std::string format_state_entries(const std::vector<StateEntry>& entries);

// A 0-d int64 tensor (BatchNorm's num_batches_tracked), little-endian, as safetensors stores it.
RawTensor int64_scalar(int64_t value);

SafetensorsFile state_dict_to_safetensors(Module& net, const std::map<std::string, std::string>& metadata = {});

struct StateDictLoadOptions {
  std::string source = "<memory>";  // named in every error (the file path)
  // Accept files without num_batches_tracked (checkpoints from before PyTorch 0.4.1): the counters keep 0.
  bool allow_missing_num_batches_tracked = false;
  // Keys to ignore in the file (e.g. an ImageNet classifier when loading into a 9-class model): any key
  // equal to one of these or starting with it followed by '.'.
  std::vector<std::string> ignore_prefixes = {};
};

// Checks every key (missing, unexpected, wrong shape, wrong dtype; all listed in one error that names
// options.source) and then copies the values in (Module::load_state_dict, so caches are invalidated).
// Throws std::invalid_argument.
void load_state_dict_from_safetensors(Module& net, const SafetensorsFile& file,
                                      const StateDictLoadOptions& options = {});
// The same checks, then the values copied straight from a memory-mapped file, tensor by tensor, dropping
// each tensor's pages once copied: loading never holds the file's bytes next to the network's.
void load_state_dict_from_reader(Module& net, const SafetensorsReader& reader,
                                 const StateDictLoadOptions& options = {});

}  // namespace omniloc
