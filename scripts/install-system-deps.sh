#!/usr/bin/env bash
# System packages the `opencv` crate needs to build and link crates/localize: OpenCV 4.6 from
# Debian (headers, libraries, pkg-config files) and clang/libclang for the binding generator.
# Idempotent and non-interactive; run as root (or with sudo) before `cargo build`.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
if dpkg -s libopencv-dev clang libclang-dev >/dev/null 2>&1; then
    echo "libopencv-dev, clang and libclang-dev are already installed"
    exit 0
fi
$SUDO apt-get update
$SUDO apt-get install -y --no-install-recommends libopencv-dev clang libclang-dev
