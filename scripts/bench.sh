#!/usr/bin/env bash
# Runs every Google Benchmark binary in BUILD/bench with repetitions; JSON goes to
# BUILD/bench/results/<name>.json. Figures are copied into docs/benchmarks.md by hand, with the
# command and date.
set -euo pipefail
build=${1:-build}
out="$build/bench/results"
mkdir -p "$out"
for b in "$build"/bench/*_benchmark; do
  [[ -x $b ]] || continue
  name=$(basename "$b")
  echo "== $name"
  "$b" --benchmark_repetitions=5 --benchmark_report_aggregates_only=true \
       --benchmark_out="$out/$name.json" --benchmark_out_format=json
done
