#include "app/commands.h"

namespace chambercal::app {

// Placeholder until the simulate stage lands; the subcommand exists so that the
// command table is complete.
void AddSimulateCommand(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand("simulate", "simulate stage (not built yet)");
  cmd->callback([] { throw CLI::RuntimeError("simulate: not built yet", 5); });
}

}  // namespace chambercal::app
