// The automatic mirror-circle estimate (imaging/unwrap.h) on the synthetic renderer's omni images, whose true
// geometry is known: three lighting conditions, three camera geometries, sensor noise, a lighter ring inside
// the camera's reflection and a nearly uniform floor just outside it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "imaging/unwrap.h"
#include "localization/synth/lighting.h"
#include "localization/synth/render.h"

namespace omniloc::synth {
namespace {

TEST(UnwrapSynth, MirrorCircleEstimateMatchesTheRenderer) {
  const Building building = make_freiburg_like_building(3);
  const PanoramaCamera panorama_camera;
  const OmniCamera cameras[] = {
      OmniCamera{},  // the default 480 x 480 camera of omniloc synth
      OmniCamera{.width = 640, .height = 480, .center_x = 318.7, .center_y = 241.2, .inner_radius = 60,
                 .outer_radius = 228},
      OmniCamera{.width = 360, .height = 340, .center_x = 181.3, .center_y = 168.6, .inner_radius = 35,
                 .outer_radius = 160},
  };
  // What the renderer draws (render.cpp, docs/synthetic_building.md): the mirror's content up to the outer
  // radius, then one pixel fading to the housing, so the disc's half-level edge lies at outer + 0.5; inside, the
  // camera's dark reflection covers every pixel centre closer than inner_radius to the centre and the panorama
  // starts there, so the reflection's half-level edge is camera.json's inner_radius itself.
  // Measured over the 18 images below: centre within 0.02 px, outer radius - (outer + 0.5) within 0.01 px,
  // inner radius - inner_radius within 0.07 px (with the reflection drawn to 0.92 x inner_radius, as before,
  // the inner estimate sat 2.8-4.8 px inside camera.json's value). 0.25 px is about 4x the worst measured, a
  // quarter of a pixel (the unwrap then samples the panorama's bottom row within a fifth of a row of where the
  // renderer put it) and far below the 2.8 px of the old offset, so it fails on any such bias.
  const double poses[][3] = {{-1.5, 3.0, 1.0}, {-4.0, 1.5, 0.3}};
  for (Condition condition : {Condition::Cloudy, Condition::Night, Condition::Sunny}) {
    const LightingModel lighting = lighting_for(condition);
    const Renderer renderer(building, lighting, panorama_camera, 3);
    for (const auto& pose : poses) {
      const Image panorama = renderer.render(pose[0], pose[1], pose[2]);
      for (const OmniCamera& camera : cameras) {
        const Image omni = panorama_to_omni(panorama, camera, 5, lighting.noise_sigma);
        const MirrorCircle m = estimate_mirror_circle(omni);
        char where_text[96];
        std::snprintf(where_text, sizeof where_text, "%s pose (%.1f, %.1f) camera %dx%d", condition_name(condition),
                      pose[0], pose[1], camera.width, camera.height);
        const std::string where = where_text;
        const OmniCameraGeometry recorded = geometry_of(camera, panorama_camera.width);  // camera.json's values
        std::printf("%s: centre %+.3f %+.3f, outer %+.3f, inner %+.3f (estimate - camera.json)\n", where.c_str(),
                    m.center_x - recorded.center_x, m.center_y - recorded.center_y,
                    m.outer_radius - recorded.outer_radius, m.inner_radius - recorded.inner_radius);
        EXPECT_NEAR(m.center_x, recorded.center_x, 0.25) << where;
        EXPECT_NEAR(m.center_y, recorded.center_y, 0.25) << where;
        EXPECT_NEAR(m.outer_radius, recorded.outer_radius + 0.5, 0.25) << where;
        EXPECT_TRUE(m.inner_from_blob) << where;
        EXPECT_NEAR(m.inner_radius, recorded.inner_radius, 0.25) << where;
      }
    }
  }
}

}  // namespace
}  // namespace omniloc::synth
