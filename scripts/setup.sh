#!/usr/bin/env bash
# Set up a fresh machine: Debian packages the third-party FMI tools need, then the project
# (editable) with every optional group. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
export DEBIAN_FRONTEND=noninteractive
if ! ldconfig -p 2>/dev/null | grep -q libtbb.so.12; then
  apt-get update -qq
  apt-get install -y -qq libtbb12 >/dev/null   # ecos (ecospy's native CLI) links it
fi
python3 -m pip install -q --disable-pip-version-check -e '.[test,interop,sweep]'
