// chambercal: temperature-chamber IMU calibration. Thin command-line glue; the
// stages live in the libraries.
#include <unistd.h>

#if defined(__GLIBC__)
#include <malloc.h>
#include <sys/mman.h>
#endif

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

#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__)
namespace {
// The heap below the first 2 MiB boundary of its reserve, set aside and
// never touched: reachable, so no leak checker reports it. Volatile: the
// pointer is never read, and GCC drops an allocation whose result nobody
// reads (it did, and that part of the heap, on small pages, served the
// first megabyte or so of allocations).
void* volatile heap_head = nullptr;

// A stage is a short batch process, and on the benchmark machine (a virtual
// machine) a 4 KiB page fault costs 10-12 us and an unmap a TLB shootdown,
// while a 2 MiB huge page faults in for 0.12 ms.
// - By default glibc gives every block of 128 KiB and more its own mapping
//   and returns freed memory at the heap's top to the system, so each of the
//   fit stage's solves mapped, faulted in and unmapped the same workspaces
//   again. Blocks up to 64 MiB now come from the heap, which keeps up to
//   256 MiB of freed memory for the next allocation.
// - The heap then lives on transparent huge pages, as with glibc's
//   glibc.malloc.hugetlb=1 tunable: it grows by 64 MiB of address space at
//   once (untouched pages cost no memory), is marked MADV_HUGEPAGE from its
//   first 2 MiB boundary on, and the part below that boundary is set aside,
//   so that allocations start on huge pages. Growth beyond uses small pages.
// - One heap for all threads (M_ARENA_MAX 1): glibc gives each further
//   thread an arena of its own on small pages, and ingest's parse threads
//   allocate their blocks' rows there. The threads allocate a few blocks
//   each and then reuse them, so sharing costs no waiting.
// Ingest's buffers of 2 MiB and more map their own memory (LargeBuffer).
// AddressSanitizer builds have their own allocator.
void TuneHeap() {
  mallopt(M_MMAP_THRESHOLD, 64 << 20);
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
  mallopt(M_ARENA_MAX, 1);
  constexpr uintptr_t kHuge = uintptr_t{2} << 20, kReserve = uintptr_t{64} << 20;
  // Below M_MMAP_THRESHOLD, so from the heap, which grows by as much. malloc
  // writes a header at its end, where the one 2 MiB range with small pages
  // is then the reserve's last.
  void* volatile probe = malloc(kReserve - kHuge);
  if (probe == nullptr) return;
  free(probe);  // back into the heap's top chunk, which starts where it did
  const auto start = reinterpret_cast<uintptr_t>(probe);
  const uintptr_t lo = (start + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t hi = reinterpret_cast<uintptr_t>(sbrk(0)) & ~(kHuge - 1);
  if (hi <= lo + kHuge) return;
  if (madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE) != 0) return;
  // A block from the top chunk's start up to the boundary (malloc puts its
  // 16-byte header before the address it returns).
  if (lo - start > 64) heap_head = malloc(lo - start - 16);
}
}  // namespace
#endif

int main(int argc, char** argv) {
  using namespace chambercal;
#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__)
  TuneHeap();
#endif
  CLI::App app{"chambercal: temperature-chamber IMU calibration\n"
               "  simulate -> ingest -> fit -> thermal -> report; export, apply; fleet", "chambercal"};
  app.set_version_flag("--version", std::string("chambercal ") + CHAMBERCAL_VERSION);
  app.require_subcommand(1);
  // A stage is a short process, and setting up the options of all
  // subcommands took about 2.4 M instructions, half of `chambercal
  // --version`: when the first argument names a subcommand, only that one is
  // set up. Anything else (no arguments, --help, --version, a misspelt
  // name) sets up all, so that help and errors list them.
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
