// Time to render one unit's report (10 PNGs at the default 120 dpi,
// index.html and the PDF datasheet), from in-memory artifacts of the
// synthetic 9-plateau, 27-pose unit. Target: < 1 s. A whole `chambercal
// report` process, which also loads the libraries and sets up OpenImageIO,
// is timed on the command line:
//
//   ./report_benchmark --benchmark_repetitions=5
//   make demo; D=out/demo; for i in 1 2 3 4 5; do /usr/bin/time -f %e
//     build/app/chambercal report --plateaus $D/plateaus.json --fit $D/fit.json
//     --model $D/model.json -o /tmp/r; done   (one line)
#include <benchmark/benchmark.h>
#include <stdlib.h>

#include <filesystem>

#include "report/figures.h"
#include "report/plot.h"
#include "report/report.h"
#include "report/testing/synthetic.h"

namespace chambercal::report {
namespace {

std::string BenchDir() {
  std::string templ =
      (std::filesystem::temp_directory_path() / "chambercal_report_bench_XXXXXX").string();
  return ::mkdtemp(templ.data());
}

void BM_WriteUnitReport(benchmark::State& state) {
  const auto u = testing::MakeSyntheticUnit();
  ReportOptions o;
  o.use_profile = false;
  o.write_pdf = state.range(0) != 0;
  o.threads = static_cast<int>(state.range(1));
  const std::string dir = BenchDir();
  for (auto _ : state) {
    ReportSummary s = WriteReport(o, u.plateaus, u.fit, u.model, dir + "/report");
    benchmark::DoNotOptimize(s);
  }
  std::filesystem::remove_all(dir);
}
// threads:0 is the default (one thread per core, at most 4), threads:1 serial.
BENCHMARK(BM_WriteUnitReport)
    ->Args({1, 0})
    ->Args({1, 1})
    ->Args({0, 0})
    ->ArgNames({"pdf", "threads"})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// One figure rasterised and PNG-encoded (the per-figure cost).
void BM_RasterizeParameterFigure(benchmark::State& state) {
  const auto u = testing::MakeSyntheticUnit();
  const NamedFigure f = ParameterFigure(Sensor::kAccel, ParamGroup::kMisalignment, u.fit, u.model,
                                        Eigen::Vector3d::Zero(), 576);
  for (auto _ : state) {
    const std::string png = EncodePng(Rasterize(f.figure, f.width_pt, f.height_pt, 120), 120);
    benchmark::DoNotOptimize(png);
  }
}
BENCHMARK(BM_RasterizeParameterFigure)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace chambercal::report

BENCHMARK_MAIN();
