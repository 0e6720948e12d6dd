// Subcommands of the thermal stage besides `thermal` (declared in
// app/commands.h): `export` (firmware formats) and `apply` (compensate a log).
#pragma once

#include <CLI/CLI.hpp>

namespace chambercal::app {

void AddExportCommand(CLI::App& app);
void AddApplyCommand(CLI::App& app);

}  // namespace chambercal::app
