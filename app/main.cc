// chambercal: temperature-chamber IMU calibration. Thin command-line glue; the
// stages live in the libraries.
#include <unistd.h>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <CLI/CLI.hpp>
#include <cstdio>
#include <cstdlib>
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
#if defined(__GLIBC__)
  // A stage is a short batch process. By default glibc gives every block of
  // 128 KiB and more its own mapping and returns freed memory at the top of
  // the heap to the system, so each of the fit stage's solves mapped, faulted
  // in and unmapped the same workspaces again (one page fault costs 8-9 us on
  // the benchmark machine). Blocks up to 64 MiB now come from the heap, and
  // the heap keeps up to 256 MiB of freed memory for the next allocation.
  // Peak memory is unchanged; the large buffers of ingest map their own.
  mallopt(M_MMAP_THRESHOLD, 64 << 20);
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
#endif
  CLI::App app{"chambercal: temperature-chamber IMU calibration\n"
               "  simulate -> ingest -> fit -> thermal -> report; export, apply; fleet", "chambercal"};
  app.set_version_flag("--version", std::string("chambercal ") + CHAMBERCAL_VERSION);
  app.require_subcommand(1);
  app::AddSimulateCommand(app);
  app::AddIngestCommand(app);
  app::AddFitCommand(app);
  app::AddThermalCommand(app);
  app::AddExportCommand(app);
  app::AddApplyCommand(app);
  app::AddReportCommand(app);
  app::AddFleetCommand(app);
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
