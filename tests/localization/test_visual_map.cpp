#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "engine/random.h"
#include "localization/visual_map.h"
#include "test_util.h"

namespace omniloc {
namespace {

VisualMap small_map() {
  VisualMap m("mobilenet_v3_large", "00112233aabbccdd", 3, {"A", "B"});
  const float d0[3] = {0, 0, 0}, d1[3] = {1, 0, 0}, d2[3] = {0, 2, 0}, d3[3] = {0.9f, 0, 0};
  m.add({"a0.jpeg", 0, 0.0f, 0.0f}, d0);
  m.add({"a1.jpeg", 0, 1.0f, 0.5f}, d1);
  m.add({"b0.jpeg", 1, 5.0f, 5.0f}, d2);
  m.add({"b1.jpeg", 1, 6.0f, 5.0f}, d3);
  return m;
}

TEST(VisualMap, NearestSearchesOnlyThePredictedRoom) {
  const VisualMap m = small_map();
  const float q[3] = {0.95f, 0, 0};
  // Globally b1 (0.05 away) is nearest; within room A it is a1 (0.05 away too, but b1 is not in A).
  const MapMatch in_a = m.nearest(q, 0);
  EXPECT_EQ(in_a.index, 1);
  EXPECT_NEAR(in_a.distance, 0.05f, 1e-6f);
  const MapMatch in_b = m.nearest(q, 1);
  EXPECT_EQ(in_b.index, 3);
  const float q2[3] = {0.91f, 0, 0};
  EXPECT_EQ(m.nearest(q2, -1).index, 3);
  EXPECT_THROW(m.nearest(q, 5), std::out_of_range);
}

TEST(VisualMap, ExactSearchMatchesBruteForceOnRandomData) {
  Rng rng(3);
  const int64_t dim = 37;
  VisualMap m("resnet18", "f", dim, {"r0", "r1", "r2"});
  std::vector<std::vector<float>> descs;
  for (int i = 0; i < 200; ++i) {
    std::vector<float> d(dim);
    for (auto& v : d) v = rng.normal();
    descs.push_back(d);
    m.add({"i" + std::to_string(i), i % 3, float(i), 0.0f}, d.data());
  }
  for (int t = 0; t < 20; ++t) {
    std::vector<float> q(dim);
    for (auto& v : q) v = rng.normal();
    for (int room = -1; room < 3; ++room) {
      double best = 1e300;
      int64_t best_i = -1;
      for (int i = 0; i < 200; ++i) {
        if (room >= 0 && i % 3 != room) continue;
        double d2 = 0;
        for (int k = 0; k < dim; ++k) d2 += (double(q[k]) - descs[i][k]) * (double(q[k]) - descs[i][k]);
        if (d2 < best) best = d2, best_i = i;
      }
      const MapMatch got = m.nearest(q.data(), room);
      EXPECT_EQ(got.index, best_i);
      EXPECT_NEAR(got.distance, std::sqrt(best), 1e-5);
    }
  }
}

TEST(VisualMap, SaveLoadRoundTrip) {
  const std::string path = test::temp_dir() + "/map.safetensors";
  const VisualMap m = small_map();
  m.save(path);
  const VisualMap r = VisualMap::load(path);
  EXPECT_EQ(r.arch(), "mobilenet_v3_large");
  EXPECT_EQ(r.model_fingerprint(), "00112233aabbccdd");
  EXPECT_EQ(r.room_names(), m.room_names());
  ASSERT_EQ(r.size(), 4u);
  EXPECT_EQ(r.entries()[2].image, "b0.jpeg");
  EXPECT_EQ(r.entries()[2].room, 1);
  EXPECT_EQ(r.entries()[1].y, 0.5f);
  const float q[3] = {0.95f, 0, 0};
  EXPECT_EQ(r.nearest(q, 0).index, 1);
}

TEST(VisualMap, CorruptedOrTruncatedFilesAreRefused) {
  const std::string dir = test::temp_dir();
  const std::string path = dir + "/map.safetensors";
  small_map().save(path);
  std::vector<uint8_t> bytes = test::read_file_bytes(path);
  // Flip one byte of the last descriptor value: the file still parses, the checksum catches it.
  std::vector<uint8_t> flipped = bytes;
  flipped[flipped.size() - 1 - 16] ^= 0x40;
  test::write_file_bytes(dir + "/flipped.safetensors", flipped);
  try {
    VisualMap::load(dir + "/flipped.safetensors");
    FAIL() << "a corrupted map loaded";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("checksum"), std::string::npos) << e.what();
  }
  for (size_t cut : {size_t(4), size_t(20), bytes.size() / 2, bytes.size() - 1}) {
    std::vector<uint8_t> t(bytes.begin(), bytes.begin() + cut);
    test::write_file_bytes(dir + "/cut.safetensors", t);
    EXPECT_ANY_THROW(VisualMap::load(dir + "/cut.safetensors")) << cut;
  }
  EXPECT_ANY_THROW(VisualMap::load(dir + "/missing.safetensors"));
}

TEST(Fnv1a, KnownVectors) {
  // FNV-1a 64 test vectors: "" -> cbf29ce484222325, "a" -> af63dc4c8601ec8c.
  EXPECT_EQ(fnv1a64_hex("", 0), "cbf29ce484222325");
  EXPECT_EQ(fnv1a64_hex("a", 1), "af63dc4c8601ec8c");
}

}  // namespace
}  // namespace omniloc
