// UlogWriter (ulog_writer.h).
#include "datasets/ulog_writer.h"

#include <cstring>
#include <fstream>

#include "core/error.h"
#include "datasets/put_le.h"

namespace chambercal {
std::string UlogImuPayload(const UlogImuSample& s) {
  std::string d;
  PutLe<uint64_t>(&d, s.timestamp_us);
  PutLe<uint64_t>(&d, s.timestamp_sample_us);
  PutLe<uint32_t>(&d, s.device_id);
  for (float v : {s.x, s.y, s.z, s.temperature}) PutLe<float>(&d, v);
  PutLe<uint32_t>(&d, 0);  // error_count
  d.append(3, '\0');       // clip_counter
  PutLe<uint8_t>(&d, 1);   // samples
  return d;                // 44 bytes: the trailing _padding0[4] is not written
}

std::string UlogCombinedPayload(uint64_t timestamp_us, const float accel[3], const float gyro[3]) {
  std::string d;
  PutLe<uint64_t>(&d, timestamp_us);
  for (int i = 0; i < 3; ++i) PutLe<float>(&d, gyro[i]);
  PutLe<uint32_t>(&d, 4000);  // gyro_integral_dt
  PutLe<int32_t>(&d, 0);      // accelerometer_timestamp_relative
  for (int i = 0; i < 3; ++i) PutLe<float>(&d, accel[i]);
  PutLe<uint32_t>(&d, 4000);  // accelerometer_integral_dt
  d.append(4, '\0');          // clipping flags, calibration counts
  return d;
}

UlogWriter::UlogWriter(uint64_t start_us, bool flag_bits) {
  bytes_.assign("ULog\x01\x12\x35", 7);
  PutLe<uint8_t>(&bytes_, 1);
  PutLe<uint64_t>(&bytes_, start_us);
  if (flag_bits) {
    flag_bits_at_ = static_cast<long long>(bytes_.size()) + 3;
    Message('B', std::string(40, '\0'));
  }
}

void UlogWriter::Message(char type, std::string_view payload) {
  PutLe<uint16_t>(&bytes_, static_cast<uint16_t>(payload.size()));
  bytes_.push_back(type);
  bytes_.append(payload);
}

void UlogWriter::Format(std::string_view text) { Message('F', text); }

void UlogWriter::Info(std::string_view key, std::string_view value) {
  std::string p(1, static_cast<char>(key.size()));
  p.append(key).append(value);
  Message('I', p);
}

void UlogWriter::Parameter(std::string_view key, std::string_view value) {
  std::string p(1, static_cast<char>(key.size()));
  p.append(key).append(value);
  Message('P', p);
}

void UlogWriter::AddLogged(uint16_t msg_id, uint8_t multi_id, std::string_view name) {
  std::string p;
  PutLe<uint8_t>(&p, multi_id);
  PutLe<uint16_t>(&p, msg_id);
  p.append(name);
  Message('A', p);
}

void UlogWriter::Remove(uint16_t msg_id) {
  std::string p;
  PutLe<uint16_t>(&p, msg_id);
  Message('R', p);
}

void UlogWriter::Data(uint16_t msg_id, std::string_view fields) {
  std::string p;
  PutLe<uint16_t>(&p, msg_id);
  p.append(fields);
  Message('D', p);
}

void UlogWriter::Dropout(uint16_t duration_ms) {
  std::string p;
  PutLe<uint16_t>(&p, duration_ms);
  Message('O', p);
}

void UlogWriter::Sync() { Message('S', std::string("\x2F\x73\x13\x20\x25\x0C\xBB\x12", 8)); }

void UlogWriter::Logged(uint8_t level, uint64_t timestamp_us, std::string_view text) {
  std::string p;
  PutLe<uint8_t>(&p, level);
  PutLe<uint64_t>(&p, timestamp_us);
  p.append(text);
  Message('L', p);
}

void UlogWriter::SetAppended(int slot, long long offset) {
  if (flag_bits_at_ < 0 || slot < 0 || slot > 2) {
    throw Error(ErrorKind::kInternal, "UlogWriter::SetAppended without flag bits or bad slot");
  }
  const uint64_t at = offset < 0 ? bytes_.size() : static_cast<uint64_t>(offset);
  const size_t base = static_cast<size_t>(flag_bits_at_);
  bytes_[base + 8] = static_cast<char>(bytes_[base + 8] | 1);  // incompat[0]: DATA_APPENDED
  std::memcpy(&bytes_[base + 16 + 8 * static_cast<size_t>(slot)], &at, 8);
}

void WriteUlogFile(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out.flush()) throw Error(ErrorKind::kIo, "cannot write " + path);
}

}  // namespace chambercal
