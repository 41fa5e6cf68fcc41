#!/usr/bin/env bash
# One entry point for a fresh machine: creates the virtual environment (Python 3.12) on first use,
# installs uamp-drake with its test extras and compiles its numba kernels (`uamp compile`), then runs
#   ./run.sh              the main job (`uamp demo` on the built-in default part)
#   ./run.sh test [ARGS]  the test suite (python -m pytest ARGS)
#   ./run.sh uamp ARGS    any uamp command
# UAMP_VENV selects the environment directory (default .venv beside this script).
set -euo pipefail
cd "$(dirname "$0")"
venv="${UAMP_VENV:-.venv}"

pick_python() {
  if command -v pyenv >/dev/null 2>&1 && PYENV_VERSION=3.12.1 python3.12 --version >/dev/null 2>&1; then
    echo "env PYENV_VERSION=3.12.1 python3.12"
  elif command -v python3.12 >/dev/null 2>&1; then
    echo "python3.12"
  else
    echo "error: Python 3.12 is required (drake >= 1.58 has no wheel for older Pythons)" >&2
    exit 1
  fi
}

if [ ! -x "$venv/bin/python" ]; then
  py=$(pick_python)
  echo "[run.sh] creating $venv with $($py --version)" >&2
  $py -m venv "$venv"
fi
stamp="$venv/.uamp-installed"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "[run.sh] installing uamp-drake and its dependencies into $venv" >&2
  "$venv/bin/python" -m pip install -q --upgrade pip
  "$venv/bin/python" -m pip install -q -e ".[test,distributed]"
  # The numba kernels compile once into numba's cache (in parallel); otherwise the first plan would compile
  # them on first use, in one process, with nothing on the screen but the planning step.
  echo "[run.sh] compiling the numba kernels once (about 1-2 min on 2 idle cores)" >&2
  "$venv/bin/uamp" compile
  touch "$stamp"
fi

cmd="${1:-demo}"
[ $# -gt 0 ] && shift
case "$cmd" in
  test) exec "$venv/bin/python" -m pytest "$@" ;;
  uamp) exec "$venv/bin/uamp" "$@" ;;
  *) exec "$venv/bin/uamp" "$cmd" "$@" ;;
esac
