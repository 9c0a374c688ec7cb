#!/usr/bin/env python3
"""Writes the seed inputs of the fuzz targets (tests/fuzz/corpus/<target>/seed-*).

task:    the task files of examples/ and tests/ (compact), the malformed tasks of
         tests/test_task_format.cpp, a few hand-made broken ones, and tasks with an initial guess
         file (the text after "\\n#qtraj-file\\n" is the file task_dir/guess.json).
request: the same tasks as PlanRequest_ and MpcOpenRequest_ samples, and MpcRequest_ updates
         and closes, encoded the way fuzz_request.cpp reads them with FuzzedDataProvider.
The fuzzers' own finds (scripts/run-fuzzers.sh --merge) sit next to these as hex-named files.
Usage: tests/fuzz/make_seeds.py (from anywhere; rewrites the seed-* files only).
"""
import copy
import glob
import json
import os
import re

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SEP = b"\n#qtraj-file\n"


def compact(obj):
    return json.dumps(obj, separators=(",", ":")).encode()


def merge(base, extra):
    out = copy.deepcopy(base)
    for k, v in extra.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def task_files():
    tasks = {}
    for pattern in ("examples/*/*.json", "tests/tasks/*.json", "tests/dds/tasks/*.json"):
        for path in sorted(glob.glob(os.path.join(ROOT, pattern))):
            with open(path) as f:
                tasks[os.path.splitext(os.path.basename(path))[0]] = json.load(f)
    return tasks


def test_fragments():
    """The JSON literals of tests/test_task_format.cpp: tasks, and fragments merged into a minimal one."""
    minimal = {"model": "quadrotor", "horizon": {"T": 8.0, "intervals": 20}}
    with open(os.path.join(ROOT, "tests/test_task_format.cpp")) as f:
        text = f.read()
    out = []
    for lit in re.findall(r'R"\((.*?)\)"', text, re.S):
        try:
            obj = json.loads(lit)
        except ValueError:
            out.append(lit.encode())  # not JSON (on purpose, or beyond Python's parser): as is
            continue
        if isinstance(obj, dict):
            out.append(compact(obj if "model" in obj else merge(minimal, obj)))
    return out


QUAD_STATES = ["x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz",
               "V1", "V2", "V3", "V4"]
QUAD_CONTROLS = ["dV1", "dV2", "dV3", "dV4"]


def guess_file(nodes=3):
    hover = [0.0] * 12 + [140.0] * 4
    return {"format": "qtraj-trajectory-1", "model": "quadrotor", "state_names": QUAD_STATES,
            "control_names": QUAD_CONTROLS,
            "nodes": {"t": [float(k) for k in range(nodes)], "x": [hover] * nodes,
                      "u": [[0.0] * 4] * (nodes - 1)},
            "parameters": {"T": float(nodes - 1)}}


def handmade(tasks):
    quick = tasks["quick"]
    with_guess = merge(quick, {"initial_guess": {"type": "trajectory", "path": "guess.json"}})
    bad_guess = copy.deepcopy(guess_file())
    bad_guess["nodes"]["t"] = [0.0, 0.0, 1.0]
    return {
        "deep": b"[" * 70 + b"]" * 70,
        "deep_object": b'{"a":' * 70 + b"1" + b"}" * 70,
        "duplicate_key": b'{"model":"quadrotor","model":"quadrotor"}',
        "truncated": compact(quick)[:200],
        "not_utf8": b'{"model":"quad\xff\xferotor","horizon":{"T":8,"intervals":20}}',
        "huge_number": b'{"model":"quadrotor","horizon":{"T":1e999,"intervals":20}}',
        "many_intervals": compact(merge(quick, {"horizon": {"T": 6.0, "intervals": 1000000000}})),
        "guess_same_grid": compact(with_guess) + SEP + compact(guess_file(21)),
        "guess_resampled": compact(with_guess) + SEP + compact(guess_file(3)),
        "guess_bad_times": compact(with_guess) + SEP + compact(bad_guess),
        "guess_not_json": compact(with_guess) + SEP + b"{not json",
        "guess_missing": compact(with_guess),
        "guess_outside": compact(merge(quick, {"initial_guess": {"type": "trajectory", "path": "/etc/passwd"}})),
        "guess_dotdot": compact(merge(quick, {"initial_guess": {"type": "trajectory", "path": "../guess.json"}})),
        "fleet": compact(merge(quick, {"fleet": {"name": "f", "vehicle": "c", "radius": 0.5}})),
        "fleet_bad": compact(merge(quick, {"fleet": {"name": "", "vehicle": "c", "radius": -1}})),
        "urdf": compact(merge(tasks["manipulator_reach_5m"], {"model_options": {
            "urdf": "arm.urdf", "arm_mount": [0, 0, -0.1, 0, 0, 0], "tip_link": "wrist_3_link"}})),
        "urdf_outside": compact(merge(tasks["manipulator_reach_5m"], {"model_options": {"urdf": "../arm.urdf"}})),
        "mpc_quick": compact(merge(quick, {"mpc": {"max_iterations": 2, "control_period": 0.2,
                                                    "disturbances": [{"start": 1, "end": 2, "force": [1, 0, 0]}]}})),
    }


# --- FuzzedDataProvider encoding (fuzz_request.cpp reads the fields in this order) ---

class Input:
    """Front: strings (ConsumeRandomLengthString); back: integers, consumed from the last byte."""

    def __init__(self):
        self.front = b""
        self.back = []  # bytes in the order the provider reads them

    def string(self, s):
        self.front += s.replace(b"\\", b"\\\\") + b"\\\n"

    def bounded(self, s):  # fill_bounded: a selector (15: fill the array) and the string
        self.int_range(0, 15, 0)
        self.string(s)

    def uint(self, value, nbytes):  # read most significant first
        self.back += list(value.to_bytes(nbytes, "big"))

    def int_range(self, lo, hi, value):
        span, n = hi - lo, 0
        while n < 8 and (span >> (8 * n)) > 0:
            n += 1
        self.uint(value - lo, n)

    def signed(self, value, nbytes):
        self.uint(value + (1 << (8 * nbytes - 1)), nbytes)

    def double_int(self, value):  # any_double case 7: an integer in [-2, 700]
        self.int_range(0, 10, 7)
        self.int_range(-2, 700, int(value))

    def double_case(self, case):  # any_double's constants: 0 zero, 1 NaN, 2 inf, 3 -inf, 4 max
        self.int_range(0, 10, case)

    def bytes(self):
        return self.front + bytes(reversed(self.back))


def options(inp, allow_client_paths=False, cap=True, default_budget=False):
    inp.uint(int(allow_client_paths), 1)
    inp.uint(int(cap), 1)
    inp.uint(int(not default_budget), 1)


def plan_request(task, budget=30, max_iterations=0, feedback=True):
    inp = Input()
    inp.int_range(0, 2, 0)
    inp.string(task)
    options(inp)
    inp.uint(0x51, 8)
    inp.signed(1, 8)
    inp.bounded(b"qtraj-fuzz")
    inp.bounded(b"")
    inp.double_int(budget)
    inp.signed(max_iterations, 4)
    inp.uint(int(feedback), 1)
    return inp.bytes()


def open_request(task, state, time_s=0, session=b"v1"):
    inp = Input()
    inp.int_range(0, 2, 1)
    inp.string(task)
    options(inp)
    inp.uint(0x52, 8)
    inp.signed(1, 8)
    inp.bounded(b"qtraj-fuzz")
    inp.bounded(session)
    inp.double_int(time_s)
    inp.int_range(0, 64, len(state))
    for v in state:
        inp.double_int(v)
    inp.bounded(b"")
    inp.signed(2, 4)
    inp.double_int(5)
    return inp.bytes()


def mpc_request(kind, state, time_s=1, session=b"v1", budget_case=None):
    inp = Input()
    inp.int_range(0, 2, 2)
    options(inp)
    inp.uint(0x52, 8)
    inp.signed(2, 8)
    inp.bounded(b"qtraj-fuzz")
    inp.bounded(session)
    inp.int_range(0, 4, 0)
    inp.int_range(0, 2, kind)
    inp.double_int(time_s)
    inp.int_range(0, 64, len(state))
    for v in state:
        inp.double_int(v)
    inp.signed(1, 4)
    if budget_case is None:
        inp.double_int(1)
    else:
        inp.double_case(budget_case)
    return inp.bytes()


def write(target, seeds):
    folder = os.path.join(HERE, "corpus", target)
    os.makedirs(folder, exist_ok=True)
    for old in glob.glob(os.path.join(folder, "seed-*")):
        os.remove(old)
    for name, data in seeds.items():
        with open(os.path.join(folder, "seed-" + name), "wb") as f:
            f.write(data)
    print(f"{target}: {len(seeds)} seeds in {folder}")


def main():
    tasks = task_files()
    task_seeds = {name: compact(t) for name, t in tasks.items()}
    task_seeds.update({f"test_{i:02d}": t for i, t in enumerate(test_fragments())})
    task_seeds.update(handmade(tasks))
    write("task", task_seeds)

    hover = [0] * 12 + [140] * 4
    request_seeds = {}
    for name in ("quick", "slow", "mpc_quadrotor", "pendulum_swing_up", "manipulator_reach_5m",
                 "quadrotor_mpc_obstacles", "quadrotor_time_optimal_6m"):
        request_seeds["plan_" + name] = plan_request(compact(tasks[name]))
    request_seeds["plan_fleet"] = plan_request(task_seeds["fleet"])
    request_seeds["plan_fleet_bad"] = plan_request(task_seeds["fleet_bad"])
    request_seeds["plan_deep"] = plan_request(task_seeds["deep"])
    request_seeds["plan_guess"] = plan_request(compact(merge(tasks["quick"], {"initial_guess": {"type": "trajectory", "path": "guess.json"}})))
    request_seeds["open_mpc_quadrotor"] = open_request(compact(tasks["mpc_quadrotor"]), hover)
    request_seeds["open_fleet"] = open_request(task_seeds["fleet"], hover, time_s=3)
    request_seeds["open_no_state"] = open_request(compact(tasks["mpc_quadrotor"]), [])
    request_seeds["update"] = mpc_request(1, hover)
    request_seeds["close"] = mpc_request(2, [])
    # Found by fuzz_request: a CLOSE's unchecked infinite budget overflowed the pool's deadline.
    request_seeds["close_infinite_budget"] = mpc_request(2, [], budget_case=2)
    request_seeds["update_max_budget"] = mpc_request(1, hover, budget_case=4)
    write("request", request_seeds)


if __name__ == "__main__":
    main()
