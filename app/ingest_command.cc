#include "app/commands.h"

namespace chambercal::app {

// Placeholder until the ingest stage lands; the subcommand exists so that the
// command table is complete.
void AddIngestCommand(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand("ingest", "ingest stage (not built yet)");
  cmd->callback([] { throw CLI::RuntimeError("ingest: not built yet", 5); });
}

}  // namespace chambercal::app
