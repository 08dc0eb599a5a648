// An example of embedding omniloc on a robot: load the model and the map once, then localize each panorama
// the camera delivers. Build it against an installed omniloc with
//
//   find_package(omniloc REQUIRED)
//   target_link_libraries(my_robot PRIVATE omniloc::omniloc)
//
// usage: omniloc_robot_example MODEL.safetensors MAP.safetensors PANORAMA...
#include <cstdio>
#include <exception>

#include "imaging/image.h"
#include "localization/localizer.h"

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s MODEL.safetensors MAP.safetensors PANORAMA...\n", argv[0]);
    return 2;
  }
  try {
    omniloc::Localizer localizer(argv[1], argv[2]);  // once, at start-up
    omniloc::Localization where;                      // reused: no allocation per image once warm
    for (int i = 3; i < argc; ++i) {
      const omniloc::Image panorama = omniloc::read_image(argv[i]);  // from the camera, in a real robot
      localizer.localize(panorama, where);
      std::printf("%s: %s (p=%.2f) at x=%.3f y=%.3f  [%.1f ms network, %.2f ms search]\n", argv[i],
                  where.room_name.c_str(), where.probability, where.x, where.y, where.network_ms, where.search_ms);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
