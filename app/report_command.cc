#include "app/commands.h"

namespace chambercal::app {

// Placeholder until the report stage lands; the subcommand exists so that the
// command table is complete.
void AddReportCommand(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand("report", "report stage (not built yet)");
  cmd->callback([] { throw CLI::RuntimeError("report: not built yet", 5); });
}

}  // namespace chambercal::app
