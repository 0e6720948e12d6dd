#include "app/commands.h"

namespace chambercal::app {

// Placeholder until the fit stage lands; the subcommand exists so that the
// command table is complete.
void AddFitCommand(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand("fit", "fit stage (not built yet)");
  cmd->callback([] { throw CLI::RuntimeError("fit: not built yet", 5); });
}

}  // namespace chambercal::app
