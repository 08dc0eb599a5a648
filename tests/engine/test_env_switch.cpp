// env_switch (engine/env_switch.h): the fallback when unset or set to anything else, false for 0 / off / false,
// true for 1 / on / true.
#include <gtest/gtest.h>

#include <cstdlib>

#include "engine/env_switch.h"

namespace omniloc {
namespace {

constexpr const char* kName = "OMNILOC_TEST_ENV_SWITCH";

TEST(EnvSwitch, OffOnAndTheFallback) {
  unsetenv(kName);
  EXPECT_TRUE(env_switch(kName, true));
  EXPECT_FALSE(env_switch(kName, false));
  for (const char* off : {"0", "off", "false"}) {
    setenv(kName, off, 1);
    EXPECT_FALSE(env_switch(kName, true)) << off;
    EXPECT_FALSE(env_switch(kName, false)) << off;
  }
  for (const char* on : {"1", "on", "true"}) {
    setenv(kName, on, 1);
    EXPECT_TRUE(env_switch(kName, true)) << on;
    EXPECT_TRUE(env_switch(kName, false)) << on;
  }
  for (const char* other : {"", "yes", "2", "OFF"}) {
    setenv(kName, other, 1);
    EXPECT_TRUE(env_switch(kName, true)) << other;
    EXPECT_FALSE(env_switch(kName, false)) << other;
  }
  unsetenv(kName);
}

}  // namespace
}  // namespace omniloc
