#!/usr/bin/env bash
# The project's test command: every crate, release build (the geometry tests do real work).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo test --workspace --release --locked "$@"
