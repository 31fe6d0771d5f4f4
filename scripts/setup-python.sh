#!/usr/bin/env bash
# Builds the `boxoverlap` Python package (python/: maturin + PyO3 over the geometry, scenes
# and boxes crates, an abi3 wheel) and installs it into .venv with what its tests use
# (NumPy, SciPy, Pillow, kapture to read the pairs files back, and pycolmap to write COLMAP
# models for the round trips). The same as README's
# `pip install ./python`; CARGO_TARGET_DIR keeps the Rust build between runs.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
venv=.venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip install --disable-pip-version-check --no-warn-conflicts --no-input --quiet)
"${pip[@]}" "numpy>=1.21" "scipy>=1.10" "pillow>=10" "kapture==1.1.12" "pycolmap==4.2.1" "pytest==9.2.0"
# tests/python/test_torch.py runs boxoverlap.torch in the torch the CLI links and trains
# from the converted Lite0 weights: both come from setup-libtorch.sh (a no-op once done).
if ! { [ -f "$venv/weights/efficientnet-lite0.safetensors" ] && "$venv/bin/python" -c 'import torch' 2>/dev/null; }; then
    bash scripts/setup-libtorch.sh
fi
CARGO_TARGET_DIR="$PWD/target-python" "${pip[@]}" --force-reinstall --no-deps ./python
"$venv/bin/python" -c 'import boxoverlap; print("boxoverlap", boxoverlap.__version__, "installed in .venv")'
