#include "app/commands.h"

namespace chambercal::app {

// Placeholder until the thermal stage lands; the subcommand exists so that the
// command table is complete.
void AddThermalCommand(CLI::App& app) {
  CLI::App* cmd = app.add_subcommand("thermal", "thermal stage (not built yet)");
  cmd->callback([] { throw CLI::RuntimeError("thermal: not built yet", 5); });
}

}  // namespace chambercal::app
