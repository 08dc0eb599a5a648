#include "models/state_dict.h"

#include <cstring>
#include <set>
#include <sstream>
#include <stdexcept>

#include "layers/batch_norm.h"

namespace omniloc {

namespace {

// The names of the int64 tensors: every BatchNorm2d's num_batches_tracked.
std::set<std::string> integer_tensor_names(Module& net) {
  std::set<std::string> out;
  for (auto& [prefix, m] : net.named_modules())
    if (dynamic_cast<BatchNorm2d*>(m)) out.insert(prefix.empty() ? "num_batches_tracked" : prefix + ".num_batches_tracked");
  return out;
}

const char* torch_dtype_name(DType d) { return d == DType::I64 ? "int64" : "float32"; }

bool is_integer(DType d) {
  return d == DType::I64 || d == DType::I32 || d == DType::I16 || d == DType::I8 || d == DType::U8;
}
bool is_float(DType d) { return d == DType::F32 || d == DType::F16 || d == DType::BF16 || d == DType::F64; }

bool ignored(const std::string& name, const std::vector<std::string>& prefixes) {
  for (const auto& p : prefixes)
    if (name == p || (name.size() > p.size() && name.compare(0, p.size(), p) == 0 && name[p.size()] == '.'))
      return true;
  return false;
}

}  // namespace

RawTensor int64_scalar(int64_t value) {
  RawTensor r;
  r.dtype = DType::I64;
  r.shape = {};
  r.bytes.resize(8);
  for (int i = 0; i < 8; ++i) r.bytes[i] = static_cast<uint8_t>(static_cast<uint64_t>(value) >> (8 * i));
  return r;
}

std::vector<StateEntry> expected_state_dict(Module& net) {
  const auto ints = integer_tensor_names(net);
  std::vector<StateEntry> out;
  for (auto& [name, t] : net.named_tensors())
    out.push_back({name, t->shape(), ints.count(name) ? DType::I64 : DType::F32});
  return out;
}

std::string format_state_entries(const std::vector<StateEntry>& entries) {
  std::ostringstream os;
  for (const auto& e : entries) {
    os << e.name << " [";
    for (size_t i = 0; i < e.shape.size(); ++i) os << (i ? ", " : "") << e.shape[i];
    os << "] " << torch_dtype_name(e.dtype) << "\n";
  }
  return os.str();
}

SafetensorsFile state_dict_to_safetensors(Module& net, const std::map<std::string, std::string>& metadata) {
  const auto ints = integer_tensor_names(net);
  SafetensorsFile f;
  f.metadata = metadata;
  for (auto& [name, t] : net.named_tensors()) {
    if (ints.count(name))
      f.tensors.emplace_back(name, int64_scalar(static_cast<int64_t>(t->item())));
    else
      f.tensors.emplace_back(name, RawTensor::from_tensor(*t));
  }
  return f;
}

void load_state_dict_from_safetensors(Module& net, const SafetensorsFile& file, const StateDictLoadOptions& options) {
  const auto expected = expected_state_dict(net);
  std::map<std::string, const RawTensor*> given;
  for (const auto& [name, raw] : file.tensors)
    if (!ignored(name, options.ignore_prefixes)) given[name] = &raw;
  std::vector<std::string> missing, unexpected, mismatched;
  std::set<std::string> known;
  std::map<std::string, Tensor> state;
  std::vector<std::string> skipped_counters;
  for (const auto& e : expected) {
    known.insert(e.name);
    auto it = given.find(e.name);
    if (it == given.end()) {
      if (e.dtype == DType::I64 && options.allow_missing_num_batches_tracked)
        skipped_counters.push_back(e.name);
      else
        missing.push_back(e.name);
      continue;
    }
    const RawTensor& raw = *it->second;
    const bool dtype_ok = e.dtype == DType::I64 ? (is_integer(raw.dtype) || is_float(raw.dtype)) : is_float(raw.dtype);
    if (raw.shape != e.shape || !dtype_ok) {
      mismatched.push_back(e.name + " (expected " + shape_to_string(e.shape) + " " + torch_dtype_name(e.dtype) +
                           ", got " + shape_to_string(raw.shape) + " " + dtype_name(raw.dtype) + ")");
      continue;
    }
    if (e.dtype == DType::I64 && raw.dtype == DType::I64) {
      int64_t v = 0;
      if (raw.bytes.size() != 8) {
        mismatched.push_back(e.name + " (an int64 scalar holds " + std::to_string(raw.bytes.size()) + " bytes)");
        continue;
      }
      for (int i = 7; i >= 0; --i) v = static_cast<int64_t>((static_cast<uint64_t>(v) << 8) | raw.bytes[i]);
      state[e.name] = Tensor::full({}, static_cast<float>(v));
    } else {
      state[e.name] = raw.to_float_tensor();
    }
  }
  for (const auto& [name, raw] : given)
    if (!known.count(name)) unexpected.push_back(name + " " + shape_to_string(raw->shape));
  if (!missing.empty() || !unexpected.empty() || !mismatched.empty()) {
    std::ostringstream os;
    os << options.source << ": the tensors do not match the model (" << expected.size() << " expected, "
       << given.size() << " in the file):";
    auto list = [&](const char* what, const std::vector<std::string>& v) {
      if (v.empty()) return;
      os << "\n  " << v.size() << " " << what << ":";
      for (size_t i = 0; i < v.size() && i < 20; ++i) os << "\n    " << v[i];
      if (v.size() > 20) os << "\n    ... and " << (v.size() - 20) << " more";
    };
    list("missing keys", missing);
    list("unexpected keys", unexpected);
    list("shape or dtype mismatches", mismatched);
    throw std::invalid_argument(os.str());
  }
  // Counters absent from the file keep their value: load the rest non-strictly, then the caches are fresh.
  for (auto& [name, t] : net.named_tensors())
    if (!state.count(name)) state[name] = t->clone();
  net.load_state_dict(state, true);
}

}  // namespace omniloc
