// BadRowTally (ingest_internal.h): the data lines the readers left out.
#include <string>

#include "core/error.h"
#include "ingest/ingest_internal.h"

namespace chambercal::ingest::internal {

void BadRowTally::Add(const LogReader& reader, const RowBatch& batch) {
  const std::string& path = reader.header().path;
  for (const SkippedLine& s : batch.skipped) {
    const long long line = batch.first_line + s.line_in_block;
    ++counts_[static_cast<int>(s.reason)];
    const BadRow row{path, line, s.column, BadLineReasonName(s.reason), s.message};
    if (listed_.size() < kListedBadRows) listed_.push_back(row);
    if (s.reason == BadLineReason::kCutShort) {
      cut_notes_.push_back("last line " + std::to_string(line) + " of " + path +
                           " is cut short at the end of the file (" + s.message +
                           ", no line break): dropped, not data");
      continue;
    }
    if (++skipped_ == 1) first_ = row;
    if (skipped_ <= max_) continue;
    reader.ThrowError(Error(
        ErrorKind::kInput,
        std::to_string(skipped_) + (skipped_ == 1 ? " bad line" : " bad lines") + " by line " +
            std::to_string(line) + " of " + path + ", more than --max-bad-rows " +
            std::to_string(max_) + " allows; the first (here): " + first_.message,
        "the log is damaged in more than a few lines: check the logger, the file and the layout "
        "options (--delimiter, --column), or raise --max-bad-rows",
        SourceLocation{first_.file, first_.line, first_.column}));
  }
}

}  // namespace chambercal::ingest::internal
