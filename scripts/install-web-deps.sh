#!/usr/bin/env bash
# Installs what the web viewer and the Node/browser stream tests need: node and npm (Debian's
# packages, only when no node/npm is on PATH) and web/node_modules from the npm registry
# (three, draco3d, ws, playwright-core, gltf-validator; versions pinned by web/package-lock.json). Nothing is
# fetched at run time: the gateway serves three's DRACOLoader decoder files from web/node_modules.
# Idempotent: does nothing when node_modules matches the lock file. Called by install-deps.sh.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
  SUDO=()
  if [[ $(id -u) -ne 0 ]]; then
    if command -v sudo >/dev/null 2>&1; then SUDO=(sudo); else
      echo "install-web-deps: node/npm missing and not root; rerun as root" >&2
      exit 1
    fi
  fi
  echo "install-web-deps: installing nodejs npm"
  export DEBIAN_FRONTEND=noninteractive
  "${SUDO[@]}" apt-get update -q
  "${SUDO[@]}" apt-get install -y -q --no-install-recommends nodejs npm
fi

cd "$root/web"
stamp=node_modules/.package-lock.json
if [[ -f $stamp && $stamp -nt package-lock.json && -d node_modules/three && -d node_modules/draco3d && -d node_modules/gltf-validator ]]; then
  echo "install-web-deps: web/node_modules up to date"
  exit 0
fi
echo "install-web-deps: npm ci in web/"
npm ci --no-audit --no-fund
