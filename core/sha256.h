// SHA-256 (FIPS 180-4), the content hash of files the pipeline names by
// content: the model.json of a calibration record (db/), the sensor profile
// a report was made with (core/profile.h). Equal hashes mean equal bytes.
#pragma once

#include <string>
#include <string_view>

namespace chambercal {

// Lower-case hex digest (64 characters) of `bytes`.
std::string Sha256Hex(std::string_view bytes);

}  // namespace chambercal
