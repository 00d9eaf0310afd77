#!/usr/bin/env bash
# Installs every Debian 12 package holocap needs to build, test and run.
# Idempotent: when everything is already installed it does nothing (no apt-get update).
# Runs as root (or through sudo when it is available). Reaches only Debian's registry.
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake ninja-build ccache pkg-config git
  # core
  libeigen3-dev libyaml-cpp-dev libspdlog-dev libfmt-dev libcli11-dev nlohmann-json3-dev
  # OpenCL: PoCL CPU device, ICD loader, C and C++ headers, clinfo for diagnosis
  ocl-icd-opencl-dev ocl-icd-libopencl1 opencl-c-headers opencl-clhpp-headers pocl-opencl-icd clinfo
  # images, calibration, assets
  libopencv-dev libpng-dev libturbojpeg0-dev libtinygltf-dev libnanoflann-dev
  # meshes, compression, solver back end
  libdraco-dev libopenmesh-dev libsuitesparse-dev libceres-dev libboost-dev
  # Draco CLI tools: the GLB validity test decodes with draco_decoder
  draco
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # peer library for the fusion benchmark (Open3D 0.16 VoxelBlockGrid; ~100 MB installed)
  libopen3d-dev
  # metrics: Prometheus text format on the gateway's GET /metrics (prometheus-cpp 1.0.1)
  prometheus-cpp-dev
  # the viewer's end-to-end test: headless Chromium driven by playwright-core (web/node_modules)
  chromium
  # processes (issue #8): the supervisor's sd_notify (Type=notify, WatchdogSec=); systemd-analyze verifies the unit
  libsystemd-dev systemd
  # capture (issue #9): GigE Vision through Aravis 0.8 (+ fake camera, arv-tool), USB bars through libusb, ip for the test namespaces
  libaravis-dev aravis-tools aravis-tools-cli libusb-1.0-0-dev iproute2
)

# web viewer and Node/browser stream tests: node + npm, then web/node_modules from npm
bash "$(dirname "${BASH_SOURCE[0]}")/install-web-deps.sh"

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
    missing+=("$p")
  fi
done

if [[ ${#missing[@]} -eq 0 ]]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=()
if [[ $(id -u) -ne 0 ]]; then
  if command -v sudo >/dev/null 2>&1; then SUDO=(sudo); else
    echo "install-deps: missing packages (${missing[*]}) and not root; rerun as root" >&2
    exit 1
  fi
fi

echo "install-deps: installing ${#missing[@]} packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
"${SUDO[@]}" apt-get update -q
"${SUDO[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
echo "install-deps: done"
