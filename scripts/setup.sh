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
# openssl: tests/test_gateway_protocol.py checks the IWGP/2 test vectors with an independent HMAC
if ! command -v openssl >/dev/null; then
  apt-get update -qq
  apt-get install -y -qq openssl >/dev/null
fi
# a C compiler: the master's native stepper (setup.py extension iwip_fmu.native._cstep) and the FMUs' loader
if ! command -v cc >/dev/null; then
  apt-get update -qq
  apt-get install -y -qq gcc libc6-dev >/dev/null
fi
# make: firmware/ (the C bench) is built with make -C firmware
if ! command -v make >/dev/null; then
  apt-get update -qq
  apt-get install -y -qq make >/dev/null
fi
# the bench as Cortex-M firmware (firmware/port/mps2, make -C firmware mps2 / mcu-check): the Arm
# cross compiler with newlib, and QEMU to boot the image (tests/test_firmware_mcu.py)
if ! command -v arm-none-eabi-gcc >/dev/null || [ ! -d /usr/lib/arm-none-eabi/newlib ] \
   || ! command -v qemu-system-arm >/dev/null; then
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends gcc-arm-none-eabi libnewlib-arm-none-eabi \
    qemu-system-arm >/dev/null
fi
# Portable FMUs (tests/test_portability.py): the win64 loader is cross-compiled with mingw-w64, checked under wine
# tests/test_hosts_exit.py: valgrind and strace on the FMUs hosted by C threads and by ecospy/libcosim
if ! command -v valgrind >/dev/null || ! command -v strace >/dev/null; then
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends valgrind strace >/dev/null
fi
# tests/test_package.py: the wheel's manylinux policy
command -v auditwheel >/dev/null || python3 -m pip install -q --disable-pip-version-check auditwheel
if ! command -v x86_64-w64-mingw32-gcc >/dev/null || ! command -v wine >/dev/null; then
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends gcc-mingw-w64-x86-64 wine wine64 >/dev/null
fi
# pyenv's CPython 3.10, 3.12, 3.13 host the FMUs in the matrix: numpy and fmpy (fmpy leg), tomli (the master on 3.10)
# the project after the compilers: its build (setup.py) prebuilds the FMUs' loaders with gcc and mingw
python3 -m pip install -q --disable-pip-version-check -e '.[test,interop,sweep]'
for d in "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.1[023].*; do
  [ -x "$d/bin/python3" ] || continue
  pkgs="numpy fmpy==0.3.32"; mods="numpy, fmpy"
  case "$(basename "$d")" in 3.10.*) pkgs="$pkgs tomli"; mods="$mods, tomli";; esac
  "$d/bin/python3" -c "import $mods" 2>/dev/null || "$d/bin/python3" -m pip install -q --disable-pip-version-check $pkgs
done
