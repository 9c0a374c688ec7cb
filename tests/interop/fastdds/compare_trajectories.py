#!/usr/bin/env python3
"""Compare two qtraj trajectory files (format qtraj-trajectory-1): the solver status, iteration
count, horizon and the node states and controls must agree to --tol (absolute, scaled by
max(1, |value|)); prints the largest difference and whether the nodes are bit-identical.
Exit 0 when they agree, 1 when they differ, 2 on unreadable input.

  compare_trajectories.py A.json B.json [--tol 1e-12]
  compare_trajectories.py --self-test A.json   (a perturbed copy of A must be found different)
"""
import copy
import json
import sys


def flat(rows):
    return [v for row in rows for v in row]


def compare(a, b, tol):
    problems = []
    for key in ("status", "iterations"):
        if a["solver"].get(key) != b["solver"].get(key):
            problems.append(f"solver.{key}: {a['solver'].get(key)} vs {b['solver'].get(key)}")
    worst, identical, count = 0.0, True, 0
    for part in ("t", "x", "u"):
        va, vb = a["nodes"][part], b["nodes"][part]
        fa = flat(va) if va and isinstance(va[0], list) else list(va)
        fb = flat(vb) if vb and isinstance(vb[0], list) else list(vb)
        if len(va) != len(vb) or len(fa) != len(fb):
            problems.append(f"nodes.{part}: {len(va)} vs {len(vb)} rows, {len(fa)} vs {len(fb)} values")
            continue
        for x, y in zip(fa, fb):
            count += 1
            identical = identical and x == y
            d = abs(x - y) / max(1.0, abs(x), abs(y))
            worst = max(worst, d)
    if count == 0:
        problems.append("no node values to compare")
    ta, tb = a.get("parameters", {}).get("T"), b.get("parameters", {}).get("T")
    if ta is None or tb is None or abs(ta - tb) > tol * max(1.0, abs(ta)):
        problems.append(f"parameters.T: {ta} vs {tb}")
    if worst > tol:
        problems.append(f"nodes differ: largest relative difference {worst:.3e} > {tol:.1e}")
    return problems, worst, identical, count


def main(argv):
    tol = 1e-12
    if "--tol" in argv:
        i = argv.index("--tol")
        tol = float(argv[i + 1])
        del argv[i:i + 2]
    try:
        if argv[1:2] == ["--self-test"]:
            a = json.load(open(argv[2]))
            b = copy.deepcopy(a)
            row = b["nodes"]["u"][len(b["nodes"]["u"]) // 2]
            row[0] += 1e-9 * max(1.0, abs(row[0]))
            problems, _, _, _ = compare(a, b, tol)
            if not problems:
                print("FAIL: a control perturbed by 1e-9 went unnoticed")
                return 1
            print("self-test   a perturbed control is found: " + problems[0])
            return 0
        a, b = json.load(open(argv[1])), json.load(open(argv[2]))
    except (OSError, ValueError, IndexError, KeyError) as e:
        print(f"FAIL: cannot read the trajectories: {e}")
        return 2
    try:
        problems, worst, identical, count = compare(a, b, tol)
    except (KeyError, TypeError) as e:
        print(f"FAIL: not a trajectory file: missing {e}")
        return 2
    print(f"compare     status {a['solver']['status']} / {b['solver']['status']}, "
          f"iterations {a['solver']['iterations']} / {b['solver']['iterations']}, {count} node values: "
          f"{'bit-identical' if identical else f'largest relative difference {worst:.3e}'}")
    for p in problems:
        print("FAIL: " + p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
