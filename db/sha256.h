// SHA-256 (FIPS 180-4), the content hash of the files a calibration record
// names (model.json): two records with the same hash carry the same bytes.
#pragma once

#include <string>
#include <string_view>

namespace chambercal::db {

// Lower-case hex digest (64 characters) of `bytes`.
std::string Sha256Hex(std::string_view bytes);

}  // namespace chambercal::db
