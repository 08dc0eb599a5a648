#include "engine/npy.h"

#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>

namespace omniloc {

namespace {

constexpr char kMagic[] = "\x93NUMPY";
constexpr int64_t kMaxElements = int64_t{1} << 34;  // 64 GiB of float32: beyond any sane input

[[noreturn]] void fail(const std::string& name, const std::string& what) {
  throw NpyError("npy " + name + ": " + what);
}

void skip_spaces(const std::string& h, size_t& i) {
  while (i < h.size() && (h[i] == ' ' || h[i] == '\t' || h[i] == '\n')) ++i;
}

// The value text after 'key': in the header dict (a quoted string, True/False or a tuple).
std::string dict_value(const std::string& h, const std::string& key, const std::string& name) {
  const size_t k = h.find("'" + key + "'");
  if (k == std::string::npos) fail(name, "header has no '" + key + "' entry: " + h);
  size_t i = h.find(':', k);
  if (i == std::string::npos) fail(name, "malformed header: " + h);
  ++i;
  skip_spaces(h, i);
  if (i >= h.size()) fail(name, "malformed header: " + h);
  size_t end;
  if (h[i] == '\'' || h[i] == '"') {
    end = h.find(h[i], i + 1);
    if (end == std::string::npos) fail(name, "malformed header: " + h);
    return h.substr(i + 1, end - i - 1);
  }
  if (h[i] == '(') {
    end = h.find(')', i);
    if (end == std::string::npos) fail(name, "malformed header: " + h);
    return h.substr(i, end - i + 1);
  }
  end = h.find_first_of(",}", i);
  if (end == std::string::npos) fail(name, "malformed header: " + h);
  std::string v = h.substr(i, end - i);
  while (!v.empty() && v.back() == ' ') v.pop_back();
  return v;
}

Shape parse_shape(const std::string& tuple, const std::string& name) {
  Shape shape;
  size_t i = 1;
  while (i < tuple.size()) {
    skip_spaces(tuple, i);
    if (tuple[i] == ')') break;
    if (tuple[i] < '0' || tuple[i] > '9') fail(name, "bad shape " + tuple);
    int64_t v = 0;
    while (i < tuple.size() && tuple[i] >= '0' && tuple[i] <= '9') {
      if (v > (std::numeric_limits<int64_t>::max() - 9) / 10) fail(name, "shape dimension overflows: " + tuple);
      v = v * 10 + (tuple[i] - '0');
      ++i;
    }
    shape.push_back(v);
    skip_spaces(tuple, i);
    if (i < tuple.size() && tuple[i] == ',') ++i;
  }
  int64_t n = 1;
  for (int64_t d : shape) {
    if (d != 0 && n > kMaxElements / d) fail(name, "shape " + tuple + " is too large");
    n *= d;
  }
  return shape;
}

}  // namespace

Tensor parse_npy(const uint8_t* data, size_t size, const std::string& name) {
  if (size < 10 || std::memcmp(data, kMagic, 6) != 0) fail(name, "not a .npy file (no \\x93NUMPY magic)");
  const int major = data[6];
  size_t header_len, header_start;
  if (major == 1) {
    header_len = data[8] | (static_cast<size_t>(data[9]) << 8);
    header_start = 10;
  } else if (major == 2 || major == 3) {
    if (size < 12) fail(name, "truncated header");
    header_len = data[8] | (static_cast<size_t>(data[9]) << 8) | (static_cast<size_t>(data[10]) << 16) |
                 (static_cast<size_t>(data[11]) << 24);
    header_start = 12;
  } else {
    fail(name, "unsupported format version " + std::to_string(major) + "." + std::to_string(data[7]));
  }
  if (header_len > size - header_start) fail(name, "header runs past the end of the file");
  const std::string h(reinterpret_cast<const char*>(data + header_start), header_len);
  const std::string descr = dict_value(h, "descr", name);
  if (descr != "<f4" && descr != "=f4" && descr != "f4")
    fail(name, "dtype '" + descr + "' is not little-endian float32 ('<f4'); convert with "
               "numpy: a.astype('<f4')");
  if (dict_value(h, "fortran_order", name) != "False") fail(name, "Fortran-order arrays are not supported");
  const Shape shape = parse_shape(dict_value(h, "shape", name), name);
  const int64_t n = shape_numel(shape);
  const size_t data_start = header_start + header_len;
  const size_t need = static_cast<size_t>(n) * 4;
  if (size - data_start != need)
    fail(name, "shape " + shape_to_string(shape) + " needs " + std::to_string(need) + " data bytes, the file has " +
                   std::to_string(size - data_start));
  Tensor t = Tensor::empty(shape);
  if (n) std::memcpy(t.data(), data + data_start, need);
  return t;
}

Tensor read_npy(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot open the file");
  std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return parse_npy(bytes.data(), bytes.size(), path);
}

std::vector<uint8_t> serialize_npy(const Tensor& t) {
  std::string shape = "(";
  for (int64_t i = 0; i < t.dim(); ++i) shape += std::to_string(t.size(i)) + (t.dim() == 1 ? "," : (i + 1 < t.dim() ? ", " : ""));
  shape += ")";
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': " + shape + ", }";
  // Pad with spaces so the data starts at a multiple of 64 bytes, ending the header with '\n'.
  const bool v2 = header.size() + 11 + 64 > 65535;
  const size_t prefix = v2 ? 12 : 10;
  const size_t total = (prefix + header.size() + 1 + 63) / 64 * 64;
  header.append(total - prefix - header.size() - 1, ' ');
  header.push_back('\n');
  std::vector<uint8_t> out(kMagic, kMagic + 6);
  out.push_back(v2 ? 2 : 1);
  out.push_back(0);
  const size_t hl = header.size();
  out.push_back(hl & 0xff);
  out.push_back((hl >> 8) & 0xff);
  if (v2) {
    out.push_back((hl >> 16) & 0xff);
    out.push_back((hl >> 24) & 0xff);
  }
  out.insert(out.end(), header.begin(), header.end());
  const std::vector<float> v = t.to_vector();
  const size_t at = out.size();
  out.resize(at + v.size() * 4);
  if (!v.empty()) std::memcpy(out.data() + at, v.data(), v.size() * 4);
  return out;
}

void write_npy(const std::string& path, const Tensor& t) {
  const std::vector<uint8_t> bytes = serialize_npy(t);
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw NpyError("npy " + path + ": cannot write " + tmp);
    out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    if (!out) throw NpyError("npy " + path + ": write failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw NpyError("npy " + path + ": cannot rename " + tmp);
  }
}

}  // namespace omniloc
