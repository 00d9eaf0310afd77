#!/bin/sh
# configs/systemd/holocap.service passes `systemd-analyze verify` (reliability.md §8.7, G10) with
# ExecStart pointed at this build's holocap (the shipped unit names /usr/local/bin/holocap, which
# need not exist at test time), and keeps the settings issue #8 asks for. Any warning fails:
# systemd-analyze exits 0 on an unknown or malformed setting and only prints it.
# Usage: systemd_unit_test.sh UNIT HOLOCAP_BINARY SCRATCH_DIR
set -eu
unit=$1 holocap=$2 dir=$3
mkdir -p "$dir"
copy="$dir/holocap.service"
sed "s|/usr/local/bin/holocap|$holocap|" "$unit" > "$copy"
for want in '^Type=notify$' '^WatchdogSec=' '^Restart=on-failure$' '^NotifyAccess=main$' "^ExecStart=$holocap supervise --config "; do
  grep -q "$want" "$copy" || { echo "holocap.service: no line matching '$want'" >&2; exit 1; }
done
command -v systemd-analyze >/dev/null || { echo "systemd-analyze not found (apt-get install systemd)" >&2; exit 1; }
out=$(cd "$dir" && systemd-analyze verify "$copy" 2>&1) || { echo "$out" >&2; exit 1; }
if [ -n "$out" ]; then echo "systemd-analyze verify warned:" >&2; echo "$out" >&2; exit 1; fi
# The check itself can fail: a bad value must produce a warning.
sed 's|^Type=notify$|Type=notifyy|' "$copy" > "$dir/broken.service"
bad=$(cd "$dir" && systemd-analyze verify "$dir/broken.service" 2>&1 || true)
[ -n "$bad" ] || { echo "systemd-analyze verify did not flag Type=notifyy; the check is blind" >&2; exit 1; }
echo "holocap.service: systemd-analyze verify clean ($(systemd-analyze --version | head -1))"
