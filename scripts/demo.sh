#!/usr/bin/env bash
# make demo: the most complete job holocap has, on the embedded sample.
# OpenCL devices → simulate the sample take (CesiumMan walk, 8 bars) → validate it → reconstruct
# it non-rigidly (one mesh per frame) → score the meshes against the ground truth → export them as
# textured, Draco-compressed GLB (50k triangles, per-triangle atlas) → stream the meshes live to the
# browser viewer with `holocap serve` (on a terminal; HOLOCAP_DEMO_SERVE=0 skips it, and without a
# terminal the command is printed instead, so an unattended `make demo` ends).
set -euo pipefail
build=${1:-build}
bin="$build/bin/holocap"
sample="$build/sample/cesiumman-walk"

echo "== OpenCL devices"
"$bin" devices

if [[ ! -f $sample/sequence.yaml ]]; then
  echo "== Simulating the embedded sample into $sample"
  rm -rf "$sample.partial"
  "$bin" simulate --rig configs/rig/studio8-small.yaml --subject cesiumman --frames 60 --jpeg --out "$sample.partial"
  mv "$sample.partial" "$sample"
else
  echo "== Using the embedded sample at $sample"
fi

echo "== Checking the sample"
"$bin" sequence check "$sample"

out="$build/demo/reconstruct"
echo "== Reconstructing the sample into $out (holocap reconstruct)"
"$bin" reconstruct --sequence "$sample" --out "$out" --config configs/pipeline/reconstruct.yaml

echo "== Scoring the meshes against the ground truth (holocap eval)"
"$bin" eval --sequence "$sample" --meshes "$out" --json "$out/eval.json"

glb="$build/demo/glb"
echo "== Textured GLB for the web (holocap export: 50k triangles, per-triangle atlas, Draco)"
"$bin" export --sequence "$sample" --meshes "$out" --format glb --max-triangles 50000 --out "$glb"

echo
echo "demo: sequence: $(cd "$sample" && pwd)  (a holocap sequence v1: 8 sensors, depth + colour + masks, ground-truth meshes)"
echo "demo: meshes:   $(cd "$out" && pwd)/mesh  (manifest.json, report.json, eval.json beside them)"
echo "demo: textured: $(cd "$glb" && pwd)/mesh  (Draco GLB with the atlas: opens in three.js, Blender, any glTF viewer)"

serve=("$bin" serve --meshes "$out" --loop --port "${HOLOCAP_DEMO_PORT:-8080}")
if [[ -t 0 && ${HOLOCAP_DEMO_SERVE:-1} != 0 ]]; then
  echo
  echo "== Streaming the meshes to the browser viewer (holocap serve; open the URL below, Ctrl-C stops)"
  exec "${serve[@]}"
else
  echo "demo: stream:   ${serve[*]}  (serves the viewer and prints its URL; Ctrl-C stops)"
fi
