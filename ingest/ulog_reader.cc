// UlogReader, ScanUlog and UlogRows (ulog_reader.h).
#include "ingest/ulog_reader.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <utility>

#include "core/text_util.h"
#include "ingest/binary_log.h"

namespace chambercal::ingest {
namespace {

constexpr unsigned char kMagic[7] = {'U', 'L', 'o', 'g', 0x01, 0x12, 0x35};
constexpr unsigned char kSyncMagic[8] = {0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12};
constexpr size_t kMsgHeader = 3;  // uint16 msg_size, uint8 msg_type
constexpr size_t kMinChunk = 4096;
// Nested formats deeper than this are a cycle or damage.
constexpr int kMaxNesting = 32;
// A format larger than this cannot be logged (nor nested in one that is).
constexpr long long kMaxFormatBytes = 1 << 20;

// ---------------------------------------------------------------- formats
enum class Scalar : uint8_t {
  kInt8,
  kUint8,
  kInt16,
  kUint16,
  kInt32,
  kUint32,
  kInt64,
  kUint64,
  kFloat,
  kDouble,
  kBool,
  kChar,
  kNested
};

struct ScalarType {
  const char* name;
  Scalar scalar;
  int bytes;
};
constexpr ScalarType kScalars[] = {
    {"int8_t", Scalar::kInt8, 1},   {"uint8_t", Scalar::kUint8, 1},
    {"int16_t", Scalar::kInt16, 2}, {"uint16_t", Scalar::kUint16, 2},
    {"int32_t", Scalar::kInt32, 4}, {"uint32_t", Scalar::kUint32, 4},
    {"int64_t", Scalar::kInt64, 8}, {"uint64_t", Scalar::kUint64, 8},
    {"float", Scalar::kFloat, 4},   {"double", Scalar::kDouble, 8},
    {"bool", Scalar::kBool, 1},     {"char", Scalar::kChar, 1},
};

struct FormatField {
  std::string type;  // without the array suffix
  std::string name;
  int count = 1;  // array length (1: scalar)
  bool array = false;
};

struct Format {
  std::vector<FormatField> fields;
  // Resolved (Resolve): total bytes, bytes of a trailing _padding field.
  bool resolved = false, resolving = false;
  long long bytes = 0, trailing_padding = 0;
};

// Where a top-level field lies in a data message.
struct FieldSlot {
  int offset = -1;  // -1: absent
  Scalar scalar = Scalar::kUint8;
  int count = 1;
};

double Decode(const char* p, Scalar s) {
  switch (s) {
    case Scalar::kInt8:
      return LoadLe<int8_t>(p);
    case Scalar::kUint8:
    case Scalar::kBool:
    case Scalar::kChar:
      return LoadLe<uint8_t>(p);
    case Scalar::kInt16:
      return LoadLe<int16_t>(p);
    case Scalar::kUint16:
      return LoadLe<uint16_t>(p);
    case Scalar::kInt32:
      return LoadLe<int32_t>(p);
    case Scalar::kUint32:
      return LoadLe<uint32_t>(p);
    case Scalar::kInt64:
      return static_cast<double>(LoadLe<int64_t>(p));
    case Scalar::kUint64:
      return static_cast<double>(LoadLe<uint64_t>(p));
    case Scalar::kFloat:
      return LoadLe<float>(p);
    case Scalar::kDouble:
      return LoadLe<double>(p);
    case Scalar::kNested:
      return 0;
  }
  return 0;
}

uint64_t DecodeU64(const char* p, Scalar s) {
  switch (s) {
    case Scalar::kUint64:
    case Scalar::kInt64:
      return LoadLe<uint64_t>(p);
    case Scalar::kUint32:
      return LoadLe<uint32_t>(p);
    default:
      return static_cast<uint64_t>(std::max(0.0, Decode(p, s)));
  }
}

// The decoder of one subscription ('A'): the topic, if an IMU topic, and its
// fields; every subscription checks its data size.
struct Subscription {
  bool active = false;
  bool imu = false;
  UlogTopic topic = UlogTopic::kAccel;
  int multi_id = 0;
  std::string name;
  long long min_bytes = 0, max_bytes = 0;  // of the data after msg_id
  FieldSlot timestamp, timestamp_sample, device_id, temperature;
  std::array<FieldSlot, 3> xyz;  // accel/gyro x, y, z; combined accelerometer_m_s2
  FieldSlot gyro;                // combined gyro_rad[3]
};

}  // namespace

bool HasUlogMagic(std::string_view head) {
  return head.size() >= sizeof(kMagic) && std::memcmp(head.data(), kMagic, sizeof(kMagic)) == 0;
}

bool IsUlogFile(const std::string& path) {
  return FileStartsWith(path, {reinterpret_cast<const char*>(kMagic), sizeof(kMagic)});
}

const char* UlogTopicName(UlogTopic topic) {
  switch (topic) {
    case UlogTopic::kAccel:
      return "sensor_accel";
    case UlogTopic::kGyro:
      return "sensor_gyro";
    case UlogTopic::kCombined:
      return "sensor_combined";
  }
  return "";
}

// ---------------------------------------------------------------- reader
struct UlogReader::Impl {
  Impl(const std::string& p, const UlogReaderOptions& o)
      : path(p), options(o), file(p, std::max<size_t>(o.chunk_bytes, kMinChunk)) {}

  std::string path;
  UlogReaderOptions options;
  ChunkedFile file;
  int version = 0;
  std::map<std::string, Format> formats;
  // The subscription of each msg_id (index into subs, -1: none).
  std::vector<int32_t> sub_of;
  std::vector<Subscription> subs;
  std::map<std::string, std::string> info;
  std::vector<long long> part_ends;  // appended offsets, then the file size
  size_t part = 0;
  bool first_message = true;
  bool ended = false;
  long long dropouts = 0, dropout_ms = 0, cut_messages = 0;
  std::optional<Error> damage;

  [[noreturn]] void Damaged(long long offset, const std::string& what) const {
    throw Error(ErrorKind::kInput,
                "damaged ULog file at byte offset " + std::to_string(offset) + ": " + OneLine(what),
                "the file is damaged or cut short; keep the samples before it with --bad-rows "
                "skip, or take the log from the flight controller again",
                SourceLocation{path, 0, 0});
  }

  void ReadHeader();
  void ReadFlagBits(const char* p, size_t n, long long at);
  bool NextMessage(UlogSample* sample);
  bool Dispatch(char type, const char* p, size_t n, long long at, UlogSample* sample);
  void AddFormat(const char* p, size_t n, long long at);
  void AddInfo(const char* p, size_t n, long long at);
  void Subscribe(const char* p, size_t n, long long at);
  void Resolve(const std::string& name, long long at, int depth);
  bool Data(const char* p, size_t n, long long at, UlogSample* sample);
};

void UlogReader::Impl::ReadHeader() {
  if (!file.Ensure(kUlogHeaderBytes) || !HasUlogMagic({file.data(), file.available()})) {
    ThrowInput({path, 0, 0}, "not a ULog file (no 'ULog' magic in the first 16 bytes)",
               "pass a PX4 .ulg log");
  }
  version = static_cast<unsigned char>(file.data()[7]);
  if (version > 1) {
    ThrowInput({path, 0, 0}, "ULog version " + std::to_string(version) + " is not supported",
               "versions 0 and 1 are read");
  }
  file.Skip(kUlogHeaderBytes);
  part_ends = {file.size()};
}

// 'B': compat[8], incompat[8], appended_offsets[3] (uint64).
void UlogReader::Impl::ReadFlagBits(const char* p, size_t n, long long at) {
  if (n < 40) Damaged(at, "flag bits message of " + std::to_string(n) + " bytes, expected 40");
  const auto incompat0 = static_cast<unsigned char>(p[8]);
  bool unknown = (incompat0 & ~1u) != 0;
  for (int i = 9; i < 16; ++i) unknown |= p[i] != 0;
  if (unknown) {
    ThrowInput({path, 0, 0},
               "ULog file with incompatible flags this reader does not know (byte offset " +
                   std::to_string(at) + ")",
               "the log was written by a newer PX4 logger; convert it with PX4's tools");
  }
  if ((incompat0 & 1u) == 0) return;
  std::vector<long long> ends;
  for (int i = 0; i < 3; ++i) {
    const uint64_t off = LoadLe<uint64_t>(p + 16 + 8 * i);
    if (off == 0) continue;
    const long long prev = ends.empty() ? at : ends.back();
    if (off <= static_cast<uint64_t>(prev) || off > static_cast<uint64_t>(file.size())) {
      Damaged(at, "appended data offset " + std::to_string(off) + " is outside the file (" +
                      std::to_string(file.size()) + " bytes) or not increasing");
    }
    ends.push_back(static_cast<long long>(off));
  }
  ends.push_back(file.size());
  part_ends = std::move(ends);
}

// "name:type field;type field;..."
void UlogReader::Impl::AddFormat(const char* p, size_t n, long long at) {
  const std::string_view text(p, n);
  const size_t colon = text.find(':');
  if (colon == 0 || colon == std::string_view::npos) Damaged(at, "format without a name");
  Format f;
  std::string_view rest = text.substr(colon + 1);
  while (!rest.empty()) {
    const size_t semi = rest.find(';');
    std::string_view item = rest.substr(0, semi);
    rest = semi == std::string_view::npos ? std::string_view{} : rest.substr(semi + 1);
    if (item.empty()) continue;
    const size_t space = item.rfind(' ');
    if (space == 0 || space == std::string_view::npos || space + 1 == item.size()) {
      Damaged(at, "format field '" + ShownName(item) + "' is not 'type name'");
    }
    FormatField field;
    field.name = std::string(item.substr(space + 1));
    std::string_view type = item.substr(0, space);
    if (const size_t br = type.find('['); br != std::string_view::npos) {
      long long count = 0;
      const std::string_view digits =
          type.size() >= br + 2 ? type.substr(br + 1, type.size() - br - 2) : std::string_view{};
      if (type.back() != ']' || !ParseInt(digits, &count) || count < 0 || count > 0xffff) {
        Damaged(at, "format field '" + ShownName(item) + "' has a bad array length");
      }
      field.count = static_cast<int>(count);
      field.array = true;
      type = type.substr(0, br);
    }
    field.type = std::string(type);
    f.fields.push_back(std::move(field));
  }
  formats[std::string(text.substr(0, colon))] = std::move(f);
}

// The sizes of format `name` and its nested formats.
void UlogReader::Impl::Resolve(const std::string& name, long long at, int depth) {
  auto it = formats.find(name);
  if (it == formats.end()) Damaged(at, "no format for message '" + ShownName(name) + "'");
  Format& f = it->second;
  if (f.resolved) return;
  if (f.resolving || depth > kMaxNesting)
    Damaged(at, "format '" + ShownName(name) + "' nests itself");
  f.resolving = true;
  long long bytes = 0, last = 0;
  for (const FormatField& field : f.fields) {
    long long one = 0;
    for (const ScalarType& s : kScalars) {
      if (field.type == s.name) one = s.bytes;
    }
    if (one == 0) {
      Resolve(field.type, at, depth + 1);
      one = formats.at(field.type).bytes;
    }
    last = one * field.count;
    bytes += last;
    if (bytes > kMaxFormatBytes)
      Damaged(at, "format '" + ShownName(name) + "' is larger than any message");
  }
  f.resolving = false;
  f.resolved = true;
  f.bytes = bytes;
  const bool padded = !f.fields.empty() && f.fields.back().name.rfind("_padding", 0) == 0;
  f.trailing_padding = padded ? last : 0;
}

// 'I': uint8 key_len, "type name", value. Text and integers are kept.
void UlogReader::Impl::AddInfo(const char* p, size_t n, long long at) {
  if (n < 1 || static_cast<unsigned char>(p[0]) + 1u > n)
    Damaged(at, "info key longer than its message");
  const std::string_view key(p + 1, static_cast<unsigned char>(p[0]));
  const std::string_view value(p + 1 + key.size(), n - 1 - key.size());
  const size_t space = key.rfind(' ');
  if (space == std::string_view::npos) return;
  const std::string_view type = key.substr(0, space);
  const std::string name(key.substr(space + 1));
  if (type.rfind("char[", 0) == 0) {
    info[name] = std::string(value.substr(0, value.find('\0')));
  } else if (type == "int32_t" && value.size() == 4) {
    info[name] = std::to_string(LoadLe<int32_t>(value.data()));
  } else if (type == "uint32_t" && value.size() == 4) {
    info[name] = std::to_string(LoadLe<uint32_t>(value.data()));
  } else if (type == "uint64_t" && value.size() == 8) {
    info[name] = std::to_string(LoadLe<uint64_t>(value.data()));
  }
}

namespace {

FieldSlot FindField(const std::map<std::string, Format>& formats, const Format& f,
                    const char* name) {
  FieldSlot out;
  int offset = 0;
  for (const FormatField& field : f.fields) {
    long long one = 0;
    Scalar scalar = Scalar::kNested;
    for (const ScalarType& s : kScalars) {
      if (field.type == s.name) {
        one = s.bytes;
        scalar = s.scalar;
      }
    }
    if (one == 0) one = formats.at(field.type).bytes;
    if (field.name == name) {
      out.offset = offset;
      out.scalar = scalar;
      out.count = field.count;
      return out;
    }
    offset += static_cast<int>(one * field.count);
  }
  return out;
}

}  // namespace

// 'A': uint8 multi_id, uint16 msg_id, name.
void UlogReader::Impl::Subscribe(const char* p, size_t n, long long at) {
  if (n < 4) Damaged(at, "add-logged message of " + std::to_string(n) + " bytes");
  Subscription s;
  s.active = true;
  s.multi_id = static_cast<unsigned char>(p[0]);
  const uint16_t id = LoadLe<uint16_t>(p + 1);
  s.name.assign(p + 3, n - 3);
  s.name.resize(std::strlen(s.name.c_str()));
  Resolve(s.name, at, 0);
  const Format& f = formats.at(s.name);
  s.max_bytes = f.bytes;
  s.min_bytes = f.bytes - f.trailing_padding;
  const auto scalar = [](const FieldSlot& a) {
    return a.offset >= 0 && a.scalar != Scalar::kNested && a.scalar != Scalar::kChar;
  };
  if (s.name == "sensor_accel" || s.name == "sensor_gyro") {
    s.topic = s.name == "sensor_accel" ? UlogTopic::kAccel : UlogTopic::kGyro;
    s.timestamp = FindField(formats, f, "timestamp");
    s.timestamp_sample = FindField(formats, f, "timestamp_sample");
    s.device_id = FindField(formats, f, "device_id");
    s.temperature = FindField(formats, f, "temperature");
    const char* axes[3] = {"x", "y", "z"};
    bool ok = scalar(s.timestamp);
    for (int i = 0; i < 3; ++i) {
      s.xyz[i] = FindField(formats, f, axes[i]);
      ok = ok && scalar(s.xyz[i]);
    }
    s.imu = ok;
  } else if (s.name == "sensor_combined") {
    s.topic = UlogTopic::kCombined;
    s.timestamp = FindField(formats, f, "timestamp");
    const FieldSlot a = FindField(formats, f, "accelerometer_m_s2");
    s.gyro = FindField(formats, f, "gyro_rad");
    s.imu = scalar(s.timestamp) && scalar(a) && a.count == 3 && scalar(s.gyro) && s.gyro.count == 3;
    if (s.imu) {
      const int step = a.scalar == Scalar::kDouble ? 8 : 4;
      for (int i = 0; i < 3; ++i) s.xyz[i] = {a.offset + i * step, a.scalar, 1};
    }
  }
  for (FieldSlot* fa : {&s.timestamp_sample, &s.device_id, &s.temperature}) {
    if (!scalar(*fa)) fa->offset = -1;
  }
  if (id >= sub_of.size()) sub_of.resize(size_t{id} + 1, -1);
  if (sub_of[id] < 0) {
    sub_of[id] = static_cast<int32_t>(subs.size());
    subs.emplace_back();
  }
  subs[static_cast<size_t>(sub_of[id])] = std::move(s);
}

// 'D': uint16 msg_id, the fields. True when it was an IMU sample.
bool UlogReader::Impl::Data(const char* p, size_t n, long long at, UlogSample* out) {
  if (n < 2) Damaged(at, "data message of " + std::to_string(n) + " bytes");
  const uint16_t id = LoadLe<uint16_t>(p);
  if (id >= sub_of.size() || sub_of[id] < 0 || !subs[static_cast<size_t>(sub_of[id])].active) {
    Damaged(at, "data for message id " + std::to_string(id) + ", never added or removed");
  }
  const Subscription& s = subs[static_cast<size_t>(sub_of[id])];
  const long long bytes = static_cast<long long>(n) - 2;
  if (bytes < s.min_bytes || bytes > s.max_bytes) {
    Damaged(at, "data message of " + std::to_string(bytes) + " bytes for '" + ShownName(s.name) +
                    "' (" + std::to_string(s.min_bytes) + " expected)");
  }
  if (!s.imu) return false;
  if (options.only && (s.topic != options.only->topic || s.multi_id != options.only->multi_id)) {
    return false;
  }
  const char* d = p + 2;
  // Fields within min_bytes only (a trailing padding field is not written).
  const auto in = [&](const FieldSlot& f, int size) {
    return f.offset >= 0 && f.offset + size * f.count <= bytes;
  };
  UlogSample& o = *out;
  o.topic = s.topic;
  o.multi_id = s.multi_id;
  o.offset = at;
  o.timestamp_us = DecodeU64(d + s.timestamp.offset, s.timestamp.scalar);
  o.sample_us = in(s.timestamp_sample, 1)
                    ? DecodeU64(d + s.timestamp_sample.offset, s.timestamp_sample.scalar)
                    : o.timestamp_us;
  for (int i = 0; i < 3; ++i) o.xyz[i] = Decode(d + s.xyz[i].offset, s.xyz[i].scalar);
  if (s.topic == UlogTopic::kCombined) {
    const int step = s.gyro.scalar == Scalar::kDouble ? 8 : 4;
    for (int i = 0; i < 3; ++i) o.gyro[i] = Decode(d + s.gyro.offset + i * step, s.gyro.scalar);
  }
  o.has_temp = in(s.temperature, 1);
  o.temp_c = o.has_temp ? Decode(d + s.temperature.offset, s.temperature.scalar) : 0;
  o.device_id = in(s.device_id, 1)
                    ? static_cast<uint32_t>(DecodeU64(d + s.device_id.offset, s.device_id.scalar))
                    : 0;
  return true;
}

bool UlogReader::Impl::Dispatch(char type, const char* p, size_t n, long long at,
                                UlogSample* sample) {
  const bool first = std::exchange(first_message, false);
  switch (type) {
    case 'D':
      return Data(p, n, at, sample);
    case 'B':
      if (!first) Damaged(at, "flag bits message after the first message");
      ReadFlagBits(p, n, at);
      return false;
    case 'F':
      AddFormat(p, n, at);
      return false;
    case 'I':
      AddInfo(p, n, at);
      return false;
    case 'M':  // uint8 is_continued, then as 'I'
    case 'Q':  // uint8 default_types, then as 'P'
      if (n < 2 || static_cast<unsigned char>(p[1]) + 2u > n)
        Damaged(at, "key longer than its message");
      return false;
    case 'P':
      if (n < 1 || static_cast<unsigned char>(p[0]) + 1u > n)
        Damaged(at, "key longer than its message");
      return false;
    case 'A':
      Subscribe(p, n, at);
      return false;
    case 'R':
      if (n < 2) Damaged(at, "remove message of " + std::to_string(n) + " bytes");
      if (const uint16_t id = LoadLe<uint16_t>(p); id < sub_of.size() && sub_of[id] >= 0) {
        subs[static_cast<size_t>(sub_of[id])].active = false;
      }
      return false;
    case 'O':
      if (n < 2) Damaged(at, "dropout message of " + std::to_string(n) + " bytes");
      ++dropouts;
      dropout_ms += LoadLe<uint16_t>(p);
      return false;
    case 'S':
      if (n < 8 || std::memcmp(p, kSyncMagic, 8) != 0) Damaged(at, "bad sync message");
      return false;
    case 'L':
      if (n < 9) Damaged(at, "logged string of " + std::to_string(n) + " bytes");
      return false;
    case 'C':
      if (n < 11) Damaged(at, "tagged logged string of " + std::to_string(n) + " bytes");
      return false;
    default:
      break;
  }
  Damaged(at, "unknown message type " + std::to_string(static_cast<unsigned char>(type)));
}

// Messages until the next IMU sample; false at the end of the file.
bool UlogReader::Impl::NextMessage(UlogSample* sample) {
  while (true) {
    const long long at = file.offset();
    const long long part_end = part_ends[part];
    const bool last_part = part + 1 == part_ends.size();
    const long long left = part_end - at;
    const bool have_header = left >= static_cast<long long>(kMsgHeader) && file.Ensure(kMsgHeader);
    const size_t n = have_header ? LoadLe<uint16_t>(file.data()) : 0;
    if (!have_header || static_cast<long long>(kMsgHeader + n) > left ||
        !file.Ensure(kMsgHeader + n)) {
      if (left <= 0 && last_part) return false;
      if (!last_part) {  // the logger stopped inside this message; appended data follows
        if (left > 0) ++cut_messages;
        file.Seek(part_end);
        ++part;
        continue;
      }
      Damaged(at, "the file ends inside a message (" + std::to_string(left) + " bytes left" +
                      (have_header ? ", " + std::to_string(kMsgHeader + n) + " needed)" : ")"));
    }
    const char type = file.data()[2];
    const char* payload = file.data() + kMsgHeader;
    const bool imu = Dispatch(type, payload, n, at, sample);
    file.Skip(kMsgHeader + n);
    if (imu) return true;
  }
}

UlogReader::UlogReader(const std::string& path, const UlogReaderOptions& options)
    : impl_(std::make_unique<Impl>(path, options)) {
  impl_->ReadHeader();
}

UlogReader::~UlogReader() = default;

bool UlogReader::Next(UlogSample* sample) {
  Impl& im = *impl_;
  return NextOrDamage([&] { return im.NextMessage(sample); }, im.options.stop_at_damage, &im.ended,
                      &im.damage);
}

const std::string& UlogReader::path() const { return impl_->path; }
long long UlogReader::file_bytes() const { return impl_->file.size(); }
long long UlogReader::BytesConsumed() const { return impl_->file.consumed(); }
int UlogReader::version() const { return impl_->version; }
const std::map<std::string, std::string>& UlogReader::info() const { return impl_->info; }
long long UlogReader::dropouts() const { return impl_->dropouts; }
long long UlogReader::dropout_ms() const { return impl_->dropout_ms; }
int UlogReader::appended_parts() const { return static_cast<int>(impl_->part); }
long long UlogReader::cut_messages() const { return impl_->cut_messages; }
const std::optional<Error>& UlogReader::damage() const { return impl_->damage; }

UlogScan ScanUlog(const std::string& path, const UlogReaderOptions& options) {
  UlogReader reader(path, options);
  // Instance of each topic and multi_id (uint8 in the file), by index: a
  // map lookup per sample would cost more than decoding it.
  std::array<std::array<int, 256>, 3> index;
  for (auto& row : index) row.fill(-1);
  std::vector<UlogInstance> found;
  UlogSample s;
  while (reader.Next(&s)) {
    int& i = index[static_cast<size_t>(s.topic)][static_cast<size_t>(s.multi_id)];
    if (i < 0) {
      i = static_cast<int>(found.size());
      found.push_back({s.topic, s.multi_id, s.device_id, 0, s.timestamp_us, 0});
    }
    UlogInstance& in = found[static_cast<size_t>(i)];
    ++in.samples;
    in.last_timestamp_us = s.timestamp_us;
  }
  std::sort(found.begin(), found.end(), [](const UlogInstance& a, const UlogInstance& b) {
    return std::pair(a.topic, a.multi_id) < std::pair(b.topic, b.multi_id);
  });
  UlogScan scan;
  scan.instances = std::move(found);
  scan.info = reader.info();
  scan.dropouts = reader.dropouts();
  scan.dropout_ms = reader.dropout_ms();
  scan.appended_parts = reader.appended_parts();
  scan.cut_messages = reader.cut_messages();
  scan.damage = reader.damage();
  return scan;
}

// ---------------------------------------------------------------- rows
namespace {

UlogReaderOptions RowReaderOptions(const LogReaderOptions& o) {
  UlogReaderOptions u;
  u.chunk_bytes = std::max<size_t>(o.block_bytes, u.chunk_bytes);
  u.stop_at_damage = true;
  u.only = o.mapping.ulog;
  return u;
}

}  // namespace

UlogRows::UlogRows(const std::string& path, const LogReaderOptions& options, LogHeader* header)
    : BinaryRows(path, UlogTopicName(options.mapping.ulog.topic),
                 options.bad_lines == BadLines::kSkip, options.mapping.ulog.report_damage),
      reader_(path, RowReaderOptions(options)),
      select_(options.mapping.ulog) {
  UlogSample s;
  bool has_temp = false;
  while (reader_.Next(&s)) {
    if (s.topic == select_.topic && s.multi_id == select_.multi_id) {
      held_ = ToSample(s);
      has_temp = s.has_temp;
      break;
    }
  }
  const std::string what =
      std::string(UlogTopicName(select_.topic)) + " instance " + std::to_string(select_.multi_id);
  if (!held_) {
    if (reader_.damage()) throw *reader_.damage();
    ThrowInput({path, 0, 0}, "ULog file has no " + what + " samples",
               "choose an instance the file has (ingest lists them)");
  }
  std::vector<std::pair<Field, std::string>> columns = {{Field::kT, "timestamp_sample"}};
  if (has_temp) columns.emplace_back(Field::kTempC, "temperature");
  for (int i = 0; i < 3; ++i) {
    const std::string axis(1, "xyz"[i]);
    if (select_.topic != UlogTopic::kGyro)
      columns.emplace_back(FieldAt(static_cast<int>(Field::kAx) + i), axis);
  }
  for (int i = 0; i < 3; ++i) {
    const std::string axis(1, "xyz"[i]);
    if (select_.topic != UlogTopic::kAccel)
      columns.emplace_back(FieldAt(static_cast<int>(Field::kGx) + i), axis);
  }
  SetHeader(path, reader_.file_bytes(), columns, header);
  for (const auto& [k, v] : reader_.info()) header->metadata["ulog_" + k] = v;
  // PX4 logs SI units (overridden by the --*-unit options as for any log).
  header->metadata["accel_unit"] = "m/s^2";
  header->metadata["gyro_unit"] = "rad/s";
}

UlogRows::~UlogRows() = default;

long long UlogRows::BytesConsumed() const { return reader_.BytesConsumed(); }

bool UlogRows::NextSample(Sample* out) {
  UlogSample s;
  while (reader_.Next(&s)) {
    if (s.topic != select_.topic || s.multi_id != select_.multi_id) continue;
    *out = ToSample(s);
    return true;
  }
  return false;
}

// t = sample_us * 1e-6 [s]; the topic's axes in v.
BinaryRows::Sample UlogRows::ToSample(const UlogSample& s) {
  Sample out;
  LogRow& row = out.row;
  out.offset = s.offset;
  row.t = static_cast<double>(s.sample_us) * 1e-6;
  row.temp_c = s.temp_c;
  if (s.topic == UlogTopic::kAccel) {
    for (int i = 0; i < 3; ++i) row.v[i] = s.xyz[i];
  } else if (s.topic == UlogTopic::kGyro) {
    for (int i = 0; i < 3; ++i) row.v[3 + i] = s.xyz[i];
  } else {
    for (int i = 0; i < 3; ++i) {
      row.v[i] = s.xyz[i];
      row.v[3 + i] = s.gyro[i];
    }
  }
  return out;
}

}  // namespace chambercal::ingest
