// Atomic output folders. A report is built in a hidden sibling folder
// (<parent>/.<name>.tmp-XXXXXX) and swapped into place in one rename, so a
// killed or failed run leaves either the previous report or none, never a
// half-written one that Make would take as up to date.
#pragma once

#include <string>

namespace chambercal::report {

// Name of the marker file written into every report folder. An existing
// non-empty folder is only ever replaced when it holds this marker, so a
// mistyped -o can never delete an unrelated folder.
inline constexpr const char* kReportMarkerFile = ".chambercal-report";

class StagingDirectory {
 public:
  // Creates the staging folder beside `target` (creating target's parent
  // folders as needed). Throws chambercal::Error (kIo) on failure, or when
  // `target` exists and is not a folder or is a non-empty folder without the
  // marker file.
  explicit StagingDirectory(std::string target);
  // Removes the staging folder unless Commit() succeeded.
  ~StagingDirectory();
  StagingDirectory(const StagingDirectory&) = delete;
  StagingDirectory& operator=(const StagingDirectory&) = delete;

  const std::string& path() const { return staging_; }
  const std::string& target() const { return target_; }
  // path() + "/" + name.
  std::string File(const std::string& name) const;

  // Writes the marker file, fsyncs the folder and replaces `target` with it:
  // renameat2(RENAME_EXCHANGE) when the target exists (one atomic step; the
  // old report is then removed), plain rename() otherwise. Throws kIo.
  void Commit();

 private:
  std::string target_;
  std::string staging_;
  bool committed_ = false;
};

}  // namespace chambercal::report
