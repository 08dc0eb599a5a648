#include "models/state_dict.h"

#include <algorithm>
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
  net.check_trainable("state_dict_to_safetensors");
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

namespace {

struct GivenTensor {
  DType dtype;
  const Shape* shape;
};

// Every key of the net present with the right shape and dtype, none unexpected: else one error listing all.
void check_state_keys(const std::vector<StateEntry>& expected,
                      const std::map<std::string, GivenTensor>& given, const StateDictLoadOptions& options) {
  std::vector<std::string> missing, unexpected, mismatched;
  std::set<std::string> known;
  for (const auto& e : expected) {
    known.insert(e.name);
    auto it = given.find(e.name);
    if (it == given.end()) {
      if (!(e.dtype == DType::I64 && options.allow_missing_num_batches_tracked)) missing.push_back(e.name);
      continue;
    }
    const GivenTensor& g = it->second;
    const bool dtype_ok = e.dtype == DType::I64 ? (is_integer(g.dtype) || is_float(g.dtype)) : is_float(g.dtype);
    if (*g.shape != e.shape || !dtype_ok)
      mismatched.push_back(e.name + " (expected " + shape_to_string(e.shape) + " " + torch_dtype_name(e.dtype) +
                           ", got " + shape_to_string(*g.shape) + " " + dtype_name(g.dtype) + ")");
  }
  for (const auto& [name, g] : given)
    if (!known.count(name)) unexpected.push_back(name + " " + shape_to_string(*g.shape));
  if (missing.empty() && unexpected.empty() && mismatched.empty()) return;
  std::ostringstream os;
  os << options.source << ": the tensors do not match the model (" << expected.size() << " expected, "
     << given.size() << " in the file):";
  append_key_list(os, "missing keys", missing);
  append_key_list(os, "unexpected keys", unexpected);
  append_key_list(os, "shape or dtype mismatches", mismatched);
  throw std::invalid_argument(os.str());
}

// An integer tensor of shape [] (a counter) as a float; `bytes` hold dtype_size(dtype) bytes.
float counter_value(DType dtype, const uint8_t* bytes, size_t size, const std::string& name,
                    const std::string& source) {
  if (dtype == DType::I64) {
    if (size != 8)
      throw std::invalid_argument(source + ": " + name + " (an int64 scalar holds " + std::to_string(size) +
                                  " bytes)");
    int64_t v = 0;
    for (int i = 7; i >= 0; --i) v = static_cast<int64_t>((static_cast<uint64_t>(v) << 8) | bytes[i]);
    return static_cast<float>(v);
  }
  RawTensor raw;
  raw.dtype = dtype;
  raw.bytes.assign(bytes, bytes + size);
  return raw.to_float_tensor().item();
}

}  // namespace

void load_state_dict_from_safetensors(Module& net, const SafetensorsFile& file, const StateDictLoadOptions& options) {
  const auto expected = expected_state_dict(net);
  std::map<std::string, GivenTensor> given;
  std::map<std::string, const RawTensor*> raw_by_name;
  for (const auto& [name, raw] : file.tensors)
    if (!ignored(name, options.ignore_prefixes)) {
      given.emplace(name, GivenTensor{raw.dtype, &raw.shape});
      raw_by_name[name] = &raw;
    }
  check_state_keys(expected, given, options);
  std::map<std::string, Tensor> state;
  for (const auto& e : expected) {
    auto it = raw_by_name.find(e.name);
    if (it == raw_by_name.end()) continue;  // an allowed missing counter
    const RawTensor& raw = *it->second;
    if (e.dtype == DType::I64)
      state[e.name] = Tensor::full({}, counter_value(raw.dtype, raw.bytes.data(), raw.bytes.size(), e.name,
                                                     options.source));
    else
      state[e.name] = raw.to_float_tensor();
  }
  // Counters absent from the file keep their value: load the rest non-strictly, then the caches are fresh.
  for (auto& [name, t] : net.named_tensors())
    if (!state.count(name)) state[name] = t->clone();
  net.load_state_dict(state, true);
}

void load_state_dict_from_reader(Module& net, const SafetensorsReader& reader, const StateDictLoadOptions& options) {
  net.check_trainable("load_state_dict_from_reader");
  const auto expected = expected_state_dict(net);
  std::map<std::string, GivenTensor> given;
  for (const auto& e : reader.entries())
    if (!ignored(e.name, options.ignore_prefixes)) given.emplace(e.name, GivenTensor{e.dtype, &e.shape});
  check_state_keys(expected, given, options);
  std::map<std::string, Tensor*> mine;
  for (auto& [name, t] : net.named_tensors()) mine[name] = t;
  const auto ints = integer_tensor_names(net);
  // In file order, straight from the mapping into the parameters; each tensor's pages are dropped once
  // copied, so the file's bytes are never all resident next to the network's.
  for (const auto& e : reader.entries()) {
    auto it = mine.find(e.name);
    if (it == mine.end() || !given.count(e.name)) continue;  // ignored
    Tensor& t = *it->second;
    if (ints.count(e.name)) {
      t.data()[0] = counter_value(e.dtype, reader.bytes(e), e.size, e.name, options.source);
    } else if (e.dtype == DType::F32 && t.is_contiguous()) {
      // In 8 MiB steps, each step's pages dropped right after: a 150 MB classifier matrix is never resident
      // twice (the parameter and the file's pages) either.
      constexpr uint64_t kStep = uint64_t(8) << 20;
      auto* dst = reinterpret_cast<uint8_t*>(t.data());
      for (uint64_t b = 0; b < e.size; b += kStep) {
        const uint64_t n = std::min(kStep, e.size - b);
        std::memcpy(dst + b, reader.bytes(e) + b, n);
        reader.drop_pages(e, b, b + n);
      }
    } else {
      t.copy_(reader.read(e).to_float_tensor());
    }
    reader.drop_pages(e);
  }
  net.weights_changed();
}

}  // namespace omniloc
