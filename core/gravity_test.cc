#include "core/gravity.h"

#include <gtest/gtest.h>

namespace chambercal {
namespace {

// Reference values of WGS84 normal gravity on the ellipsoid (NIMA TR8350.2
// table 3.4: equator 9.7803253359, pole 9.8321849378 m/s^2).
TEST(Gravity, MatchesWgs84OnTheEllipsoid) {
  EXPECT_NEAR(NormalGravity(0, 0), 9.7803253359, 1e-9);
  EXPECT_NEAR(NormalGravity(90, 0), 9.8321849378, 1e-8);
  EXPECT_NEAR(NormalGravity(-90, 0), 9.8321849378, 1e-8);
}

// Free-air gradient is about -3.086e-6 s^-2 per metre.
TEST(Gravity, DecreasesWithHeight) {
  const double g0 = NormalGravity(45, 0);
  const double g1 = NormalGravity(45, 1000);
  EXPECT_NEAR((g1 - g0) / 1000, -3.086e-6, 0.01e-6);
}

}  // namespace
}  // namespace chambercal
