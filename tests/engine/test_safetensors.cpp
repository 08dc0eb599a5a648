// safetensors I/O: round trips in every dtype, interchange with the python oracle's writer, binary16 / bfloat16
// conversions against numpy, and every malformed-file rule (each a SafetensorsError naming the file).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <functional>
#include <sstream>

#include "common/test_util.h"
#include "engine/safetensors.h"

namespace omniloc {
namespace {

RawTensor raw(DType dtype, Shape shape, size_t fill_seed = 1) {
  RawTensor t;
  t.dtype = dtype;
  t.shape = std::move(shape);
  t.bytes.resize(checked_byte_size(t.shape, dtype, "test"));
  for (size_t i = 0; i < t.bytes.size(); ++i) t.bytes[i] = static_cast<uint8_t>((i * 31 + fill_seed * 7) & 0xff);
  return t;
}

// A hand-made file: the given header text (unpadded), then `data`.
std::vector<uint8_t> make_file(const std::string& header, const std::vector<uint8_t>& data, uint64_t len_override = 0,
                               bool use_override = false) {
  std::vector<uint8_t> out;
  out.reserve(8 + header.size() + data.size());
  const uint64_t len = use_override ? len_override : header.size();
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<uint8_t>((len >> (8 * i)) & 0xff));
  for (char c : header) out.push_back(static_cast<uint8_t>(c));
  for (uint8_t b : data) out.push_back(b);
  return out;
}

// Expects parse_safetensors to throw a SafetensorsError whose message names the file and contains `needle`.
void expect_rejected(const std::vector<uint8_t>& bytes, const std::string& needle) {
  const std::string name = "case.safetensors";
  try {
    parse_safetensors(bytes.data(), bytes.size(), name);
    ADD_FAILURE() << "accepted a malformed file; expected an error containing '" << needle << "'";
  } catch (const SafetensorsError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(name), std::string::npos) << msg;
    EXPECT_NE(msg.find(needle), std::string::npos) << "message: " << msg << "\nexpected to contain: " << needle;
  }
}

TEST(Safetensors, RoundTripEveryDtypeScalarsEmptyAndMetadata) {
  SafetensorsFile f;
  f.metadata = {{"omniloc.arch", "alexnet"}, {"k", "v with \"quotes\" and \xc3\xa9"}};
  const DType all[] = {DType::F32, DType::F16, DType::BF16, DType::F64, DType::I64,
                       DType::I32, DType::I16, DType::I8,   DType::U8,  DType::BOOL};
  size_t seed = 0;
  for (DType d : all) {
    f.tensors.emplace_back(std::string("t_") + dtype_name(d), raw(d, {2, 3}, ++seed));
    f.tensors.emplace_back(std::string("scalar_") + dtype_name(d), raw(d, {}, ++seed));
    f.tensors.emplace_back(std::string("empty_") + dtype_name(d), raw(d, {0, 5}, ++seed));
  }
  const std::string dir = test::temp_dir();
  const std::string path = dir + "/rt.safetensors";
  write_safetensors(path, f);
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  const std::vector<uint8_t> on_disk = test::read_file_bytes(path);
  EXPECT_EQ(on_disk, serialize_safetensors(f));
  // Header length is a multiple of 8, so the data area is 8-byte aligned.
  uint64_t hlen = 0;
  std::memcpy(&hlen, on_disk.data(), 8);
  EXPECT_EQ(hlen % 8, 0u);

  const SafetensorsFile g = read_safetensors(path);
  EXPECT_EQ(g.metadata, f.metadata);
  ASSERT_EQ(g.tensors.size(), f.tensors.size());
  for (size_t i = 0; i < f.tensors.size(); ++i) {
    EXPECT_EQ(g.tensors[i].first, f.tensors[i].first);  // data order is preserved
    EXPECT_EQ(g.tensors[i].second.dtype, f.tensors[i].second.dtype);
    EXPECT_EQ(g.tensors[i].second.shape, f.tensors[i].second.shape);
    EXPECT_EQ(g.tensors[i].second.bytes, f.tensors[i].second.bytes);
  }
  ASSERT_NE(g.find("scalar_F32"), nullptr);
  EXPECT_EQ(g.find("scalar_F32")->shape, Shape{});
  EXPECT_EQ(g.find("missing"), nullptr);
}

TEST(Safetensors, DtypeNamesAndSizes) {
  EXPECT_STREQ(dtype_name(DType::BF16), "BF16");
  EXPECT_EQ(dtype_size(DType::F64), 8u);
  EXPECT_EQ(dtype_size(DType::BOOL), 1u);
  EXPECT_EQ(dtype_from_name("I16"), DType::I16);
  EXPECT_THROW(dtype_from_name("F8_E4M3X"), SafetensorsError);
}

TEST(Safetensors, FloatConversionsFromEveryDtype) {
  Tensor t = Tensor::from_vector({2, 2}, {1.5f, -2.25f, 1e-3f, 3e4f});
  for (DType d : {DType::F32, DType::F64, DType::F16, DType::BF16}) {
    const RawTensor r = RawTensor::from_tensor(t, d);
    EXPECT_EQ(r.bytes.size(), 4 * dtype_size(d));
    const Tensor back = r.to_float_tensor();
    // f16 keeps 11 significant bits, bf16 8: relative error <= 2^-11 and 2^-8 respectively (round to nearest).
    const double rtol = d == DType::F16 ? std::ldexp(1.0, -11) : d == DType::BF16 ? std::ldexp(1.0, -8) : 0.0;
    EXPECT_TRUE(test::all_close(back, t, 0.0, rtol)) << dtype_name(d);
  }
  RawTensor ints;
  ints.dtype = DType::I64;
  ints.shape = {3};
  const int64_t iv[] = {-5, 0, 1LL << 40};
  ints.bytes.resize(24);
  std::memcpy(ints.bytes.data(), iv, 24);
  EXPECT_EQ(ints.to_float_tensor().to_vector(), (std::vector<float>{-5.0f, 0.0f, 1099511627776.0f}));
  RawTensor bytes;
  bytes.dtype = DType::I8;
  bytes.shape = {2};
  bytes.bytes = {0xff, 0x7f};
  EXPECT_EQ(bytes.to_float_tensor().to_vector(), (std::vector<float>{-1.0f, 127.0f}));
  bytes.dtype = DType::U8;
  EXPECT_EQ(bytes.to_float_tensor().to_vector(), (std::vector<float>{255.0f, 127.0f}));
  bytes.dtype = DType::BOOL;
  EXPECT_THROW(bytes.to_float_tensor(), SafetensorsError);
  EXPECT_THROW(RawTensor::from_tensor(t, DType::I32), SafetensorsError);
  EXPECT_EQ(bfloat16_to_float(0x3f80), 1.0f);
  EXPECT_EQ(float_to_bfloat16(1.0f + std::ldexp(1.0f, -8)), 0x3f80);  // exact tie rounds to even
  EXPECT_EQ(float_to_bfloat16(1.0f + 3 * std::ldexp(1.0f, -8)), 0x3f82);
  EXPECT_TRUE(std::isnan(bfloat16_to_float(float_to_bfloat16(std::nanf("")))));
}

// numpy's float16 is the reference: every one of the 65536 bit patterns decodes identically (NaNs as NaN), and
// float32 probes (random magnitudes over 1e-9..1e5, the overflow edge, subnormals, exact ties) round identically.
TEST(Safetensors, HalfConversionMatchesNumpyBitForBit) {
  const std::string path = test::temp_dir() + "/halves.safetensors";
  test::run_python("safetensors_oracle.py", {"halves", path});
  const SafetensorsFile f = read_safetensors(path);
  const std::vector<float> bits = f.find("bits")->to_float_tensor().to_vector();
  const std::vector<float> values = f.find("values")->to_float_tensor().to_vector();
  ASSERT_EQ(bits.size(), 65536u);
  int bad = 0;
  for (size_t i = 0; i < bits.size(); ++i) {
    const float got = half_to_float(static_cast<uint16_t>(bits[i]));
    const bool same = std::isnan(values[i]) ? std::isnan(got) : std::memcmp(&got, &values[i], 4) == 0;
    if (!same && ++bad < 5) ADD_FAILURE() << "half 0x" << std::hex << static_cast<int>(bits[i]) << ": " << got;
  }
  EXPECT_EQ(bad, 0);
  const std::vector<float> probes = f.find("probes")->to_float_tensor().to_vector();
  const std::vector<float> rounded = f.find("rounded")->to_float_tensor().to_vector();
  bad = 0;
  for (size_t i = 0; i < probes.size(); ++i) {
    const uint16_t got = float_to_half(probes[i]);
    if (got != static_cast<uint16_t>(rounded[i]) && ++bad < 5)
      ADD_FAILURE() << "float_to_half(" << probes[i] << ") = " << got << ", numpy " << rounded[i];
  }
  EXPECT_EQ(bad, 0);
}

// Files written by tests/python/oracle_io.py (what three other modules' oracles produce) read back exactly, and
// a file omniloc writes reads back in python with the same values.
TEST(Safetensors, InterchangeWithPythonOracleWriter) {
  const std::string dir = test::temp_dir();
  test::run_python("safetensors_oracle.py", {"write", dir + "/py.safetensors"});
  const SafetensorsFile f = read_safetensors(dir + "/py.safetensors");
  EXPECT_EQ(f.metadata.at("source"), "oracle");
  EXPECT_EQ(f.find("f32")->to_float_tensor().to_vector(), (std::vector<float>{-1.0f, -0.5f, 0.0f, 0.5f, 1.0f, 1.5f}));
  EXPECT_EQ(f.find("f32")->shape, (Shape{2, 3}));
  EXPECT_EQ(f.find("f64")->dtype, DType::F64);
  EXPECT_EQ(f.find("f64")->to_float_tensor().to_vector()[1], -2.5f);
  const std::vector<float> h = f.find("f16")->to_float_tensor().to_vector();
  EXPECT_EQ(h[0], half_to_float(0x2e66));  // 0.1 in binary16
  EXPECT_EQ(h[1], -65504.0f);
  EXPECT_EQ(h[2], std::ldexp(1.0f, -24));   // 6e-8 rounds to the smallest subnormal
  EXPECT_TRUE(std::isinf(h[3]));
  EXPECT_EQ(f.find("i64")->to_float_tensor().to_vector(), (std::vector<float>{-1099511627776.0f, 7.0f}));
  EXPECT_EQ(f.find("i32")->to_float_tensor().to_vector(), (std::vector<float>{-3.0f, 1073741824.0f}));
  EXPECT_EQ(f.find("u8")->to_float_tensor().to_vector(), (std::vector<float>{0.0f, 255.0f, 17.0f}));
  // oracle_io writes numpy 0-d arrays as shape [1] (np.ascontiguousarray promotes them), so check the value only.
  EXPECT_EQ(f.find("scalar")->to_float_tensor().item(), 42.0f);
  EXPECT_EQ(f.find("empty")->shape, (Shape{0, 4}));

  SafetensorsFile mine;
  mine.metadata = {{"who", "omniloc"}};
  mine.tensors.emplace_back("w", RawTensor::from_tensor(Tensor::from_vector({2, 2}, {0.25f, -1.0f, 3.0f, 8.5f})));
  mine.tensors.emplace_back("h", RawTensor::from_tensor(Tensor::from_vector({1}, {0.5f}), DType::F16));
  RawTensor steps;  // a num_batches_tracked-style int64 scalar
  steps.dtype = DType::I64;
  steps.shape = {};
  steps.bytes = {3, 0, 0, 0, 0, 0, 0, 0};
  mine.tensors.emplace_back("steps", steps);
  write_safetensors(dir + "/mine.safetensors", mine);
  const std::string out = test::run_python("safetensors_oracle.py", {"check", dir + "/mine.safetensors"});
  EXPECT_NE(out.find("meta who omniloc"), std::string::npos) << out;
  EXPECT_NE(out.find("w float32 [2, 2] 0.25 -1.0 3.0 8.5"), std::string::npos) << out;
  EXPECT_NE(out.find("h float16 [1] 0.5"), std::string::npos) << out;
  EXPECT_NE(out.find("steps int64 [] 3.0"), std::string::npos) << out;
}

TEST(Safetensors, WriteRejectsInconsistentTensors) {
  SafetensorsFile f;
  RawTensor bad = raw(DType::F32, {2});
  bad.bytes.pop_back();
  f.tensors.emplace_back("bad", bad);
  EXPECT_THROW(serialize_safetensors(f), SafetensorsError);
  SafetensorsFile dup;
  dup.tensors.emplace_back("a", raw(DType::U8, {1}));
  dup.tensors.emplace_back("a", raw(DType::U8, {1}));
  const std::string path = test::temp_dir() + "/dup.safetensors";
  EXPECT_THROW(write_safetensors(path, dup), SafetensorsError);
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  EXPECT_THROW(read_safetensors(path), SafetensorsError);  // missing file: an error naming it, not a crash
}

TEST(Safetensors, TruncatedFilesAreRejectedAtEveryCut) {
  SafetensorsFile f;
  f.metadata = {{"m", "x"}};
  f.tensors.emplace_back("a", raw(DType::F32, {3, 4}));
  f.tensors.emplace_back("b", raw(DType::I64, {2}));
  const std::vector<uint8_t> full = serialize_safetensors(f);
  uint64_t hlen = 0;
  std::memcpy(&hlen, full.data(), 8);
  // Cuts inside the length, inside the header, at the header's end, and inside the data.
  const size_t cuts[] = {0, 3, 7, 8, 9, 8 + hlen / 2, 8 + hlen - 1, 8 + hlen, 8 + hlen + 5, full.size() - 1};
  for (size_t cut : cuts) {
    SCOPED_TRACE("cut at " + std::to_string(cut) + " of " + std::to_string(full.size()));
    const std::vector<uint8_t> part(full.begin(), full.begin() + static_cast<std::ptrdiff_t>(cut));
    const std::string needle = cut < 8 ? "shorter than" : cut < 8 + hlen ? "exceeds the file" : "beyond the data";
    expect_rejected(part, needle);
  }
  // Every single cut is rejected (the cheap exhaustive version of the above).
  for (size_t cut = 0; cut < full.size(); ++cut) {
    EXPECT_THROW(parse_safetensors(full.data(), cut, "cut"), SafetensorsError) << cut;
  }
  EXPECT_NO_THROW(parse_safetensors(full.data(), full.size(), "whole"));
}

TEST(Safetensors, MalformedHeadersEachGetAClearError) {
  const std::vector<uint8_t> d16(16, 0);
  expect_rejected(make_file("{}", {}, 100'000'001, true), "exceeds the limit");
  expect_rejected(make_file("{}", {}, 1ULL << 63, true), "exceeds the limit");
  expect_rejected(make_file("{}", {}, 50, true), "exceeds the file");
  expect_rejected(make_file("", {}), "does not start with '{'");
  expect_rejected(make_file(" {}", {}), "does not start with '{'");
  expect_rejected(make_file("[1,2]", {}), "does not start with '{'");
  expect_rejected(make_file("{\"a\":", {}), "not valid JSON");
  expect_rejected(make_file("{\"a\": 1} x", {}), "not valid JSON");
  expect_rejected(make_file("{\"a\": 1}", {}), "entry is not an object");
  expect_rejected(make_file("{\"__metadata__\": {\"k\": 3}}", {}), "is not a string");
  expect_rejected(make_file("{\"__metadata__\": [1]}", {}), "__metadata__ is not an object");
  const auto entry = [](const std::string& dtype, const std::string& shape, const std::string& offs) {
    return "{\"t\":{\"dtype\":\"" + dtype + "\",\"shape\":" + shape + ",\"data_offsets\":" + offs + "}}";
  };
  const std::vector<uint8_t> good = make_file(entry("F32", "[2,2]", "[0,16]"), d16);
  EXPECT_NO_THROW(parse_safetensors(good.data(), good.size(), "ok"));
  expect_rejected(make_file(entry("F33", "[2,2]", "[0,16]"), d16), "unknown safetensors dtype 'F33'");
  expect_rejected(make_file(entry("F32", "[2,2]", "[0,17]"), d16), "beyond the data area");
  expect_rejected(make_file(entry("F32", "[2,2]", "[8,4]"), d16), "begin 8 > end 4");
  expect_rejected(make_file(entry("F32", "[2,2]", "[0]"), d16), "data_offsets must be an array");
  expect_rejected(make_file(entry("F32", "[2,2]", "[0,-16]"), d16), "is negative");
  expect_rejected(make_file(entry("F32", "[2,3]", "[0,16]"), d16), "needs 24 bytes but data_offsets span 16");
  expect_rejected(make_file(entry("F32", "[2,-2]", "[0,16]"), d16), "shape dimension is negative");
  expect_rejected(make_file(entry("F32", "[2.5,2]", "[0,16]"), d16), "not a non-negative integer");
  expect_rejected(make_file(entry("F32", "[4294967296,4294967296]", "[0,16]"), d16), "overflows int64");
  expect_rejected(make_file(entry("U8", "[9223372036854775807,2]", "[0,16]"), d16), "overflows int64");
  expect_rejected(make_file(entry("F32", "[18446744073709551615]", "[0,16]"), d16), "too large");
}

TEST(Safetensors, LayoutRulesOverlapGapTrailingDuplicate) {
  const std::vector<uint8_t> d16(16, 0);
  const std::string two_ok =
      "{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]},"
      "\"z\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[8,16]},"
      "\"e\":{\"dtype\":\"F32\",\"shape\":[0],\"data_offsets\":[8,8]}}";
  const auto ok_file = make_file(two_ok, d16);
  const SafetensorsFile f = parse_safetensors(ok_file.data(), ok_file.size(), "ok");
  ASSERT_EQ(f.tensors.size(), 3u);
  EXPECT_EQ(f.tensors[0].first, "a");  // sorted by offset, not by name
  EXPECT_EQ(f.tensors[1].first, "e");
  EXPECT_EQ(f.tensors[2].first, "z");
  expect_rejected(make_file("{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]},"
                            "\"b\":{\"dtype\":\"F32\",\"shape\":[3],\"data_offsets\":[4,16]}}",
                            d16),
                  "overlaps");
  expect_rejected(make_file("{\"a\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[0,4]},"
                            "\"b\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[8,16]}}",
                            d16),
                  "gap in the data area");
  expect_rejected(make_file("{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]}}", d16),
                  "trailing bytes");
  expect_rejected(make_file("{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]},"
                            "\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[8,16]}}",
                            d16),
                  "duplicate key 'a'");
  expect_rejected(make_file("{\"a\":{\"dtype\":\"F32\",\"shape\":[4],\"data_offsets\":[0,16],\"extra\":1}}", d16),
                  "unexpected field 'extra'");
}

}  // namespace
}  // namespace omniloc
