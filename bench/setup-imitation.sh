#!/usr/bin/env bash
# Bench-only environment with imitation's tabular MCE-IRL (bench/solver.py compares with it).
# It sees the main venv's torch 2.13.0 (CPU) through a .pth file; imitation and the few
# modules mce_irl imports are installed without their dependencies, so no CUDA torch and no
# second torch are pulled in. Versions: bench/requirements-imitation.txt.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
venv="$here/.venv-imitation"
main_py="$root/.venv/bin/python"
test -x "$main_py" || { echo "setup-imitation: $main_py missing: run 'make venv' first" >&2; exit 1; }
test -x "$venv/bin/python" || python3 -m venv "$venv"
site="$("$main_py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
vsite="$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
echo "$site" > "$vsite/main-venv.pth"
"$venv/bin/pip" install -q --no-deps -r "$here/requirements-imitation.txt"
"$venv/bin/python" -c 'import imitation.algorithms.mce_irl' && echo "imitation ready in $venv"
