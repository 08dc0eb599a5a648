// The pickle machine: a value stack, a mark stack and a memo, per Python's Lib/pickletools.py opcode table.
// Nothing is ever called; the allowed callables are recognised by name and replaced by the data they would
// build.
#include "weights_converter/pickle_vm.h"

#include <cstring>
#include <unordered_map>

#include "weights_converter/errors.h"

namespace omniloc::convert {

namespace {

// Storage-type globals and the DType index (engine/safetensors.h order: F32 F16 BF16 F64 I64 I32 I16 I8 U8 BOOL).
struct StorageType {
  const char* global;
  int dtype_index;
};
constexpr StorageType kStorageTypes[] = {
    {"torch.FloatStorage", 0}, {"torch.HalfStorage", 1},  {"torch.BFloat16Storage", 2}, {"torch.DoubleStorage", 3},
    {"torch.LongStorage", 4},  {"torch.IntStorage", 5},   {"torch.ShortStorage", 6},    {"torch.CharStorage", 7},
    {"torch.ByteStorage", 8},  {"torch.BoolStorage", 9},
};

// Callables whose REDUCE is replaced by data, and the inert class namespaces of whole pickled models.
constexpr const char* kReducibles[] = {
    "collections.OrderedDict", "torch._utils._rebuild_tensor_v2", "torch._utils._rebuild_parameter",
    "torch._utils._rebuild_parameter_with_state", "builtins.set", "__builtin__.set", "torch.Size",
};
constexpr const char* kModuleClassPrefixes[] = {"torchvision.models.", "torchvision.ops.", "torch.nn.modules."};

bool starts_with(const std::string& s, const char* p) { return s.rfind(p, 0) == 0; }

bool is_module_class(const std::string& g) {
  for (const char* p : kModuleClassPrefixes)
    if (starts_with(g, p)) return g.find_first_of(" \n\r\t") == std::string::npos;
  return false;
}

bool allowed_global(const std::string& g) {
  for (const char* r : kReducibles)
    if (g == r) return true;
  int d;
  return storage_type_dtype(g, &d) || is_module_class(g);
}

class Machine {
 public:
  Machine(const uint8_t* data, size_t size, const PickleOptions& opt, PickleResult& out)
      : p_(data), n_(size), opt_(opt), out_(out) {}

  void run() {
    while (true) {
      if (pos_ >= n_) fail("pickle ends without STOP (truncated?)");
      op_pos_ = pos_;
      op_ = p_[pos_++];
      if (step()) break;
    }
    if (stack_.size() != 1) fail("STOP with " + std::to_string(stack_.size()) + " values on the stack, not 1");
    if (!marks_.empty()) fail("STOP with an unclosed MARK");
    out_.root = stack_.back();
    out_.consumed = pos_;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    char op[8];
    std::snprintf(op, sizeof op, "0x%02x", op_);
    throw CheckpointError("pickle " + opt_.source + ": " + what + " (opcode " + op + " at byte " +
                          std::to_string(op_pos_) + ")");
  }

  const uint8_t* take(uint64_t len) {
    if (len > n_ - pos_) fail("argument of " + std::to_string(len) + " bytes runs past the end of the pickle");
    const uint8_t* q = p_ + pos_;
    pos_ += len;
    return q;
  }
  uint64_t take_le(int bytes) {
    const uint8_t* q = take(bytes);
    uint64_t v = 0;
    for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | q[i];
    return v;
  }
  std::string take_line() {
    const void* nl = std::memchr(p_ + pos_, '\n', n_ - pos_);
    if (!nl) fail("text argument without a newline");
    const size_t len = static_cast<const uint8_t*>(nl) - (p_ + pos_);
    std::string s(reinterpret_cast<const char*>(take(len)), len);
    ++pos_;
    return s;
  }

  PyValue* make(PyKind k) {
    if (out_.arena.size() >= opt_.limits.max_values) fail("more than " + std::to_string(opt_.limits.max_values) + " values");
    out_.arena.emplace_back();
    out_.arena.back().kind = k;
    return &out_.arena.back();
  }
  void push(PyValue* v) {
    if (stack_.size() >= opt_.limits.max_stack) fail("stack deeper than " + std::to_string(opt_.limits.max_stack));
    stack_.push_back(v);
  }
  PyValue* pop() {
    if (stack_.size() <= floor()) fail("stack underflow");
    PyValue* v = stack_.back();
    stack_.pop_back();
    return v;
  }
  PyValue* top() {
    if (stack_.size() <= floor()) fail("stack underflow");
    return stack_.back();
  }
  size_t floor() const { return marks_.empty() ? 0 : marks_.back(); }
  // Items pushed since the last MARK, which is removed.
  std::vector<PyValue*> pop_mark() {
    if (marks_.empty()) fail("no MARK on the stack");
    const size_t m = marks_.back();
    marks_.pop_back();
    std::vector<PyValue*> items(stack_.begin() + static_cast<std::ptrdiff_t>(m), stack_.end());
    stack_.resize(m);
    return items;
  }
  PyValue* tuple_of(std::vector<PyValue*> items) {
    PyValue* t = make(PyKind::Tuple);
    t->items.assign(items.begin(), items.end());
    return t;
  }
  void memo_put(uint64_t index) {
    if (memo_.size() >= opt_.limits.max_memo && !memo_.count(index)) fail("memo larger than the limit");
    memo_[index] = top();
  }
  void memo_get(uint64_t index) {
    auto it = memo_.find(index);
    if (it == memo_.end()) fail("memo index " + std::to_string(index) + " was never stored");
    push(it->second);
  }
  PyValue* global(const std::string& module, const std::string& name) {
    const std::string g = module + "." + name;
    if (!allowed_global(g))
      fail("refusing GLOBAL '" + g + "': not on the allow-list of torch checkpoint types (a checkpoint that "
           "names it may run arbitrary code when loaded with torch.load)");
    PyValue* v = make(PyKind::Global);
    v->s = g;
    return v;
  }
  PyValue* int_value(int64_t i) {
    PyValue* v = make(PyKind::Int);
    v->i = i;
    return v;
  }
  PyValue* text(PyKind k, uint64_t len) {
    const uint8_t* q = take(len);
    PyValue* v = make(k);
    v->s.assign(reinterpret_cast<const char*>(q), len);
    return v;
  }
  PyValue* long_value(uint64_t len) {
    if (len > 8) fail("integer of " + std::to_string(len) + " bytes does not fit in int64");
    const uint8_t* q = take(len);
    uint64_t u = 0;
    for (uint64_t k = len; k-- > 0;) u = (u << 8) | q[k];
    if (len > 0 && len < 8 && (q[len - 1] & 0x80)) u |= ~uint64_t{0} << (8 * len);  // sign-extend
    return int_value(static_cast<int64_t>(u));
  }
  static std::vector<int64_t> int_tuple(const PyValue* t, bool* ok) {
    std::vector<int64_t> out;
    *ok = t && (t->kind == PyKind::Tuple || t->kind == PyKind::List);
    if (!*ok) return out;
    for (const PyValue* v : t->items) {
      if (v->kind != PyKind::Int) {
        *ok = false;
        return {};
      }
      out.push_back(v->i);
    }
    return out;
  }
  void set_item(PyValue* dict, PyValue* k, PyValue* v) {
    if (dict->kind != PyKind::Dict) fail("SETITEM on a " + std::string(py_kind_name(dict->kind)) + ", not a dict");
    // Repeated keys are kept (no quadratic search here); readers of a state_dict refuse duplicate names.
    dict->dict.emplace_back(k, v);
  }

  PyValue* reduce(PyValue* callable, PyValue* args) {
    if (callable->kind != PyKind::Global) fail("REDUCE of a " + std::string(py_kind_name(callable->kind)));
    if (args->kind != PyKind::Tuple) fail("REDUCE arguments are not a tuple");
    const std::string& g = callable->s;
    const auto& a = args->items;
    if (g == "collections.OrderedDict") {
      PyValue* d = make(PyKind::Dict);
      if (a.empty()) return d;
      if (a.size() != 1 || (a[0]->kind != PyKind::List && a[0]->kind != PyKind::Tuple))
        fail("OrderedDict(...) with unexpected arguments");
      for (const PyValue* pair : a[0]->items) {
        if ((pair->kind != PyKind::Tuple && pair->kind != PyKind::List) || pair->items.size() != 2)
          fail("OrderedDict item is not a pair");
        set_item(d, const_cast<PyValue*>(pair->items[0]), const_cast<PyValue*>(pair->items[1]));
      }
      return d;
    }
    if (g == "torch._utils._rebuild_tensor_v2") {
      if (a.size() < 4) fail("_rebuild_tensor_v2 with " + std::to_string(a.size()) + " arguments, expected >= 4");
      if (a[0]->kind != PyKind::Storage) fail("_rebuild_tensor_v2: first argument is not a storage");
      if (a[1]->kind != PyKind::Int || a[1]->i < 0) fail("_rebuild_tensor_v2: bad storage offset");
      bool ok_shape, ok_stride;
      PyValue* t = make(PyKind::Tensor);
      t->ref = a[0];
      t->i = a[1]->i;
      t->shape = int_tuple(a[2], &ok_shape);
      t->stride = int_tuple(a[3], &ok_stride);
      if (!ok_shape || !ok_stride) fail("_rebuild_tensor_v2: size or stride is not a tuple of ints");
      if (t->shape.size() != t->stride.size()) fail("_rebuild_tensor_v2: size and stride have different lengths");
      return t;
    }
    if (g == "torch._utils._rebuild_parameter" || g == "torch._utils._rebuild_parameter_with_state") {
      if (a.empty() || a[0]->kind != PyKind::Tensor) fail(g + ": first argument is not a tensor");
      return const_cast<PyValue*>(a[0]);
    }
    if (g == "builtins.set" || g == "__builtin__.set") {
      PyValue* s = make(PyKind::Set);
      if (a.size() == 1 && (a[0]->kind == PyKind::List || a[0]->kind == PyKind::Tuple)) s->items = a[0]->items;
      else if (!a.empty()) fail("set(...) with unexpected arguments");
      return s;
    }
    if (g == "torch.Size") {
      if (a.size() != 1 || a[0]->kind != PyKind::Tuple) fail("torch.Size(...) with unexpected arguments");
      return const_cast<PyValue*>(a[0]);
    }
    fail("REDUCE of '" + g + "' is not allowed (only tensor, parameter, OrderedDict, set and Size rebuilds)");
  }

  PyValue* persistent_load(PyValue* pid) {
    if (pid->kind != PyKind::Tuple || pid->items.size() < 5 || pid->items[0]->kind != PyKind::Str ||
        pid->items[0]->s != "storage")
      fail("persistent id is not a ('storage', type, key, location, numel) tuple");
    const auto& it = pid->items;
    int dtype;
    if (it[1]->kind != PyKind::Global || !storage_type_dtype(it[1]->s, &dtype)) fail("persistent id: unknown storage type");
    if (it[2]->kind != PyKind::Str) fail("persistent id: storage key is not a string");
    if (it[3]->kind != PyKind::Str) fail("persistent id: location is not a string");
    if (it[4]->kind != PyKind::Int || it[4]->i < 0) fail("persistent id: numel is not a non-negative int");
    PyValue* s = make(PyKind::Storage);
    s->cls = it[1];
    s->s = it[2]->s;
    s->str2 = it[3]->s;
    s->i = it[4]->i;
    return s;
  }

  // Executes one opcode; true at STOP.
  bool step() {
    switch (op_) {
      case 0x80: take(1); return false;                 // PROTO
      case 0x95: take(8); return false;                 // FRAME (advisory framing; content follows inline)
      case '.': return true;                            // STOP
      case '(':                                         // MARK
        if (marks_.size() >= opt_.limits.max_stack) fail("too many MARKs");
        marks_.push_back(stack_.size());
        return false;
      case '0': pop(); return false;                    // POP
      case '1': pop_mark(); return false;               // POP_MARK
      case '2': push(top()); return false;              // DUP
      case 'N': push(make(PyKind::None)); return false;
      case 0x88: case 0x89: {                           // NEWTRUE, NEWFALSE
        PyValue* v = make(PyKind::Bool);
        v->b = op_ == 0x88;
        push(v);
        return false;
      }
      case 'J': push(int_value(static_cast<int32_t>(take_le(4)))); return false;  // BININT
      case 'K': push(int_value(static_cast<int64_t>(take_le(1)))); return false;  // BININT1
      case 'M': push(int_value(static_cast<int64_t>(take_le(2)))); return false;  // BININT2
      case 0x8a: push(long_value(take_le(1))); return false;                       // LONG1
      case 0x8b: push(long_value(take_le(4))); return false;                       // LONG4
      case 'G': {                                                                  // BINFLOAT, big-endian
        const uint8_t* q = take(8);
        uint64_t u = 0;
        for (int k = 0; k < 8; ++k) u = (u << 8) | q[k];
        PyValue* v = make(PyKind::Float);
        std::memcpy(&v->f, &u, 8);
        push(v);
        return false;
      }
      case 'X': push(text(PyKind::Str, take_le(4))); return false;    // BINUNICODE
      case 0x8c: push(text(PyKind::Str, take_le(1))); return false;   // SHORT_BINUNICODE
      case 0x8d: push(text(PyKind::Str, take_le(8))); return false;   // BINUNICODE8
      case 'T': push(text(PyKind::Str, take_le(4))); return false;    // BINSTRING (py2 str)
      case 'U': push(text(PyKind::Str, take_le(1))); return false;    // SHORT_BINSTRING
      case 'B': push(text(PyKind::Bytes, take_le(4))); return false;  // BINBYTES
      case 'C': push(text(PyKind::Bytes, take_le(1))); return false;  // SHORT_BINBYTES
      case 0x8e: push(text(PyKind::Bytes, take_le(8))); return false; // BINBYTES8
      case ')': push(make(PyKind::Tuple)); return false;              // EMPTY_TUPLE
      case 't': push(tuple_of(pop_mark())); return false;            // TUPLE
      case 0x85: case 0x86: case 0x87: {                              // TUPLE1..3
        const int k = op_ - 0x84;
        std::vector<PyValue*> items(k);
        for (int j = k - 1; j >= 0; --j) items[j] = pop();
        push(tuple_of(std::move(items)));
        return false;
      }
      case ']': push(make(PyKind::List)); return false;  // EMPTY_LIST
      case 'l': {                                        // LIST
        PyValue* l = make(PyKind::List);
        auto items = pop_mark();
        l->items.assign(items.begin(), items.end());
        push(l);
        return false;
      }
      case 'a': {  // APPEND
        PyValue* v = pop();
        PyValue* l = top();
        if (l->kind != PyKind::List) fail("APPEND to a " + std::string(py_kind_name(l->kind)));
        l->items.push_back(v);
        return false;
      }
      case 'e': {  // APPENDS
        auto items = pop_mark();
        PyValue* l = top();
        if (l->kind != PyKind::List) fail("APPENDS to a " + std::string(py_kind_name(l->kind)));
        l->items.insert(l->items.end(), items.begin(), items.end());
        return false;
      }
      case '}': push(make(PyKind::Dict)); return false;  // EMPTY_DICT
      case 'd': {                                        // DICT
        auto items = pop_mark();
        if (items.size() % 2) fail("DICT with an odd number of items");
        PyValue* d = make(PyKind::Dict);
        for (size_t j = 0; j < items.size(); j += 2) set_item(d, items[j], items[j + 1]);
        push(d);
        return false;
      }
      case 's': {  // SETITEM
        PyValue* v = pop();
        PyValue* k = pop();
        set_item(top(), k, v);
        return false;
      }
      case 'u': {  // SETITEMS
        auto items = pop_mark();
        if (items.size() % 2) fail("SETITEMS with an odd number of items");
        PyValue* d = top();
        for (size_t j = 0; j < items.size(); j += 2) set_item(d, items[j], items[j + 1]);
        return false;
      }
      case 0x8f: push(make(PyKind::Set)); return false;  // EMPTY_SET
      case 0x90: {                                       // ADDITEMS
        auto items = pop_mark();
        PyValue* s = top();
        if (s->kind != PyKind::Set) fail("ADDITEMS to a " + std::string(py_kind_name(s->kind)));
        s->items.insert(s->items.end(), items.begin(), items.end());
        return false;
      }
      case 0x91: {  // FROZENSET
        PyValue* s = make(PyKind::Set);
        auto items = pop_mark();
        s->items.assign(items.begin(), items.end());
        push(s);
        return false;
      }
      case 'c': {  // GLOBAL "module\nname\n"
        const std::string module = take_line();
        const std::string name = take_line();
        push(global(module, name));
        return false;
      }
      case 0x93: {  // STACK_GLOBAL
        PyValue* name = pop();
        PyValue* module = pop();
        if (module->kind != PyKind::Str || name->kind != PyKind::Str) fail("STACK_GLOBAL needs two strings");
        push(global(module->s, name->s));
        return false;
      }
      case 'R': {  // REDUCE
        PyValue* args = pop();
        PyValue* callable = pop();
        push(reduce(callable, args));
        return false;
      }
      case 0x81: {  // NEWOBJ cls.__new__(cls, *args): only inert module classes
        PyValue* args = pop();
        PyValue* cls = pop();
        if (cls->kind != PyKind::Global || !is_module_class(cls->s))
          fail("NEWOBJ of '" + (cls->kind == PyKind::Global ? cls->s : py_kind_name(cls->kind)) +
               "': only torchvision / torch.nn module classes may be instantiated (inertly)");
        if (args->kind != PyKind::Tuple) fail("NEWOBJ arguments are not a tuple");
        PyValue* o = make(PyKind::Object);
        o->cls = cls;
        push(o);
        return false;
      }
      case 'b': {  // BUILD: obj.__setstate__(state), recorded as data
        PyValue* state = pop();
        PyValue* obj = top();
        if (obj->kind == PyKind::Object) obj->state = state;
        // A dict's BUILD (the state_dict's _metadata attribute) and a tensor's are ignored: attributes only.
        else if (obj->kind != PyKind::Dict && obj->kind != PyKind::Tensor)
          fail("BUILD on a " + std::string(py_kind_name(obj->kind)));
        return false;
      }
      case 'Q': push(persistent_load(pop())); return false;  // BINPERSID
      case 'q': memo_put(take_le(1)); return false;          // BINPUT
      case 'r': memo_put(take_le(4)); return false;          // LONG_BINPUT
      case 0x94: memo_put(memo_.size()); return false;       // MEMOIZE
      case 'h': memo_get(take_le(1)); return false;          // BINGET
      case 'j': memo_get(take_le(4)); return false;          // LONG_BINGET
      default: {
        fail("unsupported pickle opcode");
      }
    }
  }

  const uint8_t* p_;
  size_t n_;
  const PickleOptions& opt_;
  PickleResult& out_;
  size_t pos_ = 0, op_pos_ = 0;
  uint8_t op_ = 0;
  std::vector<PyValue*> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, PyValue*> memo_;
};

}  // namespace

const char* py_kind_name(PyKind k) {
  static const char* names[] = {"None",  "bool", "int", "float",  "str",     "bytes",  "tuple",
                                "list",  "dict", "set", "global", "object",  "storage", "tensor"};
  static_assert(std::size(names) == static_cast<size_t>(PyKind::Tensor) + 1);
  return names[static_cast<int>(k)];
}

const PyValue* PyValue::get(const std::string& key) const {
  if (kind != PyKind::Dict) return nullptr;
  for (const auto& [k, v] : dict)
    if (k->kind == PyKind::Str && k->s == key) return v;
  return nullptr;
}

bool storage_type_dtype(const std::string& global, int* dtype_index) {
  for (const auto& t : kStorageTypes)
    if (global == t.global) {
      *dtype_index = t.dtype_index;
      return true;
    }
  return false;
}

PickleResult run_pickle(const uint8_t* data, size_t size, const PickleOptions& options) {
  PickleResult out;
  Machine m(data, size, options, out);
  m.run();
  return out;
}

}  // namespace omniloc::convert
