#!/usr/bin/env bash
# The wheel as a user gets it: build it from the checkout's tracked files, check what it holds,
# install it NON-editable (with its dependencies, from its own metadata) into a fresh venv
# outside the checkout, and run from outside the checkout what reads shipped files:
# `rehearse demo`, `rehearse plan`, a record preset and `rehearse cues demo`.
# Exits non-zero on the first thing that fails. Usage: .ci/wheel-check.sh [WORKDIR]
# (default: a new temporary folder, removed afterwards; a given WORKDIR is kept for inspection).
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
PYTHON="${PYTHON:-python3}"   # the interpreter the fresh venv is made from (as the Makefile's)
BUILD_PY="$REPO/.venv/bin/python"
[ -x "$BUILD_PY" ] || BUILD_PY="$PYTHON"

if [ $# -ge 1 ]; then WORK="$1"; mkdir -p "$WORK"; else
  WORK="$(mktemp -d "${TMPDIR:-/tmp}/rehearse-wheel.XXXXXX")"; trap 'rm -rf "$WORK"' EXIT
fi
case "$WORK/" in "$REPO"/*) echo "wheel-check: $WORK is inside the checkout" >&2; exit 2 ;; esac
unset PYTHONPATH  # nothing of the checkout may leak into the installed run
t0=$SECONDS
step() { printf '[wheel-check %4ds] %s\n' $((SECONDS - t0)) "$*"; }

# 1. Build from a copy of the source files (tracked and not ignored; on a clean clone, the clone),
# so no build/ or egg-info is left in the checkout. WHEEL_CHECK_REF=HEAD builds a commit instead.
rm -rf "$WORK/src" "$WORK/dist"; mkdir -p "$WORK/src" "$WORK/dist"
if [ -n "${WHEEL_CHECK_REF:-}" ]; then
  step "building the wheel from $WHEEL_CHECK_REF"
  git -C "$REPO" archive "$WHEEL_CHECK_REF" | tar -C "$WORK/src" -xf -
elif git -C "$REPO" rev-parse --git-dir >/dev/null 2>&1; then
  step "building the wheel from the checkout's source files"
  git -C "$REPO" ls-files -z --cached --others --exclude-standard \
    | (cd "$REPO" && tar --null --ignore-failed-read -T - -cf - 2>/dev/null) | tar -C "$WORK/src" -xf -
else  # an unpacked source archive: everything but what the Makefile and the demo create
  step "building the wheel from the source tree"
  tar -C "$REPO" --exclude-vcs --exclude=./.venv --exclude=./build --exclude=./dist --exclude=./demo-out \
    --exclude='*.egg-info' --exclude=__pycache__ -cf - . | tar -C "$WORK/src" -xf -
fi
"$BUILD_PY" -m pip wheel -q --no-deps -w "$WORK/dist" "$WORK/src" >"$WORK/build.log" 2>&1 \
  || { cat "$WORK/build.log" >&2; exit 1; }
WHEEL="$(ls "$WORK"/dist/rehearse-*.whl)"

# 2. What the wheel holds: only `rehearse` at the top, and the shipped config and data inside it.
step "checking $(basename "$WHEEL")"
"$BUILD_PY" - "$WHEEL" "$WORK/src" <<'EOF'
import sys, zipfile
from pathlib import Path

wheel, src = zipfile.ZipFile(sys.argv[1]), Path(sys.argv[2])
names = set(wheel.namelist())
tops = {n.split("/")[0] for n in names}
info = next(t for t in tops if t.endswith(".dist-info"))
problems = [f"top-level {t!r} in the wheel" for t in sorted(tops - {"rehearse", info})]
top_level = wheel.read(f"{info}/top_level.txt").decode().split() if f"{info}/top_level.txt" in names else []
if top_level not in ([], ["rehearse"]):
    problems.append(f"top_level.txt names {top_level}")
want = {f"rehearse/config_files/{p.relative_to(src / 'config')}" for p in (src / "config").rglob("*.toml")}
want |= {f"rehearse/drivers/{p.relative_to(src / 'rehearse' / 'drivers')}" for p in (src / "rehearse" / "drivers").rglob("*.py")}
want |= {f"rehearse/{p.relative_to(src / 'rehearse')}" for p in (src / "rehearse" / "data").rglob("*") if p.is_file()}
want |= {"rehearse/show/show.schema.json", "rehearse/config_files/__init__.py"}
problems += [f"missing from the wheel: {n}" for n in sorted(want - names)]
if not any(n.startswith("rehearse/config_files/mocap/") for n in names) or len(want) < 20:
    problems.append("no mocap presets in the wheel")
requires = [l for l in wheel.read(f"{info}/METADATA").decode().splitlines() if l.startswith("Requires-Dist:")]
if not any("numpy" in r for r in requires):
    problems.append("METADATA lists no dependencies")
print("\n".join(problems) or f"  {len(names)} files; top level: rehearse; config, drivers and data inside")
sys.exit(1 if problems else 0)
EOF

# 3. A fresh venv outside the checkout; the wheel's own metadata pulls in its dependencies
# (--no-compile: byte-compiling all of SciPy and Qt up front would double the install time).
step "installing into a fresh venv"
rm -rf "$WORK/venv"
"$PYTHON" -m venv "$WORK/venv"
"$WORK/venv/bin/python" -m pip install -q --no-compile "$WHEEL" >"$WORK/install.log" 2>&1 \
  || { cat "$WORK/install.log" >&2; exit 1; }
"$WORK/venv/bin/python" -m pip check
BIN="$WORK/venv/bin"
RUN="$WORK/run"; rm -rf "$RUN"; mkdir -p "$RUN"; cd "$RUN"

step "importing from the installed wheel"
"$BIN/python" - "$WORK/venv" <<'EOF'
import importlib.util, sys
from pathlib import Path

import rehearse, rehearse.drivers, rehearse.drivers.osc_mocap  # noqa: E401
from rehearse.config import CONFIG_FILES, DEFAULT_PATH

venv = Path(sys.argv[1]).resolve()
for mod in (rehearse, rehearse.drivers):
    assert venv in Path(mod.__file__).resolve().parents, f"{mod.__name__} from {mod.__file__}, not the wheel"
assert venv in CONFIG_FILES.resolve().parents and DEFAULT_PATH.is_file(), CONFIG_FILES
generic = [n for n in ("drivers", "config", "config_files") if importlib.util.find_spec(n) is not None]
assert not generic, f"generic top-level names installed: {generic}"
print(f"  rehearse {rehearse.__version__} from {Path(rehearse.__file__).parent}")
EOF

step "rehearse demo --out demo (about 80 s on two cores)"
"$BIN/rehearse" demo --out demo >demo.log 2>&1 || { tail -40 demo.log >&2; exit 1; }
for f in show.json timeline.json click.mid song-sections.mid steps studio synth/synth-report.json cues/cue-log.jsonl; do
  [ -e "demo/$f" ] || { echo "demo wrote no $f" >&2; tail -20 demo.log >&2; exit 1; }
done
step "demo done"

step "rehearse plan demo/show.json --json"
cp demo/show.json plan-show.json
"$BIN/rehearse" plan plan-show.json --json >plan.json
"$BIN/python" - <<'EOF'
import json

plan = json.load(open("plan.json"))
assert len(plan["dancers"]) == 8 and len(plan["measures"]) > 1, "plan --json: no dancers or measures"
print(f"  {len(plan['dancers'])} dancers, {len(plan['measures']) - 1} measures, {len(plan['warnings'])} warnings")
EOF

step "rehearse record with ?preset=kinectv2 (the preset found in the installed config)"
CLIP="$("$BIN/python" -c 'from rehearse.config import BUNDLED_DATA; print(BUNDLED_DATA / "bvh" / "cmu_12_01_walk.bvh")')"
"$BIN/rehearse" record --bpm 240 --measures 1 --count-in 1 --source "sim://$CLIP?preset=kinectv2" \
  --take kin1 --library lib >record.log 2>&1 || { cat record.log >&2; exit 1; }
grep -q "1 clip(s)" record.log || { echo "record made no clip" >&2; cat record.log >&2; exit 1; }
if "$BIN/rehearse" record --bpm 240 --measures 1 --source "sim://$CLIP?preset=vicon" --take x --library lib \
    >unknown.log 2>&1; then echo "an unknown preset was accepted" >&2; exit 1; fi
grep -q "kinectv2, natnet, osceleton, rehearse" unknown.log \
  || { echo "the unknown preset's message does not list the shipped presets:" >&2; cat unknown.log >&2; exit 1; }

step "rehearse cues demo demo/show.json (with the shipped demo rig)"
"$BIN/rehearse" cues demo demo/show.json --out cues >cues.log 2>&1 || { cat cues.log >&2; exit 1; }
# The demo rig's moving heads (DMX 101 and 121) point at the dancers' marks; without the rig they stay dark.
"$BIN/python" - "$("$BIN/python" -c 'from rehearse.config import DEVICE_RIGS; print(DEVICE_RIGS / "demo-rig.toml")')" <<'EOF'
import json, sys, tomllib

rig = tomllib.load(open(sys.argv[1], "rb"))
# a head names a patched fixture (its address is the fixture's) or, the older way, gives its own address
heads = [h["address"] if "address" in h else rig["fixtures"][h["fixture"]]["address"] for h in rig["heads"]]
text = open("cues/dmx-trace.jsonl").read()
rows = [json.loads(line) for line in text.splitlines() if line.strip()]
assert rows, "cues demo wrote an empty DMX trace"
touched = {int(ch) for r in rows for ch in r["channels"]}  # 1-based channels set non-zero
missing = [a for a in heads if not any(a <= c < a + 16 for c in touched)]
assert not missing, f"no DMX for the demo rig's moving heads at {missing} (touched {sorted(touched)[:12]}...)"
print(f"  {len(rows)} DMX changes; the rig's heads at {heads} moved")
EOF
step "all passed"
