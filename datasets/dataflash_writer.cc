// DataflashWriter (dataflash_writer.h).
#include "datasets/dataflash_writer.h"

#include "core/error.h"
#include "datasets/put_le.h"

namespace chambercal {
namespace {

constexpr uint8_t kFmtId = 128;

size_t FormatBytes(std::string_view format) {
  size_t n = 0;
  for (char c : format) {
    const std::string_view one = "bBM", two = "hHcC", four = "iIfeELn", eight = "dqQ";
    if (one.find(c) != std::string_view::npos) {
      n += 1;
    } else if (two.find(c) != std::string_view::npos) {
      n += 2;
    } else if (four.find(c) != std::string_view::npos) {
      n += 4;
    } else if (eight.find(c) != std::string_view::npos) {
      n += 8;
    } else if (c == 'N') {
      n += 16;
    } else if (c == 'Z' || c == 'a') {
      n += 64;
    } else {
      throw Error(ErrorKind::kInternal, std::string("DataflashWriter: format char '") + c + "'");
    }
  }
  return n;
}

}  // namespace

std::string FixedField(std::string_view text, size_t n) {
  std::string out(text.substr(0, n));
  out.resize(n, '\0');
  return out;
}

std::string DataflashImuFields(const DataflashImuSample& s) {
  std::string d;
  PutLe<uint64_t>(&d, s.time_us);
  PutLe<uint8_t>(&d, s.instance);
  for (float v : s.gyro) PutLe<float>(&d, v);
  for (float v : s.accel) PutLe<float>(&d, v);
  PutLe<uint32_t>(&d, 0);  // EG: gyro error count
  PutLe<uint32_t>(&d, 0);  // EA
  PutLe<float>(&d, s.temp_c);
  PutLe<uint8_t>(&d, 1);     // GH: gyro healthy
  PutLe<uint8_t>(&d, 1);     // AH
  PutLe<uint16_t>(&d, 400);  // GHz: gyro rate
  PutLe<uint16_t>(&d, 400);  // AHz
  return d;
}

std::string DataflashParmFields(uint64_t time_us, std::string_view name, float value) {
  std::string d;
  PutLe<uint64_t>(&d, time_us);
  d += FixedField(name, 16);
  PutLe<float>(&d, value);
  PutLe<float>(&d, value);
  return d;
}

DataflashWriter::DataflashWriter() {
  Format(kFmtId, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns");
}

void DataflashWriter::Format(uint8_t id, std::string_view name, std::string_view format,
                             std::string_view labels) {
  std::string d;
  PutLe<uint8_t>(&d, id);
  PutLe<uint8_t>(&d, static_cast<uint8_t>(3 + FormatBytes(format)));
  d += FixedField(name, 4);
  d += FixedField(format, 16);
  d += FixedField(labels, 64);
  Message(kFmtId, d);
}

void DataflashWriter::Message(uint8_t id, std::string_view fields) {
  bytes_.push_back(static_cast<char>(0xA3));
  bytes_.push_back(static_cast<char>(0x95));
  bytes_.push_back(static_cast<char>(id));
  bytes_.append(fields);
}

}  // namespace chambercal
