#!/usr/bin/env bash
# qtraj plot on one trajectory of each model kind (produced here with qtraj solve), a comparison,
# an MPC run through a qtraj-server on loopback, PNG/SVG/PDF output; and clear failures on a
# file that is not a trajectory and on a missing file.
# Usage: test_plot.sh QTRAJ QTRAJ_SERVER SOURCE_DIR WORK_DIR DOMAIN
set -uo pipefail
qtraj=$1 server=$2 src=$3 work=$4 domain=$5
rm -rf "$work" && mkdir -p "$work"
failures=0
fail() { echo "FAIL: $*"; failures=$((failures + 1)); }

# PNG: the 8-byte signature, an IHDR of at least 600 x 300 pixels, and more than 20 kB.
check_png() {
  local f=$1
  [ -s "$f" ] || { fail "$f: missing or empty"; return; }
  local sig size w h
  sig=$(head -c 8 "$f" | od -An -tx1 | tr -d ' \n')
  [ "$sig" = "89504e470d0a1a0a" ] || { fail "$f: not a PNG (signature $sig)"; return; }
  w=$((16#$(dd if="$f" bs=1 skip=16 count=4 2>/dev/null | od -An -tx1 | tr -d ' \n')))
  h=$((16#$(dd if="$f" bs=1 skip=20 count=4 2>/dev/null | od -An -tx1 | tr -d ' \n')))
  size=$(stat -c %s "$f")
  [ "$w" -ge 600 ] && [ "$h" -ge 300 ] || fail "$f: only $w x $h pixels"
  [ "$size" -gt 20000 ] || fail "$f: only $size bytes"
  echo "ok   $f: PNG $w x $h, $size bytes"
}

solve() {  # solve NAME: examples/paper/NAME.json -> $work/NAME.json
  "$qtraj" solve "$src/examples/paper/$1.json" -o "$work/$1.json" --quiet || fail "qtraj solve $1 (exit $?)"
}

# One trajectory of each model kind, plotted to PNG.
for name in quadrotor_vertical_10m_obstacles pendulum_swing_up manipulator_reach_5m; do
  solve "$name"
  "$qtraj" plot "$work/$name.json" -o "$work/$name.png" --dpi 60 || fail "qtraj plot $name (exit $?)"
  check_png "$work/$name.png"
done
# The trajectory file reports the bounds plotted (one entry per state and control).
python3 - "$work/quadrotor_vertical_10m_obstacles.json" <<'PY' || fail "bounds section of the trajectory file"
import json, sys
j = json.load(open(sys.argv[1]))
b = j["bounds"]
assert len(b["state_lower"]) == len(j["state_names"]) == len(b["state_upper"]), b
assert len(b["control_lower"]) == len(j["control_names"]) == len(b["control_upper"]), b
i = j["state_names"].index("V1")
assert b["state_lower"][i] == 50 and b["state_upper"][i] == 300, b
assert b["state_lower"][0] is None, b  # x is unbounded
PY

# Moving obstacles (a constant velocity; a path of centres): their centre tracks are drawn.
python3 - "$work/quadrotor_vertical_10m_obstacles.json" "$work/moving.json" <<'PY' || fail "moving obstacles"
import json, sys
j = json.load(open(sys.argv[1]))
j["obstacles"][0]["velocity"] = [0.3, -0.5, 0.2]
j["obstacles"][1]["path"] = {"t": [0, 4, 8], "center": [[-0.3, 0.1, 6.5], [-2, -3, 6.5], [-0.3, -6, 7]]}
json.dump(j, open(sys.argv[2], "w"))
PY
"$qtraj" plot "$work/moving.json" -o "$work/moving.png" --dpi 60 || fail "qtraj plot, moving obstacles (exit $?)"
check_png "$work/moving.png"

# SVG and PDF.
f=$work/pendulum_swing_up.svg
"$qtraj" plot "$work/pendulum_swing_up.json" -o "$f" || fail "qtraj plot to SVG (exit $?)"
if [ "$(stat -c %s "$f" 2>/dev/null || echo 0)" -gt 20000 ] && grep -q "<svg" "$f"; then echo "ok   $f: SVG"
else fail "$f: not a non-empty SVG"; fi
f=$work/manipulator_reach_5m.pdf
"$qtraj" plot "$work/manipulator_reach_5m.json" -o "$f" || fail "qtraj plot to PDF (exit $?)"
if [ "$(head -c 5 "$f" 2>/dev/null)" = "%PDF-" ] && tail -c 16 "$f" | grep -q "%%EOF" &&
   [ "$(stat -c %s "$f")" -gt 10000 ]; then echo "ok   $f: PDF"
else fail "$f: not a non-empty PDF"; fi

# Two trajectories overlaid.
solve pendulum_stabilization
"$qtraj" plot --compare "$work/pendulum_swing_up.json" "$work/pendulum_stabilization.json" \
  -o "$work/compare.png" --dpi 60 || fail "qtraj plot --compare (exit $?)"
check_png "$work/compare.png"

# An MPC run (3 s of closed loop) through a server on this test's own loopback domain.
"$server" --domain "$domain" --id plot-test --workers 1 > "$work/server.log" 2>&1 &
server_pid=$!
trap 'kill "$server_pid" 2>/dev/null; wait "$server_pid" 2>/dev/null' EXIT
sleep 1
if "$qtraj" mpc "$src/tests/dds/tasks/mpc_quadrotor.json" --domain "$domain" --duration 3 --timeout 10 \
     -o "$work/mpc.json" --quiet; then
  "$qtraj" plot "$work/mpc.json" -o "$work/mpc.png" --dpi 60 || fail "qtraj plot of an MPC run (exit $?)"
  check_png "$work/mpc.png"
else
  fail "qtraj mpc (exit $?); server log: $(tail -3 "$work/server.log")"
fi
kill "$server_pid" 2>/dev/null; wait "$server_pid" 2>/dev/null; trap - EXIT

# Failures: exit code 2, a message naming the problem, no figure written.
expect_failure() {  # expect_failure FILE PATTERN
  local out="$work/bad.png" err code
  rm -f "$out"
  err=$("$qtraj" plot "$1" -o "$out" 2>&1 >/dev/null); code=$?
  [ "$code" -eq 2 ] || fail "qtraj plot $1: exit $code, expected 2"
  echo "$err" | grep -q "$2" || fail "qtraj plot $1: message '$err' lacks '$2'"
  [ ! -e "$out" ] || fail "qtraj plot $1 wrote $out"
  echo "ok   $1 refused: $err"
}
expect_failure "$src/examples/paper/quadrotor_flip.json" "is not a trajectory file"
echo '{"format": "something-else"}' > "$work/other.json"
expect_failure "$work/other.json" "is not a trajectory file"
echo 'not json' > "$work/text.json"
expect_failure "$work/text.json" "not JSON"
expect_failure "$work/does-not-exist.json" "cannot read .*does-not-exist.json"

[ "$failures" -eq 0 ] && echo "all plot checks passed" || { echo "$failures failure(s)"; exit 1; }
