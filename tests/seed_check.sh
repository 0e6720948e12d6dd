#!/bin/sh
# Runs every statistical test of the suite under many random seeds and counts
# the failures: each test states a false-failure probability <= 1e-4, so a
# correct build should fail none of them. Not part of the default suite (the
# end-to-end test runs 7 pipelines per seed).
#
#   tests/seed_check.sh [BUILD_DIR] [SEEDS] [TEST_REGEX]
#
# BUILD_DIR defaults to build, SEEDS to 50; TEST_REGEX (grep -E) selects
# entries of the table below by "binary:test". Every seed is printed with
# its failures, so that CHAMBERCAL_TEST_SEED=<seed> reproduces one.
set -u
set -f  # the gtest filters below contain *
build=${1:-build}
seeds=${2:-50}
select=${3:-.}

# binary (relative to BUILD_DIR) : gtest name
tests='fit/fit_test:StaticFit.ReportedStdMatchesMonteCarloSpread
fit/fit_test:StaticFit.RobustLossDownweightsAnOutlierPose
fit/fit_test:ReferenceFree.JointRefinementReachesItsBound
fit/fit_test:ReferenceFree.ReportedStdMatchesMonteCarloSpread
thermal/thermal_test:ThermalFit.CovarianceMatchesSpread
thermal/thermal_test:ThermalFit.AicChoosesTheTrueOrderMostOfTheTime
thermal/thermal_test:ThermalFit.CoefficientCovarianceCarriesCrossParameterCorrelation
thermal/thermal_test:ThermalFit.HysteresisZScoresAreStandardNormalWithoutHysteresis
ingest/ingest_test:Allan.RecoversWhiteNoiseDensity
ingest/ingest_test:Ingest.KnownPosesOnASyntheticSweep
ingest/ingest_test:Ingest.NoisyTemperatureDoesNotCutTheSoak
ingest/ingest_test:Ingest.LongRestIsAveragedIntoBoundedAllanBuffer
tests/end_to_end_test:EndToEnd.RecoversEveryParameterAtEveryPlateau
tests/end_to_end_test:EndToEnd.ReportedStdMatchesSpreadOverSeeds
fit/fit_test:StaticFit.LeverArmStdMatchesMonteCarloSpread
fit/fit_test:GSensitivity.StdMatchesMonteCarloSpread
fit/fit_test:Nonlinearity.QuadraticAccelerometerIsRecoveredAndSignificant
fit/fit_test:Nonlinearity.LinearSensorSigmaMatchesMonteCarloSpreadAndIsNotSignificant
tests/ferraris_test:Ferraris.SessionWithTemperature
tests/ferraris_test:Ferraris.SessionWithGSensitivity
tests/ferraris_test:Ferraris.SessionWithoutTemperature
tests/offsets_ramp_test:Formats/OffsetsRamp.NominalScalesGiveAbsoluteGyroOffsets/*
tests/offsets_ramp_test:Formats/OffsetsRamp.BaseModelScalesCarriedAndOffsetsMatchTruth/*'

status=0
for entry in $(printf '%s\n' "$tests" | grep -E "$select"); do
  bin=$build/${entry%%:*}
  name=${entry#*:}
  if [ ! -x "$bin" ]; then
    echo "$name: $bin not built" >&2
    status=1
    continue
  fi
  failures=0
  failed_seeds=
  i=0
  while [ "$i" -lt "$seeds" ]; do
    seed=$(od -An -N4 -tu4 /dev/urandom | tr -d ' ')
    if ! CHAMBERCAL_TEST_SEED=$seed "$bin" --gtest_filter="$name" >/dev/null 2>&1; then
      failures=$((failures + 1))
      failed_seeds="$failed_seeds $seed"
    fi
    i=$((i + 1))
  done
  echo "$name: $failures of $seeds seeds failed${failed_seeds:+ (seeds:$failed_seeds)}"
  [ "$failures" -eq 0 ] || status=1
done
exit $status
