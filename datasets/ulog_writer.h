// Writes PX4 ULog files (the format ingest/ulog_reader.h reads): the header,
// flag bits with appended-data offsets, formats, info, add-logged, data,
// dropout, sync and remove messages, byte by byte as the PX4 logger does.
// Used by the tests to write the cases they read, and by the simulator.
//
//   UlogWriter w(start_us);
//   w.Format(kUlogSensorAccelFormat);
//   w.AddLogged(0, 0, "sensor_accel");
//   w.Data(0, UlogImuPayload({...}));
//   std::string bytes = w.bytes();
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace chambercal {

// The formats of PX4's sensor_accel and sensor_gyro (v1.14; 48 bytes with a
// trailing 4-byte padding field that data messages leave out).
inline constexpr const char* kUlogSensorAccelFormat =
    "sensor_accel:uint64_t timestamp;uint64_t timestamp_sample;uint32_t device_id;float x;"
    "float y;float z;float temperature;uint32_t error_count;uint8_t[3] clip_counter;"
    "uint8_t samples;uint8_t[4] _padding0;";
inline constexpr const char* kUlogSensorGyroFormat =
    "sensor_gyro:uint64_t timestamp;uint64_t timestamp_sample;uint32_t device_id;float x;"
    "float y;float z;float temperature;uint32_t error_count;uint8_t[3] clip_counter;"
    "uint8_t samples;uint8_t[4] _padding0;";

// PX4's sensor_combined (v1.14, 48 bytes).
inline constexpr const char* kUlogSensorCombinedFormat =
    "sensor_combined:uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;"
    "int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;"
    "uint32_t accelerometer_integral_dt;uint8_t accelerometer_clipping;uint8_t gyro_clipping;"
    "uint8_t accel_calibration_count;uint8_t gyro_calibration_count;";

// One sensor_accel / sensor_gyro sample.
struct UlogImuSample {
  uint64_t timestamp_us = 0, timestamp_sample_us = 0;
  uint32_t device_id = 0;
  float x = 0, y = 0, z = 0, temperature = 0;
};
// Its data bytes in the formats above (the trailing padding left out).
std::string UlogImuPayload(const UlogImuSample& s);

// A sensor_combined sample's data bytes (the format above).
std::string UlogCombinedPayload(uint64_t timestamp_us, const float accel[3], const float gyro[3]);

class UlogWriter {
 public:
  // The 16-byte header (version 1) and, with `flag_bits`, the flag bits
  // message (no flags set: SetAppended sets them).
  explicit UlogWriter(uint64_t start_us = 0, bool flag_bits = true);

  void Format(std::string_view text);  // "name:type field;..."
  // An info message: `key` is "type name" ("char[3] sys_name").
  void Info(std::string_view key, std::string_view value);
  void Parameter(std::string_view key, std::string_view value);
  void AddLogged(uint16_t msg_id, uint8_t multi_id, std::string_view name);
  void Remove(uint16_t msg_id);
  void Data(uint16_t msg_id, std::string_view fields);
  void Dropout(uint16_t duration_ms);
  void Sync();
  void Logged(uint8_t level, uint64_t timestamp_us, std::string_view text);
  // Any message (for damaged files).
  void Message(char type, std::string_view payload);
  // Marks the data from here on as appended part `slot` (0..2): sets the
  // DATA_APPENDED flag and the slot's offset to `offset` (default: the
  // current size). Needs the flag bits message.
  void SetAppended(int slot, long long offset = -1);

  size_t size() const { return bytes_.size(); }
  const std::string& bytes() const { return bytes_; }
  std::string& mutable_bytes() { return bytes_; }

 private:
  std::string bytes_;
  long long flag_bits_at_ = -1;  // offset of the flag bits payload
};

// Writes `bytes` to `path` (throws chambercal::Error kIo on failure).
void WriteUlogFile(const std::string& path, const std::string& bytes);

}  // namespace chambercal
