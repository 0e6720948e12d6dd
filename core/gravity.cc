#include "core/gravity.h"

#include <cmath>

namespace chambercal {

double NormalGravity(double latitude_deg, double height_m) {
  // WGS84 constants (NIMA TR8350.2, tables 3.1-3.3).
  constexpr double kA = 6378137.0;                 // semi-major axis [m]
  constexpr double kF = 1.0 / 298.257223563;       // flattening
  constexpr double kGammaE = 9.7803253359;         // normal gravity at the equator [m/s^2]
  constexpr double kK = 0.00193185265241;          // Somigliana's constant
  constexpr double kE2 = 6.69437999013e-3;         // first eccentricity squared
  constexpr double kM = 0.00344978650684;          // omega^2 a^2 b / GM
  constexpr double kPi = 3.14159265358979323846;
  const double s2 = std::pow(std::sin(latitude_deg * kPi / 180.0), 2);
  const double gamma0 = kGammaE * (1 + kK * s2) / std::sqrt(1 - kE2 * s2);
  const double h = height_m;
  return gamma0 * (1 - 2 / kA * (1 + kF + kM - 2 * kF * s2) * h + 3 / (kA * kA) * h * h);
}

}  // namespace chambercal
