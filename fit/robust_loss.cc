#include "fit/robust_loss.h"

#include <algorithm>
#include <cmath>

namespace chambercal {

double RobustWeight(const RobustLossOptions& options, double rho) {
  const double c = options.scale_sigma;
  rho = std::abs(rho);
  switch (options.type) {
    case RobustLossOptions::Type::kNone:
      return 1.0;
    case RobustLossOptions::Type::kHuber:
      return rho <= c ? 1.0 : c / rho;
    case RobustLossOptions::Type::kCauchy:
      return 1.0 / (1.0 + (rho / c) * (rho / c));
  }
  return 1.0;
}

double ResidualScale(const RobustLossOptions& options, std::vector<double> rho, int components) {
  if (!options.estimate_scale || rho.size() < 5) return 1.0;
  // sqrt(median of chi-square(d) / d).
  static constexpr double kMedianRho[] = {0.0, 0.674490, 0.832555, 0.888113};
  const double ref = components >= 1 && components <= 3 ? kMedianRho[components] : 1.0;
  const size_t mid = rho.size() / 2;
  std::nth_element(rho.begin(), rho.begin() + static_cast<std::ptrdiff_t>(mid), rho.end());
  double median = rho[mid];
  if (rho.size() % 2 == 0) {
    median = 0.5 * (median +
                    *std::max_element(rho.begin(), rho.begin() + static_cast<std::ptrdiff_t>(mid)));
  }
  return std::max(1.0, median / ref);
}

const char* RobustLossName(RobustLossOptions::Type type) {
  switch (type) {
    case RobustLossOptions::Type::kNone:
      return "none";
    case RobustLossOptions::Type::kHuber:
      return "huber";
    case RobustLossOptions::Type::kCauchy:
      return "cauchy";
  }
  return "none";
}

bool ParseRobustLossName(const std::string& name, RobustLossOptions::Type* type) {
  if (name == "none") {
    *type = RobustLossOptions::Type::kNone;
  } else if (name == "huber") {
    *type = RobustLossOptions::Type::kHuber;
  } else if (name == "cauchy") {
    *type = RobustLossOptions::Type::kCauchy;
  } else {
    return false;
  }
  return true;
}

}  // namespace chambercal
