#!/usr/bin/env bash
# Debian/Ubuntu libraries open3d 0.20 loads at import time (libusb-1.0, libgomp), installed only if missing;
# with --test also Chromium, which renders the batch report page in its test (best effort: that test skips with
# a reason when Chromium cannot be had).
set -euo pipefail
missing=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || missing+=(libusb-1.0-0)
ldconfig -p 2>/dev/null | grep -q 'libgomp.so.1' || missing+=(libgomp1)
optional=()
[ "${1:-}" = "--test" ] && ! command -v chromium >/dev/null 2>&1 && optional+=(chromium)
[ ${#missing[@]} -eq 0 ] && [ ${#optional[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  [ ${#missing[@]} -gt 0 ] && echo "cloudgrid: please install ${missing[*]} (needed by open3d)" >&2
  exit 0
fi
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
[ ${#missing[@]} -gt 0 ] && $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
if [ ${#optional[@]} -gt 0 ]; then
  $SUDO apt-get install -y -qq --no-install-recommends "${optional[@]}" >/dev/null \
    || echo "cloudgrid: could not install ${optional[*]}; the tests that need it will skip" >&2
fi
exit 0
