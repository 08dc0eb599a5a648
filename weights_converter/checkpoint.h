// Reading a PyTorch checkpoint into named tensors without PyTorch: the zip format (torch >= 1.6), the legacy
// format (_use_new_zipfile_serialization=False), whole pickled models (torch.save(model)), and .safetensors.
// The format is sniffed from the first bytes, never from the file name.
//
//   Checkpoint c = read_checkpoint("resnet152-f82ba261.pth");
//   for (auto& [name, t] : c.tensors) ...   // state_dict names and raw tensors (any dtype), state_dict order
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "engine/safetensors.h"
#include "weights_converter/pickle_vm.h"

namespace omniloc::convert {

enum class CheckpointFormat { Zip, Legacy, Safetensors };
const char* checkpoint_format_name(CheckpointFormat f);

struct Checkpoint {
  CheckpointFormat format = CheckpointFormat::Zip;
  bool whole_model = false;    // torch.save(model): names come from walking the module tree
  std::string model_class;     // e.g. "torchvision.models.mobilenetv3.MobileNetV3" for a whole model
  std::vector<std::pair<std::string, RawTensor>> tensors;
  std::map<std::string, std::string> metadata;  // safetensors __metadata__ (empty for .pth)
};

// Throws CheckpointError (or SafetensorsError for a .safetensors input) naming the file.
Checkpoint read_checkpoint(const std::string& path);
// The same from bytes already in memory (what the fuzz targets call).
Checkpoint parse_checkpoint(const uint8_t* data, size_t size, const std::string& name_for_errors);

// Turns the root of an unpickled object into state_dict entries: a dict of tensors, a dict holding one under
// "state_dict" / "model_state_dict" / "model", or a whole module (walks _parameters, _buffers, _modules).
// `load_storage(storage_node)` returns the bytes of a storage and is called once per distinct key.
struct StorageBytes {
  const uint8_t* data = nullptr;
  uint64_t size = 0;
};
class StorageResolver {
 public:
  virtual ~StorageResolver() = default;
  virtual StorageBytes bytes_of(const PyValue& storage) = 0;
};
void extract_state_dict(const PyValue& root, StorageResolver& storages, const std::string& source, Checkpoint& out);

// A tensor node's values, materialised contiguous. Checks the storage holds every element its offset, shape
// and strides address (overflow-checked).
RawTensor materialize_tensor(const PyValue& tensor, const StorageBytes& storage, const std::string& what);

}  // namespace omniloc::convert
