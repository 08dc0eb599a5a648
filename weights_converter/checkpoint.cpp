// Checkpoint layouts (see /work/shared/architectures.md section 4 and docs/converter.md):
//   zip     <prefix>/data.pkl, <prefix>/data/<key> (raw storage bytes), <prefix>/version
//   legacy  pickles: magic, protocol 1001, sys_info, the object, the sorted storage keys; then per key
//           int64 numel and numel x element-size bytes
// In both, each tensor is _rebuild_tensor_v2(persistent storage id, offset, size, stride, ...).
#include "weights_converter/checkpoint.h"

#include <cstring>
#include <limits>
#include <set>

#include "weights_converter/errors.h"
#include "weights_converter/mapped_file.h"
#include "weights_converter/zip_reader.h"

namespace omniloc::convert {

namespace {

constexpr uint8_t kLegacyMagic[] = {0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc, 0x9c, 0x46,
                                    0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19, 0x2e};  // pickle of 0x1950a86a20f9469cfc6c
constexpr int kMaxModuleDepth = 256;
// A forged module graph can share children (a DAG, or a cycle), which a tree walk would visit exponentially
// often: the walk gives up after this many module visits (EfficientNetV2-L has under 1,000 modules).
constexpr int64_t kMaxModuleVisits = 1 << 20;

[[noreturn]] void fail(const std::string& source, const std::string& what) {
  throw CheckpointError(source + ": " + what);
}

DType storage_dtype(const PyValue& storage) {
  int d = 0;
  if (!storage.cls || !storage_type_dtype(storage.cls->s, &d)) throw CheckpointError("unknown storage type");
  return static_cast<DType>(d);
}

uint64_t storage_bytes_needed(const PyValue& storage, const std::string& source) {
  uint64_t bytes = 0;
  if (__builtin_mul_overflow(static_cast<uint64_t>(storage.i), dtype_size(storage_dtype(storage)), &bytes))
    fail(source, "storage '" + storage.s + "' numel " + std::to_string(storage.i) + " overflows");
  return bytes;
}

// ---- the state_dict from an unpickled root --------------------------------------------------------------

class Extractor {
 public:
  Extractor(StorageResolver& storages, const std::string& source, Checkpoint& out)
      : storages_(storages), source_(source), out_(out) {}

  void add(const std::string& name, const PyValue& t) {
    if (!names_.insert(name).second) fail(source_, "duplicate tensor name '" + name + "'");
    if (!t.ref) fail(source_, "tensor '" + name + "' has no storage");
    const StorageBytes b = storages_.bytes_of(*t.ref);
    out_.tensors.emplace_back(name, materialize_tensor(t, b, source_ + ": tensor '" + name + "'"));
  }

  static bool is_tensor_dict(const PyValue& d) {
    if (d.kind != PyKind::Dict || d.dict.empty()) return false;
    for (const auto& [k, v] : d.dict)
      if (k->kind != PyKind::Str || v->kind != PyKind::Tensor) return false;
    return true;
  }

  void from_dict(const PyValue& d) {
    for (const auto& [k, v] : d.dict) add(k->s, *v);
  }

  // Module tree: own parameters, own persistent buffers, then children, as Module.state_dict() orders them.
  void from_module(const PyValue& m, const std::string& prefix, int depth) {
    if (depth > kMaxModuleDepth) fail(source_, "module tree deeper than " + std::to_string(kMaxModuleDepth));
    if (++visits_ > kMaxModuleVisits)
      fail(source_, "module tree has more than " + std::to_string(kMaxModuleVisits) + " module visits");
    const std::string where = prefix.empty() ? "the root module" : "module '" + prefix + "'";
    if (!m.state || m.state->kind != PyKind::Dict) fail(source_, where + " has no __dict__ state");
    const PyValue* params = m.state->get("_parameters");
    const PyValue* buffers = m.state->get("_buffers");
    const PyValue* modules = m.state->get("_modules");
    const PyValue* non_persistent = m.state->get("_non_persistent_buffers_set");
    if (!params || !buffers || !modules || params->kind != PyKind::Dict || buffers->kind != PyKind::Dict ||
        modules->kind != PyKind::Dict)
      fail(source_, where + " (" + (m.cls ? m.cls->s : "?") + ") lacks _parameters/_buffers/_modules dicts");
    std::set<std::string> skip;
    if (non_persistent && non_persistent->kind == PyKind::Set)
      for (const PyValue* s : non_persistent->items)
        if (s->kind == PyKind::Str) skip.insert(s->s);
    const std::string dot = prefix.empty() ? "" : prefix + ".";
    auto members = [&](const PyValue& dict, const char* what, bool buffers_dict) {
      for (const auto& [k, v] : dict.dict) {
        if (k->kind != PyKind::Str) fail(source_, where + ": " + what + " name is not a string");
        if (v->kind == PyKind::None) continue;  // e.g. a Conv2d without bias
        if (buffers_dict && skip.count(k->s)) continue;
        if (v->kind != PyKind::Tensor)
          fail(source_, where + ": " + what + " '" + k->s + "' is a " + py_kind_name(v->kind) + ", not a tensor");
        add(dot + k->s, *v);
      }
    };
    members(*params, "parameter", false);
    members(*buffers, "buffer", true);
    for (const auto& [k, v] : modules->dict) {
      if (k->kind != PyKind::Str) fail(source_, where + ": child module name is not a string");
      if (v->kind == PyKind::None) continue;
      if (v->kind != PyKind::Object) fail(source_, where + ": child '" + k->s + "' is not a module");
      from_module(*v, dot + k->s, depth + 1);
    }
  }

 private:
  StorageResolver& storages_;
  const std::string& source_;
  Checkpoint& out_;
  std::set<std::string> names_;
  int64_t visits_ = 0;
};

// ---- zip ------------------------------------------------------------------------------------------------

class ZipStorages : public StorageResolver {
 public:
  ZipStorages(const ZipArchive& zip, std::string prefix, std::string source)
      : zip_(zip), prefix_(std::move(prefix)), source_(std::move(source)) {}
  StorageBytes bytes_of(const PyValue& storage) override {
    if (auto it = cache_.find(storage.s); it != cache_.end()) return check(storage, it->second);
    const std::string entry_name = prefix_ + "data/" + storage.s;
    const ZipEntry* e = zip_.find(entry_name);
    if (!e) fail(source_, "storage '" + storage.s + "' has no zip entry '" + entry_name + "'");
    const auto bytes = zip_.read(*e);
    StorageBytes b{bytes.data(), bytes.size()};
    cache_[storage.s] = b;
    return check(storage, b);
  }

 private:
  StorageBytes check(const PyValue& storage, StorageBytes b) {
    const uint64_t need = storage_bytes_needed(storage, source_);
    if (b.size < need)
      fail(source_, "storage '" + storage.s + "' holds " + std::to_string(b.size) + " bytes but declares " +
                        std::to_string(storage.i) + " elements (" + std::to_string(need) + " bytes)");
    return {b.data, need};
  }
  const ZipArchive& zip_;
  std::string prefix_, source_;
  std::map<std::string, StorageBytes> cache_;
};

Checkpoint parse_zip(const uint8_t* data, size_t size, const std::string& source) {
  ZipArchive zip(data, size, source);
  // The record prefix is arbitrary ("archive/", "<stem>/"): find the one data.pkl at depth <= 1.
  const ZipEntry* pkl = nullptr;
  std::string prefix;
  for (const auto& e : zip.entries()) {
    const std::string& n = e.name;
    if (n.size() < 8 || n.compare(n.size() - 8, 8, "data.pkl") != 0) continue;
    const std::string p = n.substr(0, n.size() - 8);
    if (!(p.empty() || (p.back() == '/' && p.find('/') == p.size() - 1))) continue;
    if (pkl) fail(source, "more than one data.pkl record ('" + pkl->name + "', '" + n + "')");
    pkl = &e;
    prefix = p;
  }
  if (!pkl) fail(source, "zip archive has no data.pkl record: not a torch.save checkpoint");
  const auto bytes = zip.read(*pkl);
  PickleResult r = run_pickle(bytes.data(), bytes.size(), {.source = source + ":" + pkl->name});
  if (r.consumed != bytes.size()) fail(source, pkl->name + " has bytes after its STOP opcode");
  Checkpoint out;
  out.format = CheckpointFormat::Zip;
  ZipStorages storages(zip, prefix, source);
  extract_state_dict(*r.root, storages, source, out);
  return out;
}

// ---- legacy ---------------------------------------------------------------------------------------------

class LegacyStorages : public StorageResolver {
 public:
  explicit LegacyStorages(std::string source) : source_(std::move(source)) {}
  std::map<std::string, const PyValue*> declared;  // key -> the first storage node naming it
  std::map<std::string, StorageBytes> data;
  StorageBytes bytes_of(const PyValue& storage) override {
    auto it = data.find(storage.s);
    if (it == data.end()) fail(source_, "storage '" + storage.s + "' is not in the file's storage list");
    const uint64_t need = storage_bytes_needed(storage, source_);
    if (it->second.size < need)
      fail(source_, "storage '" + storage.s + "' holds " + std::to_string(it->second.size) +
                        " bytes but declares " + std::to_string(storage.i) + " elements");
    return it->second;
  }

 private:
  std::string source_;
};

void collect_storages(const PyValue& v, std::map<std::string, const PyValue*>& out, std::set<const PyValue*>& seen,
                      int depth, const std::string& source) {
  if (depth > 10000) fail(source, "object nesting too deep");
  if (!seen.insert(&v).second) return;
  if (v.kind == PyKind::Storage) out.emplace(v.s, &v);
  for (const PyValue* i : v.items) collect_storages(*i, out, seen, depth + 1, source);
  for (const auto& [k, x] : v.dict) {
    collect_storages(*k, out, seen, depth + 1, source);
    collect_storages(*x, out, seen, depth + 1, source);
  }
  for (const PyValue* p : {v.ref, v.state, v.cls})
    if (p) collect_storages(*p, out, seen, depth + 1, source);
}

Checkpoint parse_legacy(const uint8_t* data, size_t size, const std::string& source) {
  size_t pos = sizeof kLegacyMagic;
  auto next = [&](const char* what) {
    PickleResult r = run_pickle(data + pos, size - pos, {.source = source + " (" + what + ")"});
    pos += r.consumed;
    return r;
  };
  const PickleResult protocol = next("protocol version");
  if (protocol.root->kind != PyKind::Int || protocol.root->i != 1001)
    fail(source, "legacy protocol version is not 1001");
  const PickleResult sys_info = next("sys_info");
  const PyValue* le = sys_info.root->get("little_endian");
  if (!le || le->kind != PyKind::Bool || !le->b) fail(source, "sys_info does not say little_endian=True");
  const PickleResult object = next("object");
  const PickleResult keys = next("storage keys");
  if (keys.root->kind != PyKind::List) fail(source, "the storage key list is not a list");

  LegacyStorages storages(source);
  std::set<const PyValue*> seen;
  collect_storages(*object.root, storages.declared, seen, 0, source);
  for (const PyValue* k : keys.root->items) {
    if (k->kind != PyKind::Str) fail(source, "a storage key is not a string");
    auto it = storages.declared.find(k->s);
    if (it == storages.declared.end()) fail(source, "storage '" + k->s + "' is listed but no tensor uses it");
    if (storages.data.count(k->s)) fail(source, "storage '" + k->s + "' is listed twice");
    if (size - pos < 8) fail(source, "truncated before the size of storage '" + k->s + "'");
    uint64_t numel = 0;
    for (int b = 7; b >= 0; --b) numel = (numel << 8) | data[pos + b];
    pos += 8;
    uint64_t bytes = 0;
    if (__builtin_mul_overflow(numel, dtype_size(storage_dtype(*it->second)), &bytes) || bytes > size - pos)
      fail(source, "storage '" + k->s + "' of " + std::to_string(numel) + " elements runs past the end of the file");
    storages.data[k->s] = {data + pos, bytes};
    pos += bytes;
  }
  if (pos != size) fail(source, std::to_string(size - pos) + " unexpected bytes after the last storage");
  Checkpoint out;
  out.format = CheckpointFormat::Legacy;
  extract_state_dict(*object.root, storages, source, out);
  return out;
}

}  // namespace

const char* checkpoint_format_name(CheckpointFormat f) {
  switch (f) {
    case CheckpointFormat::Zip: return "pytorch-zip";
    case CheckpointFormat::Legacy: return "pytorch-legacy";
    case CheckpointFormat::Safetensors: return "safetensors";
  }
  return "?";
}

RawTensor materialize_tensor(const PyValue& t, const StorageBytes& storage, const std::string& what) {
  RawTensor out;
  out.dtype = storage_dtype(*t.ref);
  out.shape = t.shape;
  const uint64_t elem = dtype_size(out.dtype);
  const uint64_t storage_numel = storage.size / elem;
  const uint64_t bytes = checked_byte_size(t.shape, out.dtype, what);
  const uint64_t numel = bytes / elem;
  // The largest storage index the view touches: offset + sum (size_d - 1) * stride_d.
  bool contiguous = true;
  uint64_t max_index = static_cast<uint64_t>(t.i), expected_stride = 1;
  for (size_t d = t.shape.size(); d-- > 0;) {
    if (t.stride[d] < 0) throw CheckpointError(what + ": negative stride");
    if (t.shape[d] == 0) continue;
    if (t.shape[d] != 1 && static_cast<uint64_t>(t.stride[d]) != expected_stride) contiguous = false;
    uint64_t reach = 0;
    if (__builtin_mul_overflow(static_cast<uint64_t>(t.shape[d] - 1), static_cast<uint64_t>(t.stride[d]), &reach) ||
        __builtin_add_overflow(max_index, reach, &max_index))
      throw CheckpointError(what + ": offset + strides overflow");
    expected_stride *= static_cast<uint64_t>(t.shape[d]);
  }
  if (numel > 0 && max_index >= storage_numel)
    throw CheckpointError(what + " " + shape_to_string(t.shape) + " (offset " + std::to_string(t.i) +
                          ") reaches element " + std::to_string(max_index) + " of a storage holding only " +
                          std::to_string(storage_numel) + ": storage shorter than its tensor");
  out.bytes.resize(bytes);
  if (numel == 0) return out;
  if (contiguous) {
    std::memcpy(out.bytes.data(), storage.data + static_cast<uint64_t>(t.i) * elem, bytes);
    return out;
  }
  // A strided view: gather element by element in row-major order.
  const size_t rank = t.shape.size();
  std::vector<int64_t> idx(rank, 0);
  for (uint64_t n = 0; n < numel; ++n) {
    uint64_t src = static_cast<uint64_t>(t.i);
    for (size_t d = 0; d < rank; ++d) src += static_cast<uint64_t>(idx[d]) * static_cast<uint64_t>(t.stride[d]);
    std::memcpy(out.bytes.data() + n * elem, storage.data + src * elem, elem);
    for (size_t d = rank; d-- > 0;) {
      if (++idx[d] < t.shape[d]) break;
      idx[d] = 0;
    }
  }
  return out;
}

void extract_state_dict(const PyValue& root, StorageResolver& storages, const std::string& source, Checkpoint& out) {
  Extractor ex(storages, source, out);
  const PyValue* v = &root;
  for (int hops = 0; hops < 4; ++hops) {
    if (v->kind == PyKind::Object) {
      out.whole_model = true;
      out.model_class = v->cls ? v->cls->s : "";
      ex.from_module(*v, "", 0);
      return;
    }
    if (Extractor::is_tensor_dict(*v)) {
      ex.from_dict(*v);
      return;
    }
    if (v->kind != PyKind::Dict) break;
    const PyValue* inner = nullptr;
    for (const char* key : {"state_dict", "model_state_dict", "model"})
      if ((inner = v->get(key))) break;
    if (!inner) break;
    v = inner;
  }
  fail(source, "the pickled object is a " + std::string(py_kind_name(v->kind)) +
                   ", not a state_dict (a dict of tensors), a dict holding one under 'state_dict'/'model', or a "
                   "whole torch.nn.Module");
}

Checkpoint parse_checkpoint(const uint8_t* data, size_t size, const std::string& source) {
  if (looks_like_zip(data, size)) return parse_zip(data, size, source);
  if (size >= sizeof kLegacyMagic && std::memcmp(data, kLegacyMagic, sizeof kLegacyMagic) == 0)
    return parse_legacy(data, size, source);
  if (size >= 9 && data[8] == '{') {
    SafetensorsFile f = parse_safetensors(data, size, source);
    Checkpoint out;
    out.format = CheckpointFormat::Safetensors;
    out.tensors = std::move(f.tensors);
    out.metadata = std::move(f.metadata);
    return out;
  }
  fail(source, "unrecognised file: neither a torch.save zip (PK\\3\\4), a legacy torch.save (pickle magic), nor "
               "a .safetensors file");
}

Checkpoint read_checkpoint(const std::string& path) {
  MappedFile map(path);
  return parse_checkpoint(map.data(), map.size(), path);
}

}  // namespace omniloc::convert
