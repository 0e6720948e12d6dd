// Helpers of the hardening tests (bad input, atomic outputs, determinism):
// editing logs as text, checking the one-line error contract of the command
// line and that a failed stage left no output behind.
#pragma once

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "tests/test_util.h"

namespace chambercal::testing {

inline void WriteText(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(out.good()) << "cannot write " << path;
}

inline std::vector<std::string> SplitLines(const std::string& text) {
  std::vector<std::string> lines;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t nl = text.find('\n', pos);
    if (nl == std::string::npos) nl = text.size();
    lines.push_back(text.substr(pos, nl - pos));
    pos = nl + 1;
  }
  return lines;
}

// The comma-separated fields of `line`: none for an empty line, otherwise one
// more than the number of commas (a trailing comma ends with an empty field).
inline std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  if (line.empty()) return out;
  size_t begin = 0;
  for (size_t comma; (comma = line.find(',', begin)) != std::string::npos; begin = comma + 1) {
    out.emplace_back(line, begin, comma - begin);
  }
  out.emplace_back(line, begin);
  return out;
}

// Byte range [*begin, *end) of field `col` (0-based) of `line`, as SplitCsv
// counts fields; throws std::out_of_range when the line has fewer fields. The
// hardening tests edit single fields of every row of a log, so this avoids
// splitting each row into a vector.
inline void CsvFieldRange(const std::string& line, size_t col, size_t* begin, size_t* end) {
  size_t b = 0;
  for (size_t c = 0; c < col; ++c) {
    const size_t comma = line.find(',', b);
    if (comma == std::string::npos) throw std::out_of_range("CSV line has too few fields");
    b = comma + 1;
  }
  if (line.empty()) throw std::out_of_range("CSV line has no fields");
  const size_t comma = line.find(',', b);
  *begin = b;
  *end = comma == std::string::npos ? line.size() : comma;
}

inline std::string JoinCsv(const std::vector<std::string>& fields) {
  std::string s;
  for (size_t i = 0; i < fields.size(); ++i) {
    if (i) s += ',';
    s += fields[i];
  }
  return s;
}

// A chambercal log v1 as text: the leading "# key: value" lines, the header and
// the data rows, so that tests can edit single fields and know the 1-based
// line number of every row in the file they write.
struct CsvLog {
  std::vector<std::string> preamble;
  std::string header;
  std::vector<std::string> rows;

  static CsvLog Parse(const std::string& text) {
    CsvLog log;
    bool in_preamble = true;
    for (std::string& line : SplitLines(text)) {
      if (in_preamble && !line.empty() && line[0] == '#') {
        log.preamble.push_back(std::move(line));
      } else if (in_preamble) {
        log.header = std::move(line);
        in_preamble = false;
      } else {
        log.rows.push_back(std::move(line));
      }
    }
    return log;
  }
  // 0-based index of a header column, -1 if absent.
  int Column(const std::string& name) const {
    const auto cols = SplitCsv(header);
    for (size_t i = 0; i < cols.size(); ++i) {
      if (cols[i] == name) return static_cast<int>(i);
    }
    return -1;
  }
  // 1-based line number of data row i in the text Format() writes.
  long long LineOf(size_t row) const { return static_cast<long long>(preamble.size() + 2 + row); }
  std::string Field(size_t row, const std::string& column) const {
    size_t b, e;
    CsvFieldRange(rows[row], static_cast<size_t>(Column(column)), &b, &e);
    return rows[row].substr(b, e - b);
  }
  // Replaces one field of data row `row` (the other bytes of the row stay).
  void SetField(size_t row, const std::string& column, const std::string& value) {
    size_t b, e;
    CsvFieldRange(rows[row], static_cast<size_t>(Column(column)), &b, &e);
    rows[row].replace(b, e - b, value);
  }
  // First row index (from `from`) whose `column` equals `value`, or npos.
  size_t Find(const std::string& column, const std::string& value, size_t from = 0) const {
    for (size_t i = from; i < rows.size(); ++i) {
      if (Field(i, column) == value) return i;
    }
    return std::string::npos;
  }
  std::string Format(const std::string& eol = "\n") const {
    size_t bytes = header.size() + eol.size();
    for (const auto& l : preamble) bytes += l.size() + eol.size();
    for (const auto& r : rows) bytes += r.size() + eol.size();
    std::string s;
    s.reserve(bytes);
    for (const auto& l : preamble) s.append(l).append(eol);
    s.append(header).append(eol);
    for (const auto& r : rows) s.append(r).append(eol);
    return s;
  }
};

// Files in `dir` whose name is a temporary of an atomic write of `target_name`
// (".<name>.tmp.<pid>.<n>", see core/atomic_file.cc).
inline std::vector<std::string> AtomicTemporaries(const std::filesystem::path& dir,
                                                  const std::string& target_name) {
  std::vector<std::string> out;
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) return out;
  const std::string prefix = "." + target_name + ".tmp.";
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (n.rfind(prefix, 0) == 0) out.push_back(n);
  }
  return out;
}

// The stage left neither its target nor a temporary of it.
inline void ExpectNoOutput(const std::string& target) {
  const std::filesystem::path p(target);
  EXPECT_FALSE(std::filesystem::exists(p)) << "a failed stage left its output " << target;
  const auto temps = AtomicTemporaries(p.parent_path(), p.filename().string());
  EXPECT_TRUE(temps.empty()) << "a failed stage left a temporary: " << temps.front();
}

// The error contract of the command line: exit code `exit_code`, and stderr is
// exactly one line
//   chambercal: [FILE[:LINE[:COL]]: ]<kind> error: <message>[ (<hint>)]
// whose location starts with `where` (when not empty) and whose text after
// "<kind> error: " contains `fragment`.
inline void ExpectError(const CommandResult& r, int exit_code, const std::string& kind,
                        const std::string& fragment, const std::string& where = "") {
  EXPECT_EQ(r.exit_code, exit_code) << "stderr: " << r.err;
  std::string err = r.err;
  ASSERT_FALSE(err.empty()) << "no message on stderr";
  EXPECT_EQ(err.back(), '\n') << err;
  if (err.back() == '\n') err.pop_back();
  EXPECT_EQ(err.find('\n'), std::string::npos) << "more than one line on stderr:\n" << r.err;
  const std::string head = "chambercal: ";
  ASSERT_EQ(err.rfind(head, 0), 0u) << err;
  const std::string marker = kind + " error: ";
  const size_t k = err.find(marker);
  ASSERT_NE(k, std::string::npos) << "not a '" << kind << " error': " << err;
  const std::string location = err.substr(head.size(), k - head.size());
  if (!where.empty()) {
    EXPECT_EQ(location.rfind(where, 0), 0u)
        << "location '" << location << "' does not start with '" << where << "'";
  }
  if (!location.empty()) {
    // FILE, FILE:LINE or FILE:LINE:COL, then ": ".
    EXPECT_TRUE(std::regex_match(location, std::regex("[^ ].*?(:[0-9]+(:[0-9]+)?)?: ")))
        << "malformed location '" << location << "'";
  }
  EXPECT_NE(err.find(fragment, k + marker.size()), std::string::npos)
      << "message does not say '" << fragment << "': " << err;
}

// A folder with the outputs of `commands` (chambercal argument strings in
// which "{dir}" stands for the folder), made once per chambercal binary and
// shared by every test process: CTest runs each test case as its own process,
// and the fixture would otherwise be rebuilt for every case. The folder is
// build/tests/fixtures/<name>-<binary mtime>-<size>; it is made under a
// temporary name and renamed into place, so concurrent test processes never
// see a half-made fixture, and under an exclusive lock on
// <folder>.lock, so that the test processes CTest starts together wait for
// the first one's fixture instead of each making their own. On failure
// returns "" and sets *error.
inline std::string SharedFixture(const std::string& name, const std::vector<std::string>& commands,
                                 std::string* error) {
  namespace fs = std::filesystem;
  struct stat st {};
  if (::stat(CHAMBERCAL_BINARY, &st) != 0) {
    *error = std::string("no chambercal binary at ") + CHAMBERCAL_BINARY;
    return "";
  }
  const fs::path root =
      fs::path(CHAMBERCAL_BINARY).parent_path().parent_path() / "tests" / "fixtures";
  const std::string key = name + "-" + std::to_string(st.st_mtim.tv_sec) + "." +
                          std::to_string(st.st_mtim.tv_nsec) + "-" + std::to_string(st.st_size);
  const fs::path final_dir = root / key;
  if (fs::exists(final_dir / ".complete")) return final_dir.string();
  std::error_code ec;
  fs::create_directories(root, ec);
  // Held until return (closing the descriptor releases the lock). Without a
  // lock (an unusual file system) concurrent processes just duplicate work.
  struct Lock {
    int fd = -1;
    ~Lock() {
      if (fd >= 0) ::close(fd);
    }
  } lock;
  const std::string lock_name = key + ".lock";
  lock.fd = ::open((root / lock_name).c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock.fd >= 0) ::flock(lock.fd, LOCK_EX);
  if (fs::exists(final_dir / ".complete")) return final_dir.string();
  // Fixtures (and their locks) of older binaries are stale.
  for (const auto& e : fs::directory_iterator(root, ec)) {
    const std::string n = e.path().filename().string();
    if (n.rfind(name + "-", 0) == 0 && n.find(".tmp.") == std::string::npos && n != key &&
        n != lock_name) {
      fs::remove_all(e.path(), ec);
    }
  }
  const fs::path work = root / (key + ".tmp." + std::to_string(::getpid()));
  fs::remove_all(work, ec);
  fs::create_directories(work);
  for (std::string cmd : commands) {
    for (size_t at; (at = cmd.find("{dir}")) != std::string::npos;) {
      cmd.replace(at, 5, work.string());
    }
    const CommandResult r = RunChambercal(cmd);
    if (r.exit_code != 0) {
      *error = "fixture command failed (exit " + std::to_string(r.exit_code) + "): chambercal " +
               cmd + "\n" + r.err;
      fs::remove_all(work, ec);
      return "";
    }
  }
  std::ofstream(work / ".complete") << "ok\n";
  fs::rename(work, final_dir, ec);
  if (ec) fs::remove_all(work, ec);  // another process was first: use its folder
  if (!fs::exists(final_dir / ".complete")) {
    *error = "cannot create the fixture folder " + final_dir.string();
    return "";
  }
  return final_dir.string();
}

// Runs `chambercal <args>` in the background (stdout, stderr to /dev/null) and
// returns its pid.
inline pid_t SpawnChambercal(const std::vector<std::string>& args) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    std::vector<char*> argv;
    std::string bin = CHAMBERCAL_BINARY;
    argv.push_back(bin.data());
    std::vector<std::string> copy = args;
    for (auto& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    std::freopen("/dev/null", "w", stdout);
    std::freopen("/dev/null", "w", stderr);
    ::execv(bin.c_str(), argv.data());
    ::_exit(127);
  }
  return pid;
}

}  // namespace chambercal::testing
