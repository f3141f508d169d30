#!/usr/bin/env bash
# Build trhbench's wheel from the checkout's files, install it into a fresh virtualenv outside the
# checkout (core dependencies only, no simulator), and run `bench list` and one quick case there.
# Usage: scripts/check-wheel.sh [PYTHON]   (default .venv/bin/python; needs PyPI or a pip cache)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
py="${1:-$root/.venv/bin/python}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
step() { printf '%s check-wheel: %s\n' "$(date +%T)" "$*"; }

# a copy of the tracked and untracked-but-not-ignored files: stale build/ output never reaches the wheel
step "copying the source tree"
mkdir "$tmp/src"
if git -C "$root" rev-parse --git-dir > /dev/null 2>&1; then
    (cd "$root" && git ls-files -z -co --exclude-standard | xargs -0 tar --ignore-failed-read -cf - 2>/dev/null)
else  # an unpacked source archive
    tar -C "$root" --exclude=./.venv --exclude=./build --exclude=./runs --exclude='*.egg-info' -cf - .
fi | tar -xf - -C "$tmp/src"

step "building the wheel (isolated build, setuptools pinned by constraints.txt)"
"$py" -m pip wheel "$tmp/src" --no-deps --quiet --build-constraint "$root/constraints.txt" -w "$tmp/dist"
wheel=("$tmp"/dist/trhbench-*.whl)

step "installing $(basename "${wheel[0]}") into a fresh virtualenv"
"$py" -m venv --without-pip "$tmp/venv"
"$py" -m pip --python "$tmp/venv/bin/python" install --quiet -c "$root/constraints.txt" "${wheel[0]}"

# the checkout must not be importable: run from the temporary directory with a clean environment
cd "$tmp"
unset PYTHONPATH TRHBENCH_BACKENDS
"$tmp/venv/bin/python" -c 'import trhbench, sys; sys.exit("imported from the checkout" if "site-packages" not in trhbench.__file__ else 0)'

step "bench list"
"$tmp/venv/bin/bench" list | tee "$tmp/list.txt"
for name in $("$py" -c 'from trhbench.backends.registry import BUILTIN; print(*BUILTIN)'); do
    grep -q "^  $name " "$tmp/list.txt" || { echo "check-wheel: bench list lacks backend $name" >&2; exit 1; }
done

step "bench run --scenario fold_inflation --backend analytic --quick"
"$tmp/venv/bin/bench" run --scenario fold_inflation --backend analytic --quick --out "$tmp/run" > /dev/null
test -s "$tmp/run/results.json" || { echo "check-wheel: no results.json written" >&2; exit 1; }
"$tmp/venv/bin/python" - "$tmp/run/results.json" <<'EOF'
import json, sys
doc = json.load(open(sys.argv[1]))
assert doc["records"] and all(r["status"] == "ok" for r in doc["records"]), [r["status"] for r in doc["records"]]
assert doc["manifest"]["commit"] is None, "an installed trhbench has no git commit"
EOF
step "bench report --publish"
"$tmp/venv/bin/bench" report "$tmp/run" --publish "$tmp/published" > /dev/null
test -s "$tmp/published/summary.md" || { echo "check-wheel: bench report --publish wrote no summary" >&2; exit 1; }
step "ok"
