#include "fit/fit_stage.h"

#include <gtest/gtest.h>

namespace chambercal {
namespace {

TEST(FitStage, NoiseSampleCovarianceAddsQuantisation) {
  const Eigen::Matrix3d c = NoiseSampleCovariance(Eigen::Vector3d::Constant(0.01),
                                                  Eigen::Vector3d::Constant(20), 100, 1.0);
  EXPECT_NEAR(c(0, 0), 4.0 + 1.0 / 12, 1e-12);
  EXPECT_EQ(c(0, 1), 0);
}

}  // namespace
}  // namespace chambercal
