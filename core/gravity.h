// Local gravity for the site where the chamber stands.
#pragma once

namespace chambercal {

// Standard gravity [m/s^2], used only when the user gives no site.
inline constexpr double kStandardGravity = 9.80665;

// WGS84 normal gravity [m/s^2] at geodetic latitude `latitude_deg` and
// ellipsoidal height `height_m`: Somigliana's closed formula on the ellipsoid
// with the second-order free-air correction (NIMA TR8350.2, eq. 4-1 and 4-3).
double NormalGravity(double latitude_deg, double height_m);

}  // namespace chambercal
