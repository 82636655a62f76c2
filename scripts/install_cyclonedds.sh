#!/usr/bin/env bash
# Install cyclonedds-python 0.10.2 (the Cyclone DDS release the G1 speaks) into a Python environment.
#
#   scripts/install_cyclonedds.sh [PYTHON] [--or-note FILE]      PYTHON defaults to .venv/bin/python
#
# --or-note FILE: where the C library is missing and cannot be installed here, write the one-line reason (and how to
# enable DDS) into FILE and exit 0 instead of 3, so an install goes on without DDS; FILE is removed on success.
# `make install` passes .venv/.g1stack-no-dds, which `make demo`, the tests and `g1stack hw list` read.
#
# Why this script: cyclonedds 0.10.2 has no wheel for Python >= 3.11, so pip builds it from source against the C
# library, which it finds through CYCLONEDDS_HOME (include/, lib/, bin/ below one folder). Debian ships that C library
# as cyclonedds-dev 0.10.2 but spread over /usr/include, /usr/lib/<multiarch> and /usr/bin, so we make a folder of
# symlinks that looks like a CMake install prefix and point CYCLONEDDS_HOME at it. cyclonedds 11.x must NOT be used: it
# cannot interoperate with the robot's 0.10 (type-object errors; the 0.10 side crashes).
#
# Idempotent: exits early when `import cyclonedds` already gives 0.10.2. apt-get runs only when the headers are
# missing and we are root; otherwise the script says what to run. Exit status: 0 = installed; 3 = the C library is
# missing and cannot be installed here (no root or no apt-get): `make install` goes on without DDS and says so;
# anything else = a real failure.
set -euo pipefail

CYCLONEDDS_VERSION="0.10.2"
PYTHON="${1:-.venv/bin/python}"
NOTE=""
if [ "${2:-}" = "--or-note" ]; then
    NOTE="${3:?--or-note needs a file}"
fi

say() { printf 'install_cyclonedds: %s\n' "$*" >&2; }
die() { say "error: $*"; exit 1; }

[ -x "$PYTHON" ] || command -v "$PYTHON" >/dev/null 2>&1 || die "no python at '$PYTHON' (pass the venv python as argument)"

installed_version() {
    "$PYTHON" - <<'EOF' 2>/dev/null || true
import importlib.metadata as m
try:
    import cyclonedds.core  # noqa: F401 - the C extension must load, not only the metadata exist
    print(m.version("cyclonedds"))
except Exception:
    pass
EOF
}

current="$(installed_version)"
if [ "$current" = "$CYCLONEDDS_VERSION" ]; then
    say "cyclonedds $current already installed for $PYTHON"
    [ -z "$NOTE" ] || rm -f "$NOTE"
    exit 0
fi
if [ -n "$current" ]; then
    say "found cyclonedds $current for $PYTHON; replacing it with $CYCLONEDDS_VERSION (the robot speaks 0.10.x)"
fi

# -- the C library ---------------------------------------------------------------------------------------------
# A CYCLONEDDS_HOME set by the caller (a Cyclone DDS 0.10.x built from source and installed there) is used as it is;
# otherwise the Debian/Ubuntu package cyclonedds-dev 0.10.x provides the library under /usr.
if [ -n "${CYCLONEDDS_HOME:-}" ]; then
    [ -f "$CYCLONEDDS_HOME/include/dds/dds.h" ] || die "CYCLONEDDS_HOME=$CYCLONEDDS_HOME has no include/dds/dds.h"
    [ -e "$CYCLONEDDS_HOME/lib/libddsc.so" ] || die "CYCLONEDDS_HOME=$CYCLONEDDS_HOME has no lib/libddsc.so"
    HOME_DIR="$CYCLONEDDS_HOME"
else
    if command -v dpkg-architecture >/dev/null 2>&1; then
        MULTIARCH="$(dpkg-architecture -qDEB_HOST_MULTIARCH)"
    elif command -v gcc >/dev/null 2>&1; then
        MULTIARCH="$(gcc -print-multiarch)"
    else
        die "cannot tell the multiarch triplet (no dpkg-architecture, no gcc)"
    fi
    LIBDIR="/usr/lib/${MULTIARCH}"
    if [ ! -f /usr/include/dds/dds.h ] || [ ! -e "${LIBDIR}/libddsc.so" ]; then
        if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
            say "installing the Cyclone DDS C library: apt-get install -y cyclonedds-dev"
            if ! apt-cache show cyclonedds-dev >/dev/null 2>&1; then
                apt-get update -qq
            fi
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq cyclonedds-dev >/dev/null
        else
            say "the Cyclone DDS 0.10 C headers are missing (/usr/include/dds/dds.h) and this is not root. Run:
    sudo apt-get update && sudo apt-get install -y cyclonedds-dev
or build Cyclone DDS 0.10.2 from source, then re-run with CYCLONEDDS_HOME=<its install prefix>."
            if [ -n "$NOTE" ]; then
                echo "DDS is off: the Cyclone DDS 0.10 C library (Debian: cyclonedds-dev) is missing and cannot be \
installed without root; enable it with: sudo apt-get install cyclonedds-dev && make install" > "$NOTE"
                say "going on without DDS ($NOTE says why)"
                exit 0
            fi
            exit 3
        fi
    fi
    [ -f /usr/include/dds/dds.h ] || die "cyclonedds-dev installed but /usr/include/dds/dds.h is missing"
    [ -e "${LIBDIR}/libddsc.so" ] || die "cyclonedds-dev installed but ${LIBDIR}/libddsc.so is missing"

    # A prefix-shaped folder of symlinks inside the environment (cyclonedds records lib/libddsc.so from it).
    PREFIX="$("$PYTHON" -c 'import sys; print(sys.prefix)')"
    HOME_DIR="${PREFIX}/cyclonedds-home"
    mkdir -p "$HOME_DIR"
    ln -sfn /usr/include "$HOME_DIR/include"
    ln -sfn "$LIBDIR" "$HOME_DIR/lib"
    ln -sfn /usr/bin "$HOME_DIR/bin"
fi

# The C library must be 0.10.x too (its version header says which).
c_version="$(sed -n 's/^#define DDS_VERSION "\(.*\)"/\1/p' "$HOME_DIR/include/dds/version.h" 2>/dev/null || true)"
case "$c_version" in
    0.10.*) ;;
    *) die "the Cyclone DDS C library under $HOME_DIR is '${c_version:-of unknown version}'; cyclonedds-python \
$CYCLONEDDS_VERSION needs 0.10.x (build Cyclone DDS 0.10.2 from source, re-run with CYCLONEDDS_HOME=<its prefix>)" ;;
esac

say "building cyclonedds==$CYCLONEDDS_VERSION with CYCLONEDDS_HOME=$HOME_DIR (about 15 s)"
# Its own dependencies (rich-click and what that pulls) at the project's locked versions, where the lock is beside us.
LOCK="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/requirements/lock.txt"
CONSTRAINTS=()
[ -f "$LOCK" ] && CONSTRAINTS=(-c "$LOCK")
CYCLONEDDS_HOME="$HOME_DIR" "$PYTHON" -m pip install --quiet --disable-pip-version-check --no-cache-dir \
    "${CONSTRAINTS[@]}" "cyclonedds==${CYCLONEDDS_VERSION}"

current="$(installed_version)"
[ "$current" = "$CYCLONEDDS_VERSION" ] || die "cyclonedds did not import after the build (got '${current:-nothing}')"
[ -z "$NOTE" ] || rm -f "$NOTE"
say "cyclonedds $current installed for $PYTHON"
