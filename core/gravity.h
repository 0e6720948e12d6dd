// Local gravity for the site where the chamber stands.
#pragma once

namespace chambercal {

// Standard gravity [m/s^2], used only when the user gives no site.
inline constexpr double kStandardGravity = 9.80665;

// Bounds of local gravity anywhere a chamber can stand [m/s^2]: normal gravity
// runs from 9.780 (equator) to 9.832 (poles) at sea level and drops 3.1e-6 per
// metre of height; the bounds add room for local anomalies and reject a value in
// the wrong unit (g, ft/s^2) or a typo.
inline constexpr double kMinEarthGravity = 9.7;
inline constexpr double kMaxEarthGravity = 9.9;
inline bool IsEarthGravity(double g_mps2) {
  return g_mps2 > kMinEarthGravity && g_mps2 < kMaxEarthGravity;
}

// WGS84 normal gravity [m/s^2] at geodetic latitude `latitude_deg` and
// ellipsoidal height `height_m`: Somigliana's closed formula on the ellipsoid
// with the second-order free-air correction (NIMA TR8350.2, eq. 4-1 and 4-3).
double NormalGravity(double latitude_deg, double height_m);

}  // namespace chambercal
