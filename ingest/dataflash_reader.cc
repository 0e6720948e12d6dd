// DataflashReader, ScanDataflash and DataflashRows (dataflash_reader.h).
#include "ingest/dataflash_reader.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <utility>

#include "core/text_util.h"

namespace chambercal::ingest {
namespace {

constexpr unsigned char kHead[2] = {0xA3, 0x95};
constexpr unsigned char kFmtId = 128;
constexpr size_t kMsgHeader = 3;  // head bytes, type id
constexpr size_t kMinChunk = 4096;
// The FMT message: header, Type, Length, Name[4], Format[16], Labels[64].
constexpr uint8_t kFmtBytes = 89;
constexpr int kNameAt = 5, kFormatAt = 9, kLabelsAt = 25;

// Bytes of a format char, 0 for one this reader does not know.
int CharBytes(char c) {
  switch (c) {
    case 'b':
    case 'B':
    case 'M':
      return 1;
    case 'h':
    case 'H':
    case 'c':
    case 'C':
    case 'g':
      return 2;
    case 'i':
    case 'I':
    case 'f':
    case 'e':
    case 'E':
    case 'L':
    case 'n':
      return 4;
    case 'd':
    case 'q':
    case 'Q':
      return 8;
    case 'N':
      return 16;
    case 'Z':
    case 'a':
      return 64;
    default:
      return 0;
  }
}

bool Numeric(char c) {
  return CharBytes(c) > 0 && std::string_view("nNZag").find(c) == std::string_view::npos;
}
bool Text(char c) { return c == 'n' || c == 'N' || c == 'Z'; }

// A field of a message type: where it lies and how it decodes (the FMTU
// multiplier in mult).
struct Slot {
  int offset = -1;  // from the message start (header included); -1: absent
  char type = 0;
  double mult = 1;
  bool present() const { return offset >= 0; }
};

// A numeric field's value, with the format char's scaling.
double Decode(const char* msg, const Slot& s) {
  const char* p = msg + s.offset;
  double v = 0;
  switch (s.type) {
    case 'b':
      v = LoadLe<int8_t>(p);
      break;
    case 'B':
    case 'M':
      v = LoadLe<uint8_t>(p);
      break;
    case 'h':
      v = LoadLe<int16_t>(p);
      break;
    case 'H':
      v = LoadLe<uint16_t>(p);
      break;
    case 'c':
      v = LoadLe<int16_t>(p) * 0.01;
      break;
    case 'C':
      v = LoadLe<uint16_t>(p) * 0.01;
      break;
    case 'i':
      v = LoadLe<int32_t>(p);
      break;
    case 'I':
      v = LoadLe<uint32_t>(p);
      break;
    case 'e':
      v = LoadLe<int32_t>(p) * 0.01;
      break;
    case 'E':
      v = LoadLe<uint32_t>(p) * 0.01;
      break;
    case 'L':
      v = LoadLe<int32_t>(p) * 1e-7;
      break;
    case 'f':
      v = LoadLe<float>(p);
      break;
    case 'd':
      v = LoadLe<double>(p);
      break;
    case 'q':
      v = static_cast<double>(LoadLe<int64_t>(p));
      break;
    case 'Q':
      v = static_cast<double>(LoadLe<uint64_t>(p));
      break;
    default:
      break;
  }
  return v * s.mult;
}

// An integer time field exactly (Q and q as 64 bits).
uint64_t DecodeTime(const char* msg, const Slot& s) {
  if (s.type == 'Q' || s.type == 'q') return LoadLe<uint64_t>(msg + s.offset);
  return static_cast<uint64_t>(std::max(0.0, Decode(msg, s)));
}

// A text field up to its first NUL.
std::string DecodeText(const char* msg, const Slot& s) {
  const std::string_view field(msg + s.offset, static_cast<size_t>(CharBytes(s.type)));
  return std::string(field.substr(0, field.find('\0')));
}

std::string FixedText(const char* p, size_t n) {
  const std::string_view field(p, n);
  return std::string(field.substr(0, field.find('\0')));
}

enum class Kind : uint8_t { kOther, kFmt, kImu, kParm, kFmtu, kUnit, kMult };

struct ImuSlots {
  Slot time, instance, temp;
  double time_scale = 1;  // to microseconds (1000 for TimeMS)
  int name_instance = 0;  // without I: IMU 0, IMU2 1, ...
  std::array<Slot, 3> gyr, acc;
};

// A message type as its FMT defines it.
struct MessageType {
  bool defined = false;
  uint8_t length = 0;  // whole message, header included
  Kind kind = Kind::kOther;
  std::string name, format;
  std::vector<std::string> labels;
  std::vector<int> offsets;  // of each field (when every format char is known)
  ImuSlots imu;              // kImu
  std::array<Slot, 3>
      slots;  // PARM Name, Value; FMTU FmtType, UnitIds, MultIds; UNIT/MULT Id, value
};

Slot SlotOf(const MessageType& t, std::string_view label) {
  Slot s;
  for (size_t k = 0; k < t.labels.size() && k < t.offsets.size(); ++k) {
    if (t.labels[k] == label) {
      s.offset = t.offsets[k];
      s.type = t.format[k];
      break;
    }
  }
  return s;
}

// "IMU" 0, "IMU2".."IMU9" 1..8, -1 for another name.
int ImuNameInstance(const std::string& name) {
  if (name == "IMU") return 0;
  if (name.size() == 4 && name.rfind("IMU", 0) == 0 && name[3] >= '2' && name[3] <= '9') {
    return name[3] - '1';
  }
  return -1;
}

std::string Hex(const unsigned char* p, size_t n) {
  std::string out;
  char b[4];
  for (size_t i = 0; i < n; ++i) {
    std::snprintf(b, sizeof(b), "%s%02X", i ? " " : "", p[i]);
    out += b;
  }
  return out;
}

}  // namespace

bool HasDataflashMagic(std::string_view head) {
  return head.size() >= kMsgHeader && static_cast<unsigned char>(head[0]) == kHead[0] &&
         static_cast<unsigned char>(head[1]) == kHead[1] &&
         static_cast<unsigned char>(head[2]) == kFmtId;
}

bool IsDataflashFile(const std::string& path) {
  const char magic[] = {static_cast<char>(kHead[0]), static_cast<char>(kHead[1]),
                        static_cast<char>(kFmtId)};
  return FileStartsWith(path, {magic, sizeof(magic)});
}

// ---------------------------------------------------------------- reader
struct DataflashReader::Impl {
  Impl(const std::string& p, const DataflashReaderOptions& o)
      : path(p), options(o), file(p, std::max<size_t>(o.chunk_bytes, kMinChunk)) {
    unit_label.fill({});
    mult_value.fill(std::numeric_limits<double>::quiet_NaN());
    MessageType& fmt = types[kFmtId];
    fmt.defined = true;
    fmt.kind = Kind::kFmt;
    fmt.length = kFmtBytes;
    fmt.name = "FMT";
  }

  std::string path;
  DataflashReaderOptions options;
  ChunkedFile file;
  std::array<MessageType, 256> types;
  std::array<std::string, 256> unit_label;  // UNIT: id char -> label
  std::array<double, 256> mult_value;       // MULT: id char -> multiplier (NaN: unknown)
  std::array<uint32_t, 3> accel_ids{}, gyro_ids{};
  DataflashImuUnits imu_units;
  bool ended = false;
  std::optional<Error> damage;

  [[noreturn]] void Damaged(long long offset, const std::string& what) const {
    throw Error(
        ErrorKind::kInput,
        "damaged DataFlash log at byte offset " + std::to_string(offset) + ": " + OneLine(what),
        "the file is damaged or cut short; keep the samples before it with --bad-rows "
        "skip, or download the log from the autopilot again",
        SourceLocation{path, 0, 0});
  }

  bool NextMessage(DataflashSample* sample);
  bool Dispatch(const MessageType& t, const char* msg, long long at, DataflashSample* sample);
  void AddFormat(const char* msg, long long at);
  void SetImuSlots(MessageType* t, long long at) const;
  void AddFormatUnits(const MessageType& fmtu, const char* msg);
  void AddParameter(const MessageType& parm, const char* msg);
  bool Imu(const MessageType& t, const char* msg, long long at, DataflashSample* out) const;
};

// FMT: Type, Length, Name, Format, Labels.
void DataflashReader::Impl::AddFormat(const char* msg, long long at) {
  const auto id = static_cast<unsigned char>(msg[3]);
  MessageType t;
  t.defined = true;
  t.length = static_cast<uint8_t>(msg[4]);
  t.name = FixedText(msg + kNameAt, 4);
  t.format = FixedText(msg + kFormatAt, 16);
  const std::string labels = FixedText(msg + kLabelsAt, 64);
  const std::string what = "FMT of '" + ShownName(t.name) + "' (type " + std::to_string(id) + ")";
  if (t.length < kMsgHeader) Damaged(at, what + " has length " + std::to_string(t.length));
  for (size_t b = 0; b <= labels.size();) {
    const size_t comma = std::min(labels.find(',', b), labels.size());
    t.labels.push_back(labels.substr(b, comma - b));
    b = comma + 1;
  }
  int offset = static_cast<int>(kMsgHeader);
  bool known = true;
  for (char c : t.format) {
    known = known && CharBytes(c) > 0;
    t.offsets.push_back(offset);
    offset += CharBytes(c);
  }
  if (!known) t.offsets.clear();  // its fields cannot be located; skipped by length
  if (known && offset != t.length) {
    Damaged(at, what + ": length " + std::to_string(t.length) + " does not fit format '" +
                    ShownName(t.format) + "' (" + std::to_string(offset) + " bytes)");
  }
  if (id == kFmtId) {
    if (t.length != kFmtBytes || t.format != "BBnNZ") {
      Damaged(at, "FMT of FMT with length " + std::to_string(t.length) + " and format '" +
                      ShownName(t.format) + "' (89 and 'BBnNZ' expected)");
    }
    return;  // the reader's own description stays
  }
  if (ImuNameInstance(t.name) >= 0) {
    SetImuSlots(&t, at);
  } else if (known && t.labels.size() == t.format.size()) {
    const auto use = [&](Kind kind, std::array<const char*, 3> names, std::string_view want) {
      for (size_t k = 0; k < 3 && names[k]; ++k) {
        t.slots[k] = SlotOf(t, names[k]);
        const bool ok = t.slots[k].present() &&
                        (Text(want[k]) ? Text(t.slots[k].type) : Numeric(t.slots[k].type));
        if (!ok) return;
      }
      t.kind = kind;
    };
    if (t.name == "PARM") use(Kind::kParm, {"Name", "Value", nullptr}, "Nf");
    if (t.name == "FMTU") use(Kind::kFmtu, {"FmtType", "UnitIds", "MultIds"}, "BNN");
    if (t.name == "UNIT") use(Kind::kUnit, {"Id", "Label", nullptr}, "bZ");
    if (t.name == "MULT") use(Kind::kMult, {"Id", "Mult", nullptr}, "bd");
  }
  types[id] = std::move(t);
}

// The IMU fields by their labels: TimeUS (or TimeMS), I, GyrX..Z, AccX..Z, T.
void DataflashReader::Impl::SetImuSlots(MessageType* t, long long at) const {
  ImuSlots& s = t->imu;
  s.name_instance = ImuNameInstance(t->name);
  s.time = SlotOf(*t, "TimeUS");
  if (!s.time.present()) {
    s.time = SlotOf(*t, "TimeMS");
    s.time_scale = 1000;
  }
  s.instance = SlotOf(*t, "I");
  s.temp = SlotOf(*t, "T");
  const bool integer_time =
      s.time.present() && std::string_view("QqIiHhBb").find(s.time.type) != std::string_view::npos;
  bool ok = integer_time && t->labels.size() == t->format.size();
  const char* axes = "XYZ";
  for (int i = 0; i < 3; ++i) {
    s.gyr[i] = SlotOf(*t, std::string("Gyr") + axes[i]);
    s.acc[i] = SlotOf(*t, std::string("Acc") + axes[i]);
    ok = ok && Numeric(s.gyr[i].type) && Numeric(s.acc[i].type);
  }
  if (!ok) {
    Damaged(at, "IMU format '" + ShownName(t->format) + "' with labels '" +
                    ShownName(t->labels.empty() ? "" : t->labels[0]) +
                    "...' has no TimeUS, GyrX..GyrZ and AccX..AccZ fields it can decode");
  }
  if (!Numeric(s.instance.type)) s.instance.offset = -1;
  if (!Numeric(s.temp.type)) s.temp.offset = -1;
  t->kind = Kind::kImu;
}

// FMTU: the unit and multiplier ids of an IMU type's fields.
void DataflashReader::Impl::AddFormatUnits(const MessageType& fmtu, const char* msg) {
  const double type = Decode(msg, fmtu.slots[0]);
  if (!(type >= 0 && type < 256)) return;
  MessageType& t = types[static_cast<size_t>(type)];
  if (t.kind != Kind::kImu) return;
  const std::string units = DecodeText(msg, fmtu.slots[1]);
  const std::string mults = DecodeText(msg, fmtu.slots[2]);
  const auto field = [&](const Slot& s) {
    for (size_t k = 0; k < t.offsets.size(); ++k) {
      if (t.offsets[k] == s.offset) return k;
    }
    return size_t{0};
  };
  const auto apply = [&](Slot* s) -> std::string {
    const size_t k = field(*s);
    if (k < mults.size()) {
      const double m = mult_value[static_cast<unsigned char>(mults[k])];
      if (std::isfinite(m) && m != 0) s->mult = m;
    }
    return k < units.size() ? unit_label[static_cast<unsigned char>(units[k])] : std::string();
  };
  ImuSlots& s = t.imu;
  imu_units.accel = imu_units.gyro = {};
  for (int i = 0; i < 3; ++i) {
    imu_units.accel = apply(&s.acc[i]);
    imu_units.gyro = apply(&s.gyr[i]);
  }
  imu_units.temp = s.temp.present() ? apply(&s.temp) : std::string();
}

// PARM: the IMU device ids.
void DataflashReader::Impl::AddParameter(const MessageType& parm, const char* msg) {
  const std::string name = DecodeText(msg, parm.slots[0]);
  if (name.rfind("INS_", 0) != 0 || name.size() < 10) return;
  const double v = Decode(msg, parm.slots[1]);
  const uint32_t id =
      std::isfinite(v) && v >= 0 && v < 4294967296.0 ? static_cast<uint32_t>(std::llround(v)) : 0;
  for (int i = 0; i < 3; ++i) {
    const std::string n = i == 0 ? "" : std::to_string(i + 1);
    if (name == "INS_ACC" + n + "_ID") accel_ids[i] = id;
    if (name == "INS_GYR" + n + "_ID") gyro_ids[i] = id;
  }
}

bool DataflashReader::Impl::Imu(const MessageType& t, const char* msg, long long at,
                                DataflashSample* out) const {
  const ImuSlots& s = t.imu;
  int instance = s.name_instance;
  if (s.instance.present()) {
    const double i = Decode(msg, s.instance);
    if (!(i >= 0 && i < 256)) Damaged(at, "IMU instance " + FormatDouble(i) + " is not 0..255");
    instance = static_cast<int>(i);
  }
  if (options.only_instance >= 0 && instance != options.only_instance) return false;
  DataflashSample& o = *out;
  o.instance = instance;
  o.offset = at;
  o.time_us = DecodeTime(msg, s.time) * static_cast<uint64_t>(s.time_scale);
  for (int i = 0; i < 3; ++i) {
    o.gyro[i] = Decode(msg, s.gyr[i]);
    o.accel[i] = Decode(msg, s.acc[i]);
  }
  o.has_temp = s.temp.present();
  o.temp_c = o.has_temp ? Decode(msg, s.temp) : 0;
  return true;
}

bool DataflashReader::Impl::Dispatch(const MessageType& t, const char* msg, long long at,
                                     DataflashSample* sample) {
  switch (t.kind) {
    case Kind::kImu:
      return Imu(t, msg, at, sample);
    case Kind::kFmt:
      AddFormat(msg, at);
      return false;
    case Kind::kParm:
      AddParameter(t, msg);
      return false;
    case Kind::kFmtu:
      AddFormatUnits(t, msg);
      return false;
    case Kind::kUnit:
      unit_label[static_cast<unsigned char>(msg[t.slots[0].offset])] = DecodeText(msg, t.slots[1]);
      return false;
    case Kind::kMult:
      mult_value[static_cast<unsigned char>(msg[t.slots[0].offset])] = Decode(msg, t.slots[1]);
      return false;
    case Kind::kOther:
      return false;
  }
  return false;
}

// Messages until the next IMU sample; false at the end of the file.
bool DataflashReader::Impl::NextMessage(DataflashSample* sample) {
  while (true) {
    const long long at = file.offset();
    if (!file.Ensure(kMsgHeader)) {
      if (file.available() == 0) return false;
      Damaged(at, "the file ends inside a message header (" + std::to_string(file.available()) +
                      " bytes left)");
    }
    const auto* head = reinterpret_cast<const unsigned char*>(file.data());
    if (head[0] != kHead[0] || head[1] != kHead[1]) {
      Damaged(at, "bytes " + Hex(head, 2) + " where a message header (A3 95) should be");
    }
    const MessageType& t = types[head[2]];
    if (!t.defined) Damaged(at, "message type " + std::to_string(head[2]) + " before its FMT");
    const uint8_t length = t.length;
    if (!file.Ensure(length)) {
      Damaged(at, "the file ends inside a message of type " + ShownName(t.name) + " (" +
                      std::to_string(file.available()) + " bytes left, " + std::to_string(length) +
                      " needed)");
    }
    const bool imu = Dispatch(t, file.data(), at, sample);
    file.Skip(length);
    if (imu) return true;
  }
}

DataflashReader::DataflashReader(const std::string& path, const DataflashReaderOptions& options)
    : impl_(std::make_unique<Impl>(path, options)) {
  ChunkedFile& f = impl_->file;
  if (!f.Ensure(kMsgHeader) || !HasDataflashMagic({f.data(), f.available()})) {
    ThrowInput({path, 0, 0},
               "not a DataFlash log (it does not start with an FMT message, bytes A3 95 80)",
               "pass an ArduPilot .bin log");
  }
}

DataflashReader::~DataflashReader() = default;

bool DataflashReader::Next(DataflashSample* sample) {
  Impl& im = *impl_;
  return NextOrDamage([&] { return im.NextMessage(sample); }, im.options.stop_at_damage, &im.ended,
                      &im.damage);
}

const std::string& DataflashReader::path() const { return impl_->path; }
long long DataflashReader::file_bytes() const { return impl_->file.size(); }
long long DataflashReader::BytesConsumed() const { return impl_->file.consumed(); }
uint32_t DataflashReader::accel_id(int i) const {
  return i >= 0 && i < 3 ? impl_->accel_ids[static_cast<size_t>(i)] : 0;
}
uint32_t DataflashReader::gyro_id(int i) const {
  return i >= 0 && i < 3 ? impl_->gyro_ids[static_cast<size_t>(i)] : 0;
}
const DataflashImuUnits& DataflashReader::imu_units() const { return impl_->imu_units; }
const std::optional<Error>& DataflashReader::damage() const { return impl_->damage; }

DataflashScan ScanDataflash(const std::string& path, const DataflashReaderOptions& options) {
  DataflashReader reader(path, options);
  std::array<int, 256> index;  // instance (uint8 in the file) -> found
  index.fill(-1);
  std::vector<DataflashInstance> found;
  DataflashSample s;
  while (reader.Next(&s)) {
    int& i = index[static_cast<size_t>(s.instance) & 0xff];
    if (i < 0) {
      i = static_cast<int>(found.size());
      found.push_back({s.instance, 0, 0, 0, s.time_us, 0});
    }
    DataflashInstance& in = found[static_cast<size_t>(i)];
    ++in.samples;
    in.last_time_us = s.time_us;
  }
  for (DataflashInstance& in : found) {
    in.accel_id = reader.accel_id(in.instance);
    in.gyro_id = reader.gyro_id(in.instance);
  }
  std::sort(found.begin(), found.end(), [](const DataflashInstance& a, const DataflashInstance& b) {
    return a.instance < b.instance;
  });
  return {std::move(found), reader.damage()};
}

// ---------------------------------------------------------------- rows
namespace {

DataflashReaderOptions RowReaderOptions(const LogReaderOptions& o) {
  DataflashReaderOptions d;
  d.chunk_bytes = std::max<size_t>(o.block_bytes, d.chunk_bytes);
  d.stop_at_damage = true;
  d.only_instance = o.mapping.dataflash_imu;
  return d;
}

// A unit label of the log as ingest spells it ("m/s/s" -> "m/s^2").
std::string IngestUnit(const std::string& label, const char* fallback) {
  if (label.empty()) return fallback;
  return label == "m/s/s" ? "m/s^2" : label;
}

}  // namespace

DataflashRows::DataflashRows(const std::string& path, const LogReaderOptions& options,
                             LogHeader* header)
    : BinaryRows(path, "IMU", options.bad_lines == BadLines::kSkip, true),
      reader_(path, RowReaderOptions(options)) {
  DataflashSample s;
  if (reader_.Next(&s)) held_ = ToSample(s);
  if (!held_) {
    if (reader_.damage()) throw *reader_.damage();
    ThrowInput({path, 0, 0},
               "DataFlash log has no IMU instance " +
                   std::to_string(options.mapping.dataflash_imu) + " samples",
               "choose an instance the file has (ingest lists them)");
  }
  std::vector<std::pair<Field, std::string>> columns = {{Field::kT, "TimeUS"}};
  if (s.has_temp) columns.emplace_back(Field::kTempC, "T");
  const char* names[6] = {"AccX", "AccY", "AccZ", "GyrX", "GyrY", "GyrZ"};
  for (int i = 0; i < 6; ++i)
    columns.emplace_back(FieldAt(static_cast<int>(Field::kAx) + i), names[i]);
  SetHeader(path, reader_.file_bytes(), columns, header);
  // ArduPilot logs SI units (overridden by the --*-unit options as for any log).
  header->metadata["accel_unit"] = IngestUnit(reader_.imu_units().accel, "m/s^2");
  header->metadata["gyro_unit"] = IngestUnit(reader_.imu_units().gyro, "rad/s");
}

DataflashRows::~DataflashRows() = default;

long long DataflashRows::BytesConsumed() const { return reader_.BytesConsumed(); }

bool DataflashRows::NextSample(Sample* out) {
  DataflashSample s;
  if (!reader_.Next(&s)) return false;
  *out = ToSample(s);
  return true;
}

// t = TimeUS * 1e-6 [s]; accelerometer then gyroscope in v.
BinaryRows::Sample DataflashRows::ToSample(const DataflashSample& s) {
  Sample out;
  out.offset = s.offset;
  out.row.t = static_cast<double>(s.time_us) * 1e-6;
  out.row.temp_c = s.temp_c;
  for (int i = 0; i < 3; ++i) {
    out.row.v[i] = s.accel[i];
    out.row.v[3 + i] = s.gyro[i];
  }
  return out;
}

}  // namespace chambercal::ingest
