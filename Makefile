# chambercal: the two set-up commands of the README.
#   make demo   build the binary (and the libraries and modules it loads) and calibrate the
#               bundled sample sweep -> out/demo/report/index.html
#   make test   build everything (tests, benchmarks, examples) and run the whole test suite
#   make test-seeds  every statistical test under SEEDS (50) random seeds, failures counted
#   make test-asan  the test suite under AddressSanitizer + UndefinedBehaviorSanitizer (CMake
#               preset `asan`: build-asan/, -O1 -g1; ASAN_OPTIONS/UBSAN_OPTIONS, among
#               them detect_leaks=1 and halt_on_error=1, come from the `asan` test preset).
#               ASAN_TARGETS="t1 t2 ..." builds only those targets and runs the tests they
#               hold (ctest -E _NOT_BUILT$ skips the test binaries left unbuilt); .ci/run uses
#               it to fit its time budget, see the reason there. Empty: everything.
#   make install  build the binary and the compensation library and install them
#               under PREFIX (default /usr/local; README: Install)
#   make test-slurm  the cluster recipe of examples/README.md on a one-node Slurm started on
#               this machine (scripts/slurm_test.sh; root; not part of make test)
#   make bench-xsens  wall time of the reference-free calibration of the Xsens log in
#               ../shared (ingest + fit, median of 9 runs; bench/xsens_timing.sh)
#   make fuzz   build the libFuzzer targets (clang, preset `fuzz`, build-fuzz/) and run each
#               for FUZZ_SECONDS (fuzz/run.sh; findings in build-fuzz/fuzz-artifacts/)
# Both install missing Debian packages first (scripts/install-deps.sh).

BUILD ?= build
JOBS ?= 2
CMAKE_FLAGS ?= -DCMAKE_BUILD_TYPE=Release
BIN := $(BUILD)/app/chambercal
SAMPLE := datasets/sample
DEMO := out/demo

.PHONY: all deps configure build build-bin demo install test test-seeds test-asan test-slurm fuzz bench bench-quick bench-ingest bench-xsens clean
.DELETE_ON_ERROR:

all: build

deps:
	scripts/install-deps.sh

configure: deps
	cmake -S . -B $(BUILD) $(CMAKE_FLAGS) >/dev/null

build: configure
	cmake --build $(BUILD) -j$(JOBS)

# Only what the demo runs: the tests and benchmarks are most of a full build.
build-bin: configure
	cmake --build $(BUILD) -j$(JOBS) --target chambercal

demo: build-bin
	@mkdir -p $(DEMO)
	$(BIN) ingest $(SAMPLE)/log.csv.gz --plan $(SAMPLE)/plan.csv -o $(DEMO)/plateaus.json
	$(BIN) fit $(DEMO)/plateaus.json -o $(DEMO)/fit.json
	$(BIN) thermal $(DEMO)/fit.json --plateaus $(DEMO)/plateaus.json --joint -o $(DEMO)/model.json
	$(BIN) report --plateaus $(DEMO)/plateaus.json --fit $(DEMO)/fit.json --model $(DEMO)/model.json -o $(DEMO)/report
	@echo "demo: open $(DEMO)/report/index.html (PDF: $(DEMO)/report/datasheet.pdf)"

# The binary (with the PNG module it loads), the sensor profiles and
# chambercal::compensation (headers, static libraries, CMake package,
# pkg-config file) and the Python module (a target doing nothing when
# pybind11 is missing): what the install rules of CMakeLists.txt name.
PREFIX ?= /usr/local
install: configure
	cmake --build $(BUILD) -j$(JOBS) --target chambercal chambercal_compensation chambercal_python
	cmake --install $(BUILD) --prefix $(PREFIX)

test:
	scripts/install-deps.sh --test
	cmake -S . -B $(BUILD) $(CMAKE_FLAGS) >/dev/null
	cmake --build $(BUILD) -j$(JOBS)
	cd $(BUILD) && ctest --output-on-failure -j$(JOBS) --timeout 900

# Every statistical test under SEEDS random seeds (default 50), failures
# counted (tests/seed_check.sh): each states a false-failure probability of at
# most 1e-4, so a correct build fails none. Takes hours; not part of make test.
SEEDS ?= 50
test-seeds: build
	tests/seed_check.sh $(BUILD) $(SEEDS)

test-asan:
	scripts/install-deps.sh --test
	cmake --preset asan >/dev/null
	cmake --build --preset asan $(if $(ASAN_TARGETS),--target $(ASAN_TARGETS))
	ctest --preset asan $(if $(ASAN_TARGETS),-E '_NOT_BUILT$$') $(ASAN_CTEST_ARGS)

# Starts and stops its own slurmctld, slurmd and munged (pid files under a
# temporary folder); about a minute with the binary built.
test-slurm: build-bin
	scripts/slurm_test.sh $(BIN)

FUZZ_SECONDS ?= 600
fuzz:
	scripts/install-deps.sh --fuzz
	fuzz/run.sh $(FUZZ_SECONDS)

bench: build
	scripts/install-deps.sh --bench
	bench/run.sh --bin $(BIN)

bench-quick: build
	scripts/install-deps.sh --bench
	bench/run.sh --quick --bin $(BIN)

# Ingest throughput and peak memory on a simulated ~1 GB 1 kHz log (generated
# under /tmp, deleted afterwards) against wc -l and pandas.read_csv.
bench-ingest: build
	scripts/install-deps.sh --bench
	ingest/bench/bench_ingest.sh --bin $(BIN) $(BENCH_INGEST_FLAGS)

# Wall time of ingest + reference-free fit of the Xsens log (../shared).
bench-xsens: build-bin
	bench/xsens_timing.sh --bin $(BIN)

clean:
	rm -rf $(BUILD) out
