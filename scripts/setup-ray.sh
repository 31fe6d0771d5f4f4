#!/usr/bin/env bash
# Ray (core only, pinned PyPI wheel ray==2.61.0) and pytest, installed into the project-local
# virtualenv `.venv`, for scripts/ray_overlap.py (ground truth sharded over a Ray cluster) and
# its test tests/python/test_ray_overlap.py. Core Ray is enough: tasks, `ray start`/`ray stop`;
# the dashboard extras (`ray[default]`) are not needed and are left out. The virtualenv is
# shared with scripts/setup-libtorch.sh: it is created here only when missing, never removed,
# and packages already in it are kept. Idempotent: a second run only checks. Non-interactive.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ray_version=2.61.0
pytest_version=9.2.0
venv=.venv
stamp="$venv/.boxoverlap-ray-$ray_version"
if [ -f "$stamp" ] && "$venv/bin/python" -c "import ray, pytest; assert ray.__version__ == '$ray_version'" 2>/dev/null; then
    echo "ray $ray_version is installed in $venv"
    exit 0
fi
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --disable-pip-version-check --no-warn-conflicts --no-input --quiet \
    --only-binary=ray "ray==$ray_version" "pytest==$pytest_version"
"$venv/bin/python" -c 'import ray, pytest; print("ray", ray.__version__, "pytest", pytest.__version__)'
test -x "$venv/bin/ray"
touch "$stamp"
