#include "fit/robust_loss.h"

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
