// A pickle reader that builds inert values and never executes anything.
//
// It understands the opcodes torch.save emits (protocol 2, plus protocol 3/4's FRAME, SHORT_BINUNICODE,
// BINUNICODE8, BINBYTES*, MEMOIZE, STACK_GLOBAL, EMPTY_SET/ADDITEMS) and turns the few callables a checkpoint
// needs into data: _rebuild_tensor_v2 -> a Tensor node, _rebuild_parameter -> its tensor, OrderedDict -> Dict,
// set -> Set, torch.Size -> Tuple. Module classes (torchvision.*, torch.nn.modules.*) are inert names: NEWOBJ
// gives an Object node and BUILD stores its state. Any other GLOBAL (os.system, builtins.eval, ...) is refused
// with an error naming it. Every length, memo index and stack depth is bounds-checked.
//
//   PickleResult r = run_pickle(bytes, size, {.source = "model.pth:data.pkl"});
//   const PyValue* root = r.root;       // owned by r.arena
#pragma once

#include <cstdint>
#include <deque>
#include <string>
#include <utility>
#include <vector>

namespace omniloc::convert {

enum class PyKind { None, Bool, Int, Float, Str, Bytes, Tuple, List, Dict, Set, Global, Object, Storage, Tensor };
const char* py_kind_name(PyKind k);

struct PyValue {
  PyKind kind = PyKind::None;
  bool b = false;
  int64_t i = 0;
  double f = 0;
  std::string s;                                           // Str/Bytes; Global "module.name"; Storage key
  std::vector<const PyValue*> items;                       // Tuple/List/Set items
  std::vector<std::pair<const PyValue*, const PyValue*>> dict;  // Dict entries, insertion order
  // Object: cls is the Global, state what BUILD gave. Storage: cls is the storage-type Global,
  // i = numel, s = key, str2 = location. Tensor: ref = storage, i = storage offset, shape/stride.
  const PyValue* cls = nullptr;
  const PyValue* state = nullptr;
  const PyValue* ref = nullptr;
  std::string str2;
  std::vector<int64_t> shape, stride;

  const PyValue* get(const std::string& key) const;  // Dict lookup by Str key, or nullptr
};

struct PickleLimits {
  size_t max_stack = 1 << 20;
  size_t max_memo = 1 << 24;
  size_t max_values = 1 << 26;  // total nodes created (a forged file cannot exhaust memory)
};

struct PickleOptions {
  std::string source = "<pickle>";  // named in every error
  PickleLimits limits = {};
};

struct PickleResult {
  std::deque<PyValue> arena;  // owns every node; deque keeps addresses stable
  const PyValue* root = nullptr;
  size_t consumed = 0;        // bytes up to and including STOP (pickles can be concatenated)
};

// Runs one pickle from data[0..size); stops at STOP. Throws CheckpointError.
PickleResult run_pickle(const uint8_t* data, size_t size, const PickleOptions& options = {});

// "module.name" of the storage types torch pickles, e.g. "torch.FloatStorage"; the safetensors DType index is
// returned through `dtype_index` (see engine/safetensors.h DType); false if not a storage type.
bool storage_type_dtype(const std::string& global, int* dtype_index);

}  // namespace omniloc::convert
