// Streaming reader for ArduPilot DataFlash logs (.bin), written from the
// published format (ArduPilot AP_Logger LogStructure.h; pymavlink's
// DFReader reads the same):
//
//   message   0xA3 0x95 <type id>, then the fields packed little-endian; its
//             whole length (header included) is given by the type's FMT
//   FMT (id 128, itself described by the first message of the file):
//             uint8 Type, uint8 Length, char[4] Name, char[16] Format,
//             char[64] Labels (comma separated, one per format char)
//   format    b int8, B uint8, h int16, H uint16, i int32, I uint32, q int64,
//   chars     Q uint64, f float, d double, n char[4], N char[16], Z char[64],
//             a int16[32], M uint8 (flight mode), c int16 * 0.01, C uint16 *
//             0.01, e int32 * 0.01, E uint32 * 0.01, L int32 * 1e-7 (degrees),
//             g float16 (skipped, not decoded)
//   FMTU      TimeUS, FmtType, UnitIds, MultIds: one unit and one multiplier
//             id per field of FmtType; UNIT (Id, Label) and MULT (Id, Mult)
//             give their meaning. Applied to the IMU fields when present.
//   PARM      TimeUS, Name, Value: INS_ACC_ID, INS_ACC2_ID, INS_ACC3_ID,
//             INS_GYR_ID, ... are the device ids of IMU instances 0, 1, 2.
//
// The reader decodes the IMU messages: TimeUS [us] (TimeMS [ms] in old
// logs), I (the instance; without it the instance is the name's digit, IMU
// 0, IMU2 1, IMU3 2), GyrX..GyrZ [rad/s], AccX..AccZ [m/s^2] and T
// [deg C] when present, each located by its label in the log's own FMT
// (versions order and size the fields differently). Other messages are
// skipped by their FMT length. It reads the file in chunks of
// DataflashReaderOptions::chunk_bytes: memory does not grow with the file.
//
// A damaged file (bytes where a message header should be, a message type
// before its FMT, an FMT whose length does not fit its format, an IMU
// format without the fields above) or a truncated one (the file ends inside
// a message) is an input error naming the byte offset. With stop_at_damage
// the stream ends there instead, the samples before it kept, and damage()
// says what and where.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/error.h"
#include "ingest/binary_log.h"
#include "ingest/log_reader.h"

namespace chambercal::ingest {

// True when `head` (the file's first bytes) is a DataFlash message header
// of the FMT type (every DataFlash log starts with the FMT of FMT).
bool HasDataflashMagic(std::string_view head);
// True when the file at `path` starts so (false when it cannot be read).
bool IsDataflashFile(const std::string& path);

// One decoded IMU message.
struct DataflashSample {
  int instance = 0;
  uint64_t time_us = 0;
  std::array<double, 3> accel{};  // [m/s^2]
  std::array<double, 3> gyro{};   // [rad/s]
  bool has_temp = false;          // the format has a T field
  double temp_c = 0;
  long long offset = 0;  // byte offset of the message in the file
};

struct DataflashReaderOptions {
  // Bytes read per chunk (at least 4 KiB).
  size_t chunk_bytes = size_t{1} << 20;
  // false: damage throws (kInput). true: the stream ends at the damage and
  // damage() holds the error.
  bool stop_at_damage = false;
  // >= 0: only this instance's samples are decoded and returned.
  int only_instance = -1;
};

// What the log says about the IMU fields (FMTU/UNIT/MULT): the unit labels
// of the accelerometer, gyroscope and temperature fields, empty when the
// log does not say.
struct DataflashImuUnits {
  std::string accel, gyro, temp;
};

class DataflashReader {
 public:
  // Opens the file and checks its first message. Throws kIo when the file
  // cannot be read, kInput when it is not a DataFlash log.
  DataflashReader(const std::string& path, const DataflashReaderOptions& options);
  ~DataflashReader();
  DataflashReader(const DataflashReader&) = delete;
  DataflashReader& operator=(const DataflashReader&) = delete;

  // The next IMU sample in file order; false at the end (or at the damage
  // with stop_at_damage). Throws kInput for damage otherwise.
  bool Next(DataflashSample* sample);

  const std::string& path() const;
  long long file_bytes() const;
  long long BytesConsumed() const;
  // Device ids of IMU instances 0..2 from the PARM messages read so far
  // (0: not logged): accelerometer, gyroscope.
  uint32_t accel_id(int instance) const;
  uint32_t gyro_id(int instance) const;
  // The units of the last IMU format read (FMTU/UNIT messages).
  const DataflashImuUnits& imu_units() const;
  // The damage that ended the stream (stop_at_damage), else empty.
  const std::optional<Error>& damage() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// One IMU instance, counted over the whole file.
struct DataflashInstance {
  int instance = 0;
  uint32_t accel_id = 0, gyro_id = 0;  // from PARM, 0 when not logged
  long long samples = 0;
  uint64_t first_time_us = 0, last_time_us = 0;
};

// What a whole pass over a file finds.
struct DataflashScan {
  std::vector<DataflashInstance> instances;  // sorted by instance
  std::optional<Error> damage;               // stop_at_damage: where the scan ended
};
// Reads the whole file and lists the IMU instances with their device ids
// and sample counts. Throws as DataflashReader::Next().
DataflashScan ScanDataflash(const std::string& path, const DataflashReaderOptions& options = {});

// The rows of one IMU instance (ColumnMapping::dataflash_imu) as LogReader
// batches: t = TimeUS * 1e-6 [s], temp_c (T), ax..az and gx..gz; damage
// and values that are not finite as BinaryRows says. Used by LogReader for
// a DataFlash file.
class DataflashRows : public BinaryRows {
 public:
  // Reads up to the instance's first sample (kInput when the file has
  // none) and fills `header`: the columns, accel_unit m/s^2 and gyro_unit
  // rad/s (or the units the log's FMTU/UNIT messages give them).
  DataflashRows(const std::string& path, const LogReaderOptions& options, LogHeader* header);
  ~DataflashRows() override;
  long long BytesConsumed() const override;

 private:
  bool NextSample(Sample* s) override;
  const std::optional<Error>& Damage() const override { return reader_.damage(); }
  static Sample ToSample(const DataflashSample& s);

  DataflashReader reader_;
};

}  // namespace chambercal::ingest
