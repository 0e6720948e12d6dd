// The subcommands of the `chambercal` binary. Each Add*Command registers its
// subcommand with its options on `app`; the callback runs the stage and throws
// chambercal::Error on failure (main() prints it and maps it to the exit code).
#pragma once

#include <CLI/CLI.hpp>
#include <string>

namespace chambercal::report {
struct FleetOptions;
}

namespace chambercal::app {

void AddSimulateCommand(CLI::App& app);
void AddIngestCommand(CLI::App& app);
void AddFitCommand(CLI::App& app);
void AddThermalCommand(CLI::App& app);
void AddReportCommand(CLI::App& app);
void AddFleetCommand(CLI::App& app);
void AddDbCommand(CLI::App& app);
// The outlier options of a fleet summary (`fleet`, `db fleet`).
void AddFleetOutlierOptions(CLI::App* cmd, report::FleetOptions* options);

// True when stderr is a terminal: progress and chatter are printed only then.
bool StderrIsTerminal();
// One line on stderr (the stage summary); always printed, it is the record of
// what the stage did.
void PrintSummary(const std::string& text);

}  // namespace chambercal::app
