// Writes ArduPilot DataFlash logs (the format ingest/dataflash_reader.h
// reads): the FMT of FMT first, then FMT, PARM, IMU and any other messages,
// byte by byte as ArduPilot's logger does. Used by the tests to write the
// cases they read, and by the simulator.
//
//   DataflashWriter w;
//   w.Format(kDataflashImuId, "IMU", kDataflashImuFormat, kDataflashImuLabels);
//   w.Message(kDataflashImuId, DataflashImuFields({...}));
//   std::string bytes = w.bytes();
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>

namespace chambercal {

// ArduPilot's IMU message (4.x, one message type for every instance I).
inline constexpr const char* kDataflashImuFormat = "QBffffffIIfBBHH";
inline constexpr const char* kDataflashImuLabels =
    "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz";
// ArduPilot's PARM message (4.x: with the default value).
inline constexpr const char* kDataflashParmFormat = "QNff";
inline constexpr const char* kDataflashParmLabels = "TimeUS,Name,Value,Default";
// The type ids ArduPilot gives them (any id but 128 would do).
inline constexpr uint8_t kDataflashParmId = 64;
inline constexpr uint8_t kDataflashImuId = 172;

// One IMU sample.
struct DataflashImuSample {
  uint64_t time_us = 0;
  uint8_t instance = 0;
  std::array<float, 3> gyro{}, accel{};  // [rad/s], [m/s^2]
  float temp_c = 0;
};
// Its fields in kDataflashImuFormat.
std::string DataflashImuFields(const DataflashImuSample& s);
// A PARM message's fields in kDataflashParmFormat (default = value).
std::string DataflashParmFields(uint64_t time_us, std::string_view name, float value);

class DataflashWriter {
 public:
  // Starts with the FMT of FMT.
  DataflashWriter();

  // The FMT of type `id`: its length from the format chars (n 4, N 16, Z 64
  // and a 64 bytes). Throws kInternal for a format char it does not know.
  void Format(uint8_t id, std::string_view name, std::string_view format, std::string_view labels);
  // A message: the head bytes, `id` and the fields.
  void Message(uint8_t id, std::string_view fields);

  size_t size() const { return bytes_.size(); }
  const std::string& bytes() const { return bytes_; }
  std::string& mutable_bytes() { return bytes_; }

 private:
  std::string bytes_;
};

// `text` in a fixed char[n] field (cut or NUL-padded).
std::string FixedField(std::string_view text, size_t n);

}  // namespace chambercal
