#!/usr/bin/env bash
# Install the pinned torch into a Python environment, before the project, so nothing pulls another build.
#
#   scripts/install_torch.sh PYTHON VERSION [INDEX]
#
# Where torch comes from, first match wins:
#   INDEX = a URL     that pip index (e.g. a CUDA build's index), `torch==VERSION` from it
#   INDEX = pypi      PyPI's own torch==VERSION (on Linux x86_64, the CUDA build: several GB)
#   INDEX empty       - a CPU build VERSION+cpu that pip's own configuration already offers (a wheel in a
#                       find-links folder or a mirror, as on the project's CI machines): that one;
#                     - else, when `nvidia-smi` lists a GPU: PyPI's own build (CUDA);
#                     - else the CPU build from PyTorch's CPU index (CPU_INDEX below).
# Idempotent: exits early when `import torch` already gives VERSION (any local build label).
set -euo pipefail

PYTHON="${1:?usage: install_torch.sh PYTHON VERSION [INDEX]}"
VERSION="${2:?usage: install_torch.sh PYTHON VERSION [INDEX]}"
INDEX="${3:-}"
CPU_INDEX="https://download.pytorch.org/whl/cpu"

say() { printf 'install_torch: %s\n' "$*" >&2; }
pip() { "$PYTHON" -m pip --quiet --disable-pip-version-check "$@"; }

# The distribution's metadata, not `import torch`: that would warn when numpy is not installed yet.
version_of_torch() { "$PYTHON" -c 'import importlib.metadata as m; print(m.version("torch"))' 2>/dev/null; }

installed="$(version_of_torch || true)"
if [ "${installed%%+*}" = "$VERSION" ]; then
    say "torch $installed already installed for $PYTHON"
    exit 0
fi

if [ "$INDEX" = "pypi" ]; then
    say "torch==$VERSION from PyPI (TORCH_INDEX=pypi)"
    pip install "torch==$VERSION"
elif [ -n "$INDEX" ]; then
    say "torch==$VERSION from $INDEX (TORCH_INDEX)"
    pip install --index-url "$INDEX" "torch==$VERSION"
elif "$PYTHON" -m pip --disable-pip-version-check index versions torch 2>/dev/null | grep -q "[ ,]$VERSION+cpu\b"; then
    say "torch==$VERSION+cpu, the CPU build pip's configuration offers"
    pip install "torch==$VERSION+cpu"
elif command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L 2>/dev/null | grep -q GPU; then
    say "a GPU is present: torch==$VERSION from PyPI (the CUDA build; TORCH_INDEX=$CPU_INDEX for the CPU one)"
    pip install "torch==$VERSION"
else
    say "no GPU: torch==$VERSION, the CPU build, from $CPU_INDEX (TORCH_INDEX=pypi for PyPI's own build)"
    pip install --index-url "$CPU_INDEX" "torch==$VERSION"
fi

installed="$(version_of_torch)"
say "torch $installed installed for $PYTHON"
