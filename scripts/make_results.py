#!/usr/bin/env python3
"""Regenerates docs/results.md: solves every examples/paper/*.json with `qtraj solve`, runs the
examples with an "mpc" section in closed loop through a local qtraj-server (loopback), plots each
result with `qtraj plot` into docs/results/, and writes the page with qtraj's figures beside the
paper's.
Started by scripts/make-results.sh (which builds what it needs first)."""
import argparse
import datetime
import glob
import json
import os
import platform
import re
import signal
import subprocess
import sys
import time

# The paper (Geisert & Mansard, /work/shared/paper/quadrotor-ocp-paper.tex): Table I and the
# figures of section V, in the paper's order. Each experiment takes the examples whose file stem
# matches `match`: the experiments marked `first` (more specific patterns) are tried before the
# others, then the first match in this order wins. `paper_conv`: the paper's convergence criterion
# for `paper_time` (Table I: KKT conditions below 1e-12, section V.A).
EXPERIMENTS = [
    dict(key="table1_h10", title="Table I: quadrotor, horizontal displacement of 10 m",
         match=r"^quadrotor_horizontal_10m$", paper="0.35 s (4 SQP iterations)", paper_time=0.35, paper_iter=4),
    dict(key="table1_h30", title="Table I: quadrotor, horizontal displacement of 30 m",
         match=r"^quadrotor_horizontal_30m$", paper="0.46 s (5)", paper_time=0.46, paper_iter=5),
    dict(key="table1_v10obs", title="Table I: quadrotor, vertical 10 m + obstacle avoidance",
         match=r"^quadrotor_vertical_10m_obstacles$", paper="0.51 s (6)", paper_time=0.51, paper_iter=6),
    dict(key="table1_stab", title="Table I: quadrotor + pendulum, stabilisation after a perturbation",
         match=r"^pendulum_stabilization$", paper="0.78 s (4)", paper_time=0.78, paper_iter=4),
    dict(key="table1_inv10", title="Table I: quadrotor + pendulum, 10 m with the pendulum inverted",
         match=r"^pendulum_inverted_horizontal_10m$", paper="0.76 s (4)", paper_time=0.76, paper_iter=4),
    dict(key="table1_swing", title="Table I: quadrotor + pendulum, swing-up (0 to pi)",
         match=r"^pendulum_swing_up$", paper="1.99 s (7)", paper_time=1.99, paper_iter=7),
    dict(key="table1_reach", title="Table I: quadrotor + arm, reach a point 5 m away",
         match=r"^manipulator_reach", paper="6.74 s (6)", paper_time=6.74, paper_iter=6),
    dict(key="topt", title="V.B.1: time-optimal 6 m lateral displacement (quadrotor)",
         match=r"^quadrotor_time_optimal", paper="57 s (373 SQP iterations) to full convergence; "
         "12.7 s (105) to T = 1.05 T_opt", paper_time=57.0, paper_iter=373,
         paper_conv="to complete convergence"),
    dict(key="flip", title="V.B.1: time-optimal climb with a flip (quadrotor)",
         match=r"flip", paper="figure only: the flip needs an encoded guess below 20 m (roll = pi at nodes 16-18)"),
    dict(key="topt_other", title="V.B.2: time-optimal trajectories with the pendulum or the arm",
         match=r"^(pendulum|manipulator).*time_optimal", paper="video only"),
    dict(key="mpc", title="V.B.3: MPC with wind gusts (quadrotor)",
         match=r"mpc", paper="one SQP iteration per 0.2 s update, about 0.1 s each (20 nodes, 8 s window)",
         paper_time=0.1, mpc=True),
    dict(key="topt_obs", title="V.C.1: time-optimal trajectories through obstacles",
         match=r"time_optimal.*obstacle|obstacle.*time_optimal", paper="video only (no figures)", first=True),
    dict(key="mpc_obs", title="V.C.2: MPC through obstacles (quadrotor)",
         match=r"mpc.*obstacle|obstacle.*mpc", paper="figure only: ellipsoid constraints checked online",
         mpc=True, first=True),
    dict(key="window", title="V.C.3: quadrotor + pendulum through a window",
         match=r"window", paper="10.3 s (terminal cost); a running-cost variant swings sideways"),
    dict(key="pick_pendulum", title="V.D: pick and place with the pendulum (mass grasped and released)",
         match=r"^pendulum.*(pick|grasp)", paper="60 nodes over 8 s; about 250 SQP iterations, about 7 min"),
    dict(key="pick_arm", title="V.D: pick and place with the arm (t_pick, t_place free)",
         match=r"^manipulator.*pick", paper="20 nodes over 8 s; about 250 SQP iterations, about 7 min",
         paper_time=420.0, paper_iter=250, paper_conv="to \"a suitable solution\", tolerance not given"),
    dict(key="drag", title="V.E: the arm drags an object along the floor",
         match=r"drag", paper="\"several minutes\""),
    dict(key="crank", title="V.E: the arm turns a crank handle",
         match=r"crank", paper="\"several minutes\""),
]

MATCH_ORDER = sorted(EXPERIMENTS, key=lambda e: not e.get("first"))  # stable: list order otherwise

# Why qtraj's figures differ, per experiment (beyond machine and tolerance); a (key, kind) entry is
# for one kind of result ("solve" or "mpc") and comes before the key's.
NOTES = {
    "table1_v10obs": "The paper relaxes the obstacle constraints in l1; qtraj's SQP linearises them and "
                     "pushes the straight guess out of both spheres without relaxation rounds, to a local "
                     "optimum that swings wide of them (see the margins panel) at the cost of many more iterations.",
    "table1_reach": "qtraj states the reach as a terminal point constraint on the end effector (exact "
                    "derivatives of the arm's kinematics) and leaves the carrier's final position free.",
    "topt": "The controls are bang-bang on the rotor-acceleration bounds, as in the paper's figure; the paper's "
            "SQP slowed down as more bounds became active (longer QPs, shorter steps), qtraj's interior-point "
            "QPs do not.",
    "flip": "As in the paper the flip is encoded in the guess (roll = pi at nodes 16-18); qtraj solves it "
            "with Ipopt (L-BFGS), the paper with ACADO's SQP.",
    "topt_obs": "The paper shows these flights in its video only, for its three systems; here the quadrotor "
                "alone, the 6 m time-optimal flight of V.B.1 past two spheres on its straight line. qtraj's SQP "
                "holds the obstacles at the nodes, then its path-safety refinement raises the node margins where "
                "the dense path dips into a sphere between nodes (the paper notes that trajectories go fast "
                "enough to pass obstacles where their constraints are not checked).",
    ("mpc", "mpc"): "Latency here is the full DDS round trip (send to reply, the worker's solve included) on this "
                    "machine; the paper's 0.1 s is one SQP iteration of ACADO. As in the paper the delay is not "
                    "simulated (each update's control applies from its measurement's time) and the gusts are "
                    "piecewise-constant forces unknown to the controller.",
    ("mpc_obs", "mpc"): "Each update holds the obstacles at its nodes and its window is checked on the dense path "
                        "(an UNSAFE_PATH update is not flown); the paper checks the linearised constraints at the "
                        "nodes. Latency is the full DDS round trip; the delay is not simulated, as in the paper.",
    ("mpc", "solve"): "The open plan the closed loop starts from (qtraj solve, cold start, solved to convergence); "
                      "the closed-loop row has the updates.",
    ("mpc_obs", "solve"): "The open plan the closed loop starts from (qtraj solve, cold start, solved to "
                          "convergence); the closed-loop row has the updates.",
    "pick_arm": "qtraj's Gauss-Newton SQP includes the time windows' residuals, t_pick and t_place, so it "
                "converges in tens of iterations where the paper needed about 250.",
    "drag": "The paper gives no figure beyond \"several minutes\"; qtraj tracks the reference path with "
            "Gauss-Newton residuals.",
    "crank": "The paper gives no figure beyond \"several minutes\"; qtraj tracks the circle with "
             "Gauss-Newton residuals.",
}

def run(cmd, timeout, env=None):
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=timeout, env=env,
                           text=True)
        return p.returncode, p.stdout, p.stderr, time.monotonic() - t0
    except subprocess.TimeoutExpired as e:
        return None, e.stdout or "", "timed out after %g s" % timeout, time.monotonic() - t0


def shrink_png(path):
    """Rewrites a figure with a 256-colour palette (about a quarter of the bytes; plots have few
    colours). Left as drawn when Pillow (python3-pil, a dependency of python3-matplotlib) is missing."""
    try:
        from PIL import Image
    except ImportError:
        return
    with Image.open(path) as im:
        q = im.convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE)
    q.save(path, optimize=True)


def last_line(text):
    lines = [l for l in (text or "").strip().splitlines() if l.strip()]
    return lines[-1] if lines else ""


def fmt_num(v, f="%.4g"):
    return f % v if isinstance(v, (int, float)) and v == v else "-"


def check_figures(traj):
    """The check figures of a trajectory file: its "check" section when it has one, else the
    figures the file always reports (constraint violation, obstacle margins, terminal points)."""
    out = []
    check = traj.get("check")
    if isinstance(check, dict):
        for k, v in check.items():
            if isinstance(v, bool):
                out.append("%s %s" % (k, "yes" if v else "no"))
            elif isinstance(v, (int, float)):
                out.append("%s %s" % (k, fmt_num(v, "%.2g")))
    s = traj.get("solver") or {}
    if not out and "constraint_violation" in s:
        out.append("constraint violation %s" % fmt_num(s["constraint_violation"], "%.1e"))
    margins = [o.get("min_margin_samples") for o in traj.get("obstacles") or [] if "min_margin_samples" in o]
    if margins:
        out.append("obstacle margin on the samples %s" % fmt_num(min(margins), "%.3g"))
    errs = [t.get("error_node") for t in traj.get("terminal_points") or [] if "error_node" in t]
    if errs:
        out.append("end-point target error %s m" % fmt_num(max(errs), "%.1e"))
    if (traj.get("samples") or {}).get("error"):
        out.append("sampling stopped: " + traj["samples"]["error"])
    return "; ".join(out)


def mpc_run(args, task, name, out_json, env):
    """Closed loop through a local qtraj-server on its own loopback domain."""
    server = [os.path.join(args.build, "server", "qtraj-server"), "--domain", str(args.domain),
              "--id", "results", "--workers", "1", "--reserved-mpc-workers", "1"]
    log = open(os.path.join(args.work, name + ".server.log"), "w")
    srv = subprocess.Popen(server, stdout=log, stderr=subprocess.STDOUT, env=env)
    try:
        time.sleep(1.0)
        cmd = [args.qtraj, "mpc", task, "-o", out_json, "--domain", str(args.domain), "--timeout", "5"]
        code, so, se, wall = run(cmd, args.timeout, env)
        return code, so, se, wall
    finally:
        srv.send_signal(signal.SIGTERM)
        try:
            srv.wait(timeout=20)
        except subprocess.TimeoutExpired:
            srv.kill()
            srv.wait()
        log.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", required=True)
    ap.add_argument("--build", required=True)
    ap.add_argument("--out", help="page to write (default REPO/docs/results.md)")
    ap.add_argument("--work", help="folder for trajectory files (default BUILD/results)")
    ap.add_argument("--timeout", type=float, default=900.0, help="s per solve")
    ap.add_argument("--dpi", type=float, default=55.0)
    ap.add_argument("--domain", type=int, default=218, help="DDS domain of the MPC experiment's server")
    ap.add_argument("--only", default="", help="only examples whose name contains this")
    ap.add_argument("--full-colour", action="store_true",
                    help="keep the figures as qtraj plot draws them (default: 256-colour palette, smaller files)")
    args = ap.parse_args()
    repo = os.path.abspath(args.repo)
    args.build = os.path.abspath(args.build)
    args.qtraj = os.path.join(args.build, "client", "qtraj")
    page = args.out or os.path.join(repo, "docs", "results.md")
    img_dir = os.path.join(os.path.dirname(page), "results")
    args.work = args.work or os.path.join(args.build, "results")
    os.makedirs(img_dir, exist_ok=True)
    os.makedirs(args.work, exist_ok=True)
    env = dict(os.environ)
    env.setdefault("CYCLONEDDS_URI", "file://" + os.path.join(repo, "deploy", "cyclonedds-loopback.xml"))

    examples = sorted(glob.glob(os.path.join(repo, "examples", "paper", "*.json")))
    jobs = []  # (name, task path, kind)
    mpc_tasks = []
    for path in examples:
        name = os.path.splitext(os.path.basename(path))[0]
        try:
            has_mpc = "mpc" in json.load(open(path))
        except (OSError, ValueError):
            has_mpc = False
        jobs.append((name, path, "solve"))
        if has_mpc:
            mpc_tasks.append((name, path))
    for name, path in mpc_tasks:
        jobs.append((name + "_closed_loop" if any(j[0] == name for j in jobs) else name, path, "mpc"))
    if args.only:
        jobs = [j for j in jobs if args.only in j[0]]

    results = []
    for name, path, kind in jobs:
        out_json = os.path.join(args.work, name + ".json")
        if os.path.exists(out_json):
            os.remove(out_json)
        sys.stderr.write("make-results: %s %s ... " % (kind, os.path.relpath(path, repo)))
        sys.stderr.flush()
        if kind == "solve":
            code, so, se, wall = run([args.qtraj, "solve", path, "-o", out_json, "--quiet"], args.timeout, env)
        else:
            code, so, se, wall = mpc_run(args, path, name, out_json, env)
        r = dict(name=name, task=os.path.relpath(path, repo), task_path=path, kind=kind, code=code, wall=wall,
                 error=last_line(se).replace(repo + "/", "").replace("|", "/") if code != 0 else "",
                 traj=None, figure=None)
        try:
            r["traj"] = json.load(open(out_json))
        except (OSError, ValueError):
            pass
        if r["traj"] is not None:
            fig = os.path.join(img_dir, name + ".png")
            pc, _, pe, _ = run([args.qtraj, "plot", out_json, "-o", fig, "--dpi", str(args.dpi)], 300, env)
            if pc == 0:
                if not args.full_colour:
                    shrink_png(fig)
                r["figure"] = os.path.relpath(fig, os.path.dirname(page))
            else:
                r["plot_error"] = last_line(pe)
        sys.stderr.write("%s (%.1f s)\n" % ("ok" if code == 0 else "exit %s" % code, wall))
        r["command"] = ("build/client/qtraj solve %s -o out.json" % r["task"]) if kind == "solve" else (
            "build/server/qtraj-server --domain %d &  build/client/qtraj mpc %s --domain %d -o run.json"
            % (args.domain, r["task"], args.domain))
        results.append(r)

    # Experiments -> results (first match wins); results of no experiment go under "other".
    assigned = {e["key"]: [] for e in EXPERIMENTS}
    other = []
    for r in results:
        for e in MATCH_ORDER:
            # Closed-loop runs belong to MPC experiments only; an MPC task's open-loop solve may too.
            if (e.get("mpc") or r["kind"] == "solve") and re.search(e["match"], r["name"]):
                assigned[e["key"]].append(r)
                break
        else:
            other.append(r)
    write_page(page, repo, args, assigned, other)
    sys.stderr.write("make-results: wrote %s\n" % page)
    return 0


def summary(r):
    """status, iterations, solve time, objective, T (or the MPC run's figures)."""
    t = r["traj"]
    if t is None:
        why = "timed out" if r["code"] is None else "failed (exit %s)" % r["code"]
        return dict(status="%s: %s" % (why, r["error"] or "no output"), iters="-", time="-",
                    objective="-", T="-", check="-")
    if r["kind"] == "mpc":
        lat = t.get("latency_s") or {}
        st = t.get("solve_time_s") or {}
        check = "%d updates, %d missed; final distance to the goal %s m" % (
            lat.get("count", 0), lat.get("missed", 0), fmt_num(t.get("final_position_error_m"), "%.3f"))
        return dict(status="done" if r["code"] == 0 else "exit %s" % r["code"], iters="1 per update",
                    time="update p50 %.1f ms, p99 %.1f ms (worker p50 %.1f ms)" % (
                        1e3 * lat.get("p50", 0), 1e3 * lat.get("p99", 0), 1e3 * st.get("p50", 0)),
                    objective="-", T="%s s window" % fmt_num(task_horizon(r), "%g"), check=check)
    s = t.get("solver") or {}
    status = s.get("status", "?")
    if r["code"] != 0:
        status += " (exit %s)" % r["code"]
    T = (t.get("parameters") or {}).get("T")
    return dict(status=status, iters=str(s.get("iterations", "-")), time=fmt_num(s.get("solve_time_s"), "%.3f") + " s",
                objective=fmt_num(s.get("objective"), "%.4e"), T=fmt_num(T, "%.4g") + " s", check=check_figures(t))


def task_horizon(r):
    try:
        h = json.load(open(r["task_path"])).get("horizon") or {}
        T = h.get("T")
        return T.get("initial") if isinstance(T, dict) else T
    except (OSError, ValueError, AttributeError):
        return None


def solver_tol(r):
    try:
        tol = (json.load(open(r["task_path"])).get("solver") or {}).get("tol")
    except (OSError, ValueError):
        tol = None
    return "tol %g" % tol if tol else "default tol"


def solver_words(r):
    """How the example is solved, from its task file's "solver" section."""
    try:
        sv = json.load(open(r["task_path"])).get("solver") or {}
    except (OSError, ValueError):
        sv = {}
    method = sv.get("method", "ipopt")
    words = "own SQP (Riccati interior-point QPs)" if method == "sqp" else "Ipopt"
    if sv.get("hessian"):
        words += " with the %s Hessian" % sv["hessian"]
    return words


def differs(e, r, assigned):
    """One sentence on what differs: the measured ratio and the known reason."""
    if r["traj"] is None:
        return "qtraj did not produce a trajectory here (%s)." % (r["error"] or "see the command")
    parts = []
    t = r["traj"]
    if r["kind"] == "solve":
        s = t.get("solver") or {}
        it, st = s.get("iterations"), s.get("solve_time_s")
        if e and e.get("paper_time") and not e.get("mpc") and isinstance(st, (int, float)) and st > 0:
            ratio = e["paper_time"] / st
            parts.append("%s s in %s iterations (%s) against %s s in %s (%s): %s" % (
                fmt_num(st, "%.3g"), it, solver_tol(r), fmt_num(e["paper_time"], "%.3g"), e.get("paper_iter", "?"),
                e.get("paper_conv", "KKT below 1e-12"),
                ("%.0fx faster" % ratio) if ratio >= 1.5 else ("%.1fx slower" % (1 / ratio)) if ratio < 0.67
                else "about the same"))
    else:
        lat = t.get("latency_s") or {}
        parts.append("update latency p50 %.1f ms against the paper's ~100 ms per SQP iteration" % (
            1e3 * lat.get("p50", 0)))
    if e and e["key"] == "topt_obs" and r["kind"] == "solve":
        T = (t.get("parameters") or {}).get("T")
        ref = [x for x in assigned.get("topt", []) if x["traj"] is not None and x["name"] == "quadrotor_time_optimal_6m"]
        T0 = ((ref[0]["traj"].get("parameters") or {}).get("T")) if ref else None
        if isinstance(T, (int, float)) and isinstance(T0, (int, float)) and T0 > 0:
            parts.append("T = %s s past the spheres against %s s without them (quadrotor_time_optimal_6m), "
                         "%+.1f %%" % (fmt_num(T, "%.4g"), fmt_num(T0, "%.4g"), 100.0 * (T / T0 - 1.0)))
    note = (NOTES.get((e["key"], r["kind"])) or NOTES.get(e["key"])) if e else None
    sentence = ("; ".join(parts) + ". ") if parts else ""
    if note:
        sentence += note
    elif e and r["kind"] == "solve":
        sentence += "Solver and machine differ: qtraj's %s, the paper's ACADO SQP" % solver_words(r)
        # Without a figure of the paper's to compare with, the setting is what differs.
        sentence += "." if e.get("paper_time") else "; the task's description (%s) says how its setting differs " \
            "from the paper's." % r["task"]
    return sentence.strip()


def write_page(page, repo, args, assigned, other):
    cpu = ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    L = []
    L.append("# Results: qtraj beside the paper")
    L.append("")
    L.append("Generated by `./scripts/make-results.sh` (do not edit by hand): every `examples/paper/*.json` "
             "solved with `qtraj solve`, the MPC experiments run in closed loop through a local `qtraj-server` "
             "(loopback), each result drawn by `qtraj plot`. The paper's figures are Geisert & Mansard's "
             "(ACADO, Table I and section V). Times are wall time of the solve on this machine (%s, %d cores, "
             "%s; times vary between runs when other work shares the machine), %s." % (cpu or platform.machine(), os.cpu_count() or 0, platform.system(),
                           datetime.datetime.utcnow().strftime("%Y-%m-%d %H:%M UTC")))
    L.append("")
    L.append("Reproduce one row with the command under its figure; regenerate the page with "
             "`./scripts/make-results.sh` (`--only NAME` for some examples: the page then holds only those).")
    L.append("")
    L.append("| experiment | paper (ACADO) | example | qtraj status | iterations | solve time | objective | T | check |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for e in EXPERIMENTS:
        rs = assigned[e["key"]]
        if not rs:
            L.append("| %s | %s | *no example yet* | | | | | | |" % (e["title"], e["paper"]))
        for r in rs:
            s = summary(r)
            L.append("| %s | %s | [`%s`](#%s) | %s | %s | %s | %s | %s | %s |" % (
                e["title"], e["paper"], r["name"], r["name"].replace("_", "-"), s["status"], s["iters"],
                s["time"], s["objective"], s["T"], s["check"]))
    for r in other:
        s = summary(r)
        L.append("| (not in the paper) | - | [`%s`](#%s) | %s | %s | %s | %s | %s | %s |" % (
            r["name"], r["name"].replace("_", "-"), s["status"], s["iters"], s["time"], s["objective"], s["T"],
            s["check"]))
    L.append("")
    for e in EXPERIMENTS + [None]:
        rs = assigned[e["key"]] if e else other
        if not rs:
            continue
        for r in rs:
            L.append('<a id="%s"></a>' % r["name"].replace("_", "-"))
            L.append("")
            L.append("## %s: `%s`" % (e["title"] if e else "Not in the paper", r["name"]))
            L.append("")
            if e:
                L.append("Paper: %s. " % e["paper"])
            L.append("What differs: " + differs(e, r, assigned))
            L.append("")
            L.append("    " + r["command"])
            L.append("")
            if r.get("figure"):
                L.append("![%s](%s)" % (r["name"], r["figure"]))
            elif r["traj"] is not None:
                L.append("*No figure: %s*" % r.get("plot_error", "qtraj plot failed"))
            else:
                L.append("*No figure: the run failed.*")
            L.append("")
    with open(page, "w") as f:
        f.write("\n".join(L))


if __name__ == "__main__":
    sys.exit(main())
