// Streaming reader for PX4 ULog files (.ulg), written from the published
// format (PX4 user guide, "ULog File Format"):
//
//   header    16 bytes: magic 'U' 'L' 'o' 'g' 0x01 0x12 0x35, version (0 or
//             1), uint64 start timestamp [us]
//   messages  uint16 msg_size (payload bytes), uint8 msg_type, payload:
//     'B' flag bits (first message only): compat[8], incompat[8], uint64
//         appended_offsets[3]; incompat[0] bit 0 = data appended, any other
//         incompat bit: the file cannot be read
//     'F' format "name:type field;type field;..." (types int8_t..uint64_t,
//         float, double, bool, char, or another format's name: nested; an
//         array is "type[N] field"; _padding* fields are skipped, and a
//         trailing one is not written in 'D' messages)
//     'I' info, 'M' multi info, 'P' parameter, 'Q' default parameter
//     'A' add logged message: uint8 multi_id, uint16 msg_id, name
//     'R' remove logged message: uint16 msg_id
//     'D' data: uint16 msg_id, the fields packed little-endian
//     'O' dropout: uint16 duration [ms];  'S' sync: 8 magic bytes
//     'L' logged string, 'C' tagged logged string
//   appended data: each non-zero appended offset starts a further part of
//   the file; a message cut short by the end of the part before it (the
//   logger stopped there) is left out.
//
// The reader decodes the IMU topics sensor_accel, sensor_gyro (x, y, z in
// m/s^2 or rad/s, temperature [deg C], device_id, timestamp and
// timestamp_sample [us]) and sensor_combined (accelerometer_m_s2,
// gyro_rad), every instance (multi_id); other topics are checked for their
// size and skipped. It reads the file in chunks of UlogReaderOptions::
// chunk_bytes and holds at most one chunk (or one message, when larger):
// memory does not grow with the file.
//
// A damaged file (an unknown message type, a message whose size does not
// fit its type or format, data for a message id never added, a bad sync
// magic) or a truncated one (the file ends inside a message) is an input
// error naming the byte offset of the message. With stop_at_damage the
// stream ends there instead, the samples before it kept, and damage() says
// what and where.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/error.h"
#include "ingest/binary_log.h"
#include "ingest/log_reader.h"

namespace chambercal::ingest {

inline constexpr size_t kUlogHeaderBytes = 16;
// True when `head` (the file's first bytes) starts with the ULog magic.
bool HasUlogMagic(std::string_view head);
// True when the file at `path` starts with the ULog magic (false when it
// cannot be read: the caller's reader reports that).
bool IsUlogFile(const std::string& path);

// Text of a topic: "sensor_accel", "sensor_gyro", "sensor_combined".
const char* UlogTopicName(UlogTopic topic);

// One decoded IMU sample.
struct UlogSample {
  UlogTopic topic = UlogTopic::kAccel;
  int multi_id = 0;
  uint64_t timestamp_us = 0;  // the message's timestamp field
  // timestamp_sample when the format has it (the time the sensor sampled),
  // else timestamp.
  uint64_t sample_us = 0;
  // sensor_accel: xyz [m/s^2]; sensor_gyro: xyz [rad/s]; sensor_combined:
  // accelerometer_m_s2 here and gyro_rad in gyro.
  std::array<double, 3> xyz{};
  std::array<double, 3> gyro{};
  bool has_temp = false;  // the format has a temperature field
  double temp_c = 0;
  uint32_t device_id = 0;  // 0 when the format has none
  long long offset = 0;    // byte offset of the message in the file
};

struct UlogReaderOptions {
  // Bytes read per chunk (at least 4 KiB; a larger message grows the buffer
  // to its size, at most 64 KiB).
  size_t chunk_bytes = size_t{1} << 20;
  // false: damage throws (kInput). true: the stream ends at the damage and
  // damage() holds the error.
  bool stop_at_damage = false;
  // When set, only this topic instance's samples are decoded and returned
  // (the other messages are checked as ever).
  std::optional<UlogSelection> only;
};

// One logged instance of an IMU topic, counted over the whole file.
struct UlogInstance {
  UlogTopic topic = UlogTopic::kAccel;
  int multi_id = 0;
  uint32_t device_id = 0;  // of the first sample
  long long samples = 0;
  uint64_t first_timestamp_us = 0, last_timestamp_us = 0;
};

class UlogReader {
 public:
  // Opens the file and reads the header and the flag bits. Throws kIo when
  // the file cannot be read, kInput when it is not a ULog file.
  UlogReader(const std::string& path, const UlogReaderOptions& options);
  ~UlogReader();
  UlogReader(const UlogReader&) = delete;
  UlogReader& operator=(const UlogReader&) = delete;

  // The next IMU sample in file order; false at the end (or at the damage
  // with stop_at_damage). Throws kInput for damage otherwise.
  bool Next(UlogSample* sample);

  const std::string& path() const;
  long long file_bytes() const;
  long long BytesConsumed() const;
  int version() const;
  // 'I' info messages read so far whose value is text or an integer (key
  // without its type: "sys_name", "ver_hw", ...).
  const std::map<std::string, std::string>& info() const;
  // Dropouts ('O') read so far and their total duration [ms].
  long long dropouts() const;
  long long dropout_ms() const;
  // Parts of appended data entered so far, and messages left out because
  // the end of a part cut them short.
  int appended_parts() const;
  long long cut_messages() const;
  // The damage that ended the stream (stop_at_damage), else empty.
  const std::optional<Error>& damage() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// What a whole pass over a file finds.
struct UlogScan {
  std::vector<UlogInstance> instances;  // sorted by topic, then multi_id
  std::map<std::string, std::string> info;
  long long dropouts = 0, dropout_ms = 0;
  int appended_parts = 0;
  long long cut_messages = 0;
  std::optional<Error> damage;  // stop_at_damage: where the scan ended
};
// Reads the whole file and lists the IMU instances with their device ids and
// sample counts. Throws as UlogReader::Next().
UlogScan ScanUlog(const std::string& path, const UlogReaderOptions& options = {});

// The rows of one topic instance (UlogSelection) as LogReader batches: t =
// time_us * 1e-6 [s] (timestamp_sample when the format has it, else
// timestamp), temp_c, and ax..az (sensor_accel), gx..gz (sensor_gyro) or
// all six (sensor_combined, no temperature); damage and values that are
// not finite as BinaryRows says (the damage listed when
// UlogSelection::report_damage). Used by LogReader for a ULog file.
class UlogRows : public BinaryRows {
 public:
  // Reads up to the instance's first sample (kInput when the file has
  // none) and fills `header`: the columns, metadata ulog_<key> of the info
  // messages, accel_unit m/s^2 and gyro_unit rad/s.
  UlogRows(const std::string& path, const LogReaderOptions& options, LogHeader* header);
  ~UlogRows() override;
  long long BytesConsumed() const override;

 private:
  bool NextSample(Sample* s) override;
  const std::optional<Error>& Damage() const override { return reader_.damage(); }
  static Sample ToSample(const UlogSample& s);

  UlogReader reader_;
  UlogSelection select_;
};

}  // namespace chambercal::ingest
