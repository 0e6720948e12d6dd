// chambercal: temperature-chamber IMU calibration. Thin command-line glue; the
// stages live in the libraries.
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <iostream>

#include "app/commands.h"
#include "app/thermal_commands.h"
#include "core/error.h"

#ifndef CHAMBERCAL_VERSION
#define CHAMBERCAL_VERSION "unknown"
#endif

namespace chambercal::app {

bool StderrIsTerminal() { return ::isatty(STDERR_FILENO) == 1; }

void PrintSummary(const std::string& text) {
  std::fputs(text.c_str(), stderr);
  if (text.empty() || text.back() != '\n') std::fputc('\n', stderr);
}

}  // namespace chambercal::app

int main(int argc, char** argv) {
  using namespace chambercal;
  CLI::App app{"chambercal: temperature-chamber IMU calibration\n"
               "  simulate -> ingest -> fit -> thermal -> report; export, apply; fleet", "chambercal"};
  app.set_version_flag("--version", std::string("chambercal ") + CHAMBERCAL_VERSION);
  app.require_subcommand(1);
  // When the first argument names a subcommand, only that one's options are
  // built: the others' would be built for nothing. Anything else (no
  // arguments, --help, --version, a misspelt name) builds all, so that help
  // and errors list them.
  const struct {
    const char* name;
    void (*add)(CLI::App&);
  } kCommands[] = {{"simulate", app::AddSimulateCommand}, {"ingest", app::AddIngestCommand},
                   {"fit", app::AddFitCommand},           {"thermal", app::AddThermalCommand},
                   {"export", app::AddExportCommand},     {"apply", app::AddApplyCommand},
                   {"report", app::AddReportCommand},     {"fleet", app::AddFleetCommand},
                   {"db", app::AddDbCommand}};
  bool named = false;
  for (const auto& c : kCommands) {
    if (argc > 1 && std::strcmp(argv[1], c.name) == 0) {
      c.add(app);
      named = true;
    }
  }
  if (!named) {
    for (const auto& c : kCommands) c.add(app);
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --version
    std::fprintf(stderr, "chambercal: usage error: %s (see chambercal --help)\n", e.what());
    return ExitCode(ErrorKind::kUsage);
  } catch (const Error& e) {
    std::fprintf(stderr, "chambercal: %s\n", e.what());
    return ExitCode(e.kind());
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "chambercal: internal error: out of memory\n");
    return ExitCode(ErrorKind::kInternal);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "chambercal: internal error: %s\n", e.what());
    return ExitCode(ErrorKind::kInternal);
  }
  return EXIT_SUCCESS;
}
