#!/usr/bin/env bash
# Build the wheel, check it with twine, install it alone in a fresh venv (no checkout on the
# path) and run the README's drop-in example there: what a library user gets from the package.
#   bash scripts/check_wheel.sh            (a few minutes: the venv installs torch and TorchRL)
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
python -m build --wheel --outdir "$WORK/dist" "$ROOT" > "$WORK/build.log"
python -m twine check "$WORK"/dist/*.whl
python -m venv "$WORK/venv"
"$WORK/venv/bin/python" -m pip install -q -c "$ROOT/constraints.txt" "$WORK"/dist/*.whl
cp "$ROOT/README.md" "$WORK/README_example.md"
cd "$WORK"  # not the checkout: the installed wheel is what imports
"$WORK/venv/bin/python" -c "import torchrl_gamma, sys; assert 'site-packages' in torchrl_gamma.__file__, torchrl_gamma.__file__"
"$WORK/venv/bin/python" -m doctest README_example.md && echo "wheel OK: installed alone, the README example runs"
