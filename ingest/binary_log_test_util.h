// Test helper for the binary log readers: the plateaus of a ULog or
// DataFlash log against those of the same sweep as CSV.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "core/artifacts.h"

namespace chambercal::ingest::testing {

// The same samples as floats (the binary log) and as doubles (the CSV) give
// the same plateaus to float precision: |x_float - x| <= 2^-24 |x|, so a
// pose mean moves by at most 2^-24 mean|x| <= 2^-24 (|mean| + sd)
// (Cauchy-Schwarz), whatever the noise; the segmentation sees the same
// samples to that precision and must find the same runs. Times are whole
// microseconds in the binary log, the shortest decimal in the CSV.
inline void ExpectSamePlateausToFloat(const PlateausArtifact& binary, const PlateausArtifact& csv) {
  EXPECT_EQ(binary.summary.rows_read, csv.summary.rows_read);
  EXPECT_EQ(binary.summary.rows_used, csv.summary.rows_used);
  ASSERT_EQ(binary.plateaus.size(), csv.plateaus.size());
  constexpr double kFloat = 0x1p-24;
  for (size_t p = 0; p < binary.plateaus.size(); ++p) {
    ASSERT_EQ(binary.plateaus[p].poses.size(), csv.plateaus[p].poses.size());
    for (size_t k = 0; k < binary.plateaus[p].poses.size(); ++k) {
      const PoseStats& a = binary.plateaus[p].poses[k];
      const PoseStats& b = csv.plateaus[p].poses[k];
      ASSERT_EQ(a.pose, b.pose);
      ASSERT_EQ(a.n_samples, b.n_samples);
      EXPECT_NEAR(a.t_start_s, b.t_start_s, 1e-9);
      EXPECT_NEAR(a.temp_c, b.temp_c, kFloat * (std::abs(b.temp_c) + 1));
      for (int s = 0; s < 2; ++s) {
        for (int i = 0; i < 3; ++i) {
          const double sd = std::sqrt(b.cov[s](i, i));
          EXPECT_NEAR(a.mean[s][i], b.mean[s][i], kFloat * (std::abs(b.mean[s][i]) + sd) + 1e-15);
        }
      }
    }
  }
}

}  // namespace chambercal::ingest::testing
