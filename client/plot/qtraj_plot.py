#!/usr/bin/env python3
"""qtraj plot: figures of a trajectory file (qtraj-trajectory-1) or an MPC run file
(qtraj-mpc-run-1), drawn with matplotlib. Usually started by `qtraj plot` (client/cli_plot.cpp).

  qtraj_plot.py TRAJ.json -o FIG.png|svg|pdf
  qtraj_plot.py --compare A.json B.json -o FIG.png

Exit codes as the qtraj command's: 0 written, 2 invalid input (not a trajectory, bad option),
3 I/O or internal error (cannot write, matplotlib missing).
"""
import argparse
import json
import math
import os
import sys

EXIT_INVALID = 2
EXIT_ERROR = 3
TRAJECTORY_FORMAT = "qtraj-trajectory-1"
MPC_RUN_FORMAT = "qtraj-mpc-run-1"
FORMATS = ("png", "svg", "pdf")


class InputError(Exception):
    """A file that cannot be plotted; the message names the file and the reason."""


def _import_matplotlib():
    try:
        import matplotlib
    except ImportError:
        # python3 on PATH may not be Debian's (pyenv, a venv): Debian's python3-matplotlib lives
        # with /usr/bin/python3.
        system = "/usr/bin/python3"
        if os.path.realpath(sys.executable) != os.path.realpath(system) and os.access(system, os.X_OK) \
                and not os.environ.get("QTRAJ_PLOT_REEXEC"):
            os.environ["QTRAJ_PLOT_REEXEC"] = "1"
            os.execv(system, [system] + sys.argv)
        sys.stderr.write("qtraj plot: matplotlib is not installed for %s "
                         "(Debian: apt-get install python3-matplotlib)\n" % sys.executable)
        sys.exit(EXIT_ERROR)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: F401
    import numpy  # noqa: F401  (a matplotlib dependency)
    return matplotlib


# ----------------------------------------------------------------------------------- reading

def _array(value, what, path, ndim):
    import numpy as np
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError("%s: %s is not an array of numbers" % (path, what))
    if a.size and a.ndim != ndim:
        raise InputError("%s: %s has the wrong shape %s" % (path, what, a.shape))
    return a


def _bounds(entry, n):
    import numpy as np
    if not isinstance(entry, list) or len(entry) != n:
        return None
    return np.array([np.nan if v is None else float(v) for v in entry])


class Run:
    """One file, normalised: dense samples (ts, xs), nodes or executed steps (tn, xn, un)."""

    def __init__(self, path, label=None):
        self.path = path
        try:
            with open(path, "rb") as f:
                text = f.read()
        except OSError as e:
            raise InputError("cannot read %s: %s" % (path, e.strerror or e))
        try:
            j = json.loads(text)
        except (ValueError, UnicodeDecodeError) as e:
            raise InputError("%s is not a trajectory file: not JSON (%s)" % (path, e))
        fmt = j.get("format") if isinstance(j, dict) else None
        if fmt not in (TRAJECTORY_FORMAT, MPC_RUN_FORMAT):
            hint = ""
            if isinstance(j, dict) and "model" in j and "horizon" in j:
                hint = " (it looks like a task file: solve it first, qtraj solve TASK -o TRAJ.json)"
            raise InputError('%s is not a trajectory file: "format" is %s, expected "%s" or "%s"%s'
                             % (path, json.dumps(fmt) if fmt is not None else "missing",
                                TRAJECTORY_FORMAT, MPC_RUN_FORMAT, hint))
        self.j = j
        self.kind = "mpc" if fmt == MPC_RUN_FORMAT else "trajectory"
        self.label = label or j.get("task") or os.path.basename(path)
        self.model = j.get("model", "?")
        self.state_names = list(j.get("state_names") or [])
        self.control_names = list(j.get("control_names") or [])
        nx, nu = len(self.state_names), len(self.control_names)
        if nx < 3:
            raise InputError("%s: state_names: expected at least x, y, z" % path)
        if self.kind == "trajectory":
            nodes, samples = j.get("nodes") or {}, j.get("samples") or {}
        else:
            nodes, samples = j.get("executed") or {}, j.get("samples") or {}
        self.tn = _array(nodes.get("t", []), "nodes.t", path, 1)
        self.xn = _array(nodes.get("x", []), "nodes.x", path, 2)
        self.un = _array(nodes.get("u", []), "nodes.u", path, 2)
        self.ts = _array(samples.get("t", []), "samples.t", path, 1)
        self.xs = _array(samples.get("x", []), "samples.x", path, 2)
        if self.xs.size == 0 or len(self.ts) != len(self.xs):  # no dense samples: use the nodes
            self.ts, self.xs = self.tn, self.xn
        if self.xs.size == 0:
            raise InputError("%s: the file holds no trajectory (no nodes, no samples; solver status %s)"
                             % (path, (j.get("solver") or {}).get("status", "?")))
        if self.xs.shape[1] != nx or (self.xn.size and self.xn.shape[1] != nx):
            raise InputError("%s: states have %d columns, state_names has %d"
                             % (path, self.xs.shape[1], nx))
        if self.un.size and self.un.shape[1] != nu:
            raise InputError("%s: controls have %d columns, control_names has %d"
                             % (path, self.un.shape[1], nu))
        b = j.get("bounds") or {}
        self.state_bounds = (_bounds(b.get("state_lower"), nx), _bounds(b.get("state_upper"), nx))
        self.control_bounds = (_bounds(b.get("control_lower"), nu), _bounds(b.get("control_upper"), nu))
        # Model points (load, end_effector): {"nodes": [..][3], "samples": [..][3]}.
        self.points = {}
        for name in ("load", "end_effector"):
            e = j.get(name)
            if isinstance(e, dict):
                s = _array(e.get("samples", []), name + ".samples", path, 2)
                if s.size == 0 or len(s) != len(self.ts):
                    s = _array(e.get("nodes", []), name + ".nodes", path, 2)
                    st = self.tn
                else:
                    st = self.ts
                if s.size and s.shape[1] == 3 and len(s) == len(st):
                    self.points[name] = (st, s)
        self.obstacles = [o for o in (j.get("obstacles") or []) if isinstance(o, dict) and "center" in o]
        self.terminal_points = [t for t in (j.get("terminal_points") or []) if isinstance(t, dict)]
        # Running-cost targets: time windows (pick, place) and tracking references (drag, crank).
        self.targets = [t for t in (j.get("targets") or []) if isinstance(t, dict)]
        self.disturbances = list(j.get("disturbances") or [])
        self.updates = list(j.get("updates") or [])
        self.position = self.xs[:, [self.state_names.index(c) for c in ("x", "y", "z")]] \
            if all(c in self.state_names for c in ("x", "y", "z")) else self.xs[:, :3]

    def thrust_axis(self):
        """Body z axis in the world frame on the samples (R = Rz(yaw) Ry(pitch) Rx(roll))."""
        import numpy as np
        if not all(n in self.state_names for n in ("roll", "pitch", "yaw")):
            return None
        r, p, y = (self.state(n) for n in ("roll", "pitch", "yaw"))
        return np.stack([np.cos(y) * np.sin(p) * np.cos(r) + np.sin(y) * np.sin(r),
                         np.sin(y) * np.sin(p) * np.cos(r) - np.cos(y) * np.sin(r),
                         np.cos(p) * np.cos(r)], axis=1)

    def state(self, name):
        return self.xs[:, self.state_names.index(name)]


def obstacle_center(o, t):
    """Centre of obstacle o at times t: fixed, "velocity" [3] (centre at t = 0), or "path"."""
    import numpy as np
    c = np.array(o["center"], dtype=float)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    path = o.get("path")
    if isinstance(path, dict) and path.get("t") and path.get("center"):
        pt = np.array(path["t"], dtype=float)
        pc = np.array(path["center"], dtype=float)
        return np.stack([np.interp(t, pt, pc[:, k]) for k in range(3)], axis=1)
    if o.get("velocity") is not None:
        v = np.array(o["velocity"], dtype=float)
        return c[None, :] + t[:, None] * v[None, :]
    return np.repeat(c[None, :], len(t), axis=0)


def obstacle_moves(o):
    return isinstance(o.get("path"), dict) or o.get("velocity") is not None


def obstacle_margin(run, o):
    """(t, (p - c(t))^T A (p - c(t)) - 1) on the dense samples, p the vehicle or the model point."""
    import numpy as np
    A = np.array(o["A"], dtype=float)
    point = o.get("point")
    if point:
        if point not in run.points:
            return None, None  # the file has no track of that point
        t, p = run.points[point]
    else:
        t, p = run.ts, run.position
    d = p - obstacle_center(o, t)
    return t, np.einsum("ij,jk,ik->i", d, A, d) - 1.0


# ----------------------------------------------------------------------------------- drawing

STATE_GROUPS = [  # (title, unit, names)
    ("position", "m", ["x", "y", "z"]),
    ("attitude", "rad", ["roll", "pitch", "yaw"]),
    ("velocity", "m/s", ["vx", "vy", "vz"]),
    ("body rates", "rad/s", ["wx", "wy", "wz"]),
    ("rotor speeds", "rad/s", ["V1", "V2", "V3", "V4"]),
    ("pendulum angles", "rad", ["roll_p", "pitch_p"]),
    ("pendulum rates", "rad/s", ["droll_p", "dpitch_p"]),
    ("arm joints", "rad", ["q%d" % i for i in range(1, 7)]),
    ("arm joint rates", "rad/s", ["dq%d" % i for i in range(1, 7)]),
]
CONTROL_GROUPS = [
    ("rotor accelerations", "rad/s$^2$", ["dV1", "dV2", "dV3", "dV4"]),
    ("rotor thrusts", "N", ["f1", "f2", "f3", "f4"]),
    ("joint torques", "N m", ["tau%d" % i for i in range(1, 7)]),
]
LINESTYLES = ["-", "--"]


def groups_of(names, table, fallback):
    out, used = [], set()
    for title, unit, members in table:
        present = [n for n in members if n in names]
        if present:
            out.append((title, unit, present))
            used.update(present)
    rest = [n for n in names if n not in used]
    if rest:
        out.append((fallback, "", rest))
    return out


def colors(n):
    import matplotlib.pyplot as plt
    cyc = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return [cyc[i % len(cyc)] for i in range(n)]


def draw_bounds(ax, t0, t1, lo, hi, color, shown):
    """Bounds as dotted lines; `shown` collects the finite ones for limits_with_bounds."""
    for v in (lo, hi):
        if v is not None and math.isfinite(v):
            ax.hlines(v, t0, t1, colors=color, linestyles=":", linewidth=1.0, alpha=0.8)
            shown.append(float(v))


def limits_with_bounds(ax, values, bounds):
    """y limits on the data, widened to a bound near it; bounds far away (e.g. rotor limits
    around a hover) would flatten the curves, so they are named in a note instead."""
    import numpy as np
    v = np.concatenate([np.ravel(a) for a in values]) if values else np.array([])
    v = v[np.isfinite(v)]
    if not v.size:
        return
    lo, hi = float(v.min()), float(v.max())
    span = max(hi - lo, 1e-9 + 0.05 * max(abs(lo), abs(hi)))
    far = []
    for b in sorted(set(bounds)):
        if lo - 1.5 * span <= b <= hi + 1.5 * span:
            lo, hi = min(lo, b), max(hi, b)
        else:
            far.append(b)
    pad = 0.06 * max(hi - lo, span)
    ax.set_ylim(lo - pad, hi + pad)
    if far:
        ax.qtraj_note = "bounds off scale: " + ", ".join("%g" % b for b in far)


def panel_states(ax, runs, title, unit, names):
    values, shown = [], []
    for r_i, run in enumerate(runs):
        for c, name in zip(colors(len(names)), names):
            k = run.state_names.index(name) if name in run.state_names else -1
            if k < 0:
                continue
            ax.plot(run.ts, run.xs[:, k], LINESTYLES[r_i % 2], color=c, linewidth=1.2,
                    label=name if r_i == 0 else None)
            values.append(run.xs[:, k])
            if len(run.tn) and len(run.tn) <= 200 and run.kind == "trajectory":
                ax.plot(run.tn, run.xn[:, k], ".", color=c, markersize=3)
            lo, hi = run.state_bounds
            if lo is not None and r_i == 0:
                draw_bounds(ax, run.ts[0], run.ts[-1], lo[k], hi[k], c, shown)
    limits_with_bounds(ax, values, shown)
    finish(ax, title, unit)


def panel_controls(ax, runs, title, unit, names):
    import numpy as np
    values, shown = [], []
    for r_i, run in enumerate(runs):
        if not run.un.size:
            continue
        t = run.tn[: len(run.un) + 1]
        for c, name in zip(colors(len(names)), names):
            if name not in run.control_names:
                continue
            k = run.control_names.index(name)
            u = np.append(run.un[:, k], run.un[-1, k])
            ax.step(t, u[: len(t)], where="post", linestyle=LINESTYLES[r_i % 2], color=c, linewidth=1.2,
                    label=name if r_i == 0 else None)
            values.append(u)
            lo, hi = run.control_bounds
            if lo is not None and r_i == 0:
                draw_bounds(ax, t[0], t[-1], lo[k], hi[k], c, shown)
    limits_with_bounds(ax, values, shown)
    finish(ax, title + " (piecewise constant)", unit)


def panel_margins(ax, runs):
    labelled = set()
    for r_i, run in enumerate(runs):
        cs = colors(len(run.obstacles))
        for i, (o, c) in enumerate(zip(run.obstacles, cs)):
            t, m = obstacle_margin(run, o)
            if t is None:
                continue
            where = " (%s)" % o["point"] if o.get("point") else ""
            label = "obstacle %d%s" % (i + 1, where)
            ax.plot(t, m, LINESTYLES[r_i % 2], color=c, linewidth=1.2,
                    label=label if label not in labelled else None)
            labelled.add(label)
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set_yscale("symlog", linthresh=1.0)
    finish(ax, "obstacle margins $(p-c)^T A (p-c) - 1$ on the samples", "")


def panel_gusts(ax, runs):
    import numpy as np
    for r_i, run in enumerate(runs):
        t_end = run.ts[-1]
        cuts = sorted({0.0, t_end} | {float(d["start"]) for d in run.disturbances} |
                      {float(d["end"]) for d in run.disturbances})
        t = np.array(cuts)
        f = np.zeros((len(t), 3))
        for i, ti in enumerate(t):
            for d in run.disturbances:
                if float(d["start"]) <= ti < float(d["end"]):
                    f[i] += np.array(d["force"], dtype=float)
        for k, (c, name) in enumerate(zip(colors(3), ("fx", "fy", "fz"))):
            ax.step(t, f[:, k], where="post", linestyle=LINESTYLES[r_i % 2], color=c, linewidth=1.2,
                    label=name if r_i == 0 else None)
    finish(ax, "gusts: external force (unknown to the controller)", "N")


def panel_latency(ax, runs):
    import numpy as np
    for r_i, run in enumerate(runs):
        ok = [u for u in run.updates if "latency_s" in u]
        missed = [u for u in run.updates if "latency_s" not in u]
        if ok:
            t = np.array([u["t"] for u in ok])
            ax.plot(t, 1e3 * np.array([u["latency_s"] for u in ok]), LINESTYLES[r_i % 2] + "o",
                    markersize=2.5, color="C0", linewidth=1.0, label="latency (send to reply)" if r_i == 0 else None)
            ax.plot(t, 1e3 * np.array([u.get("solve_time_s", np.nan) for u in ok]), LINESTYLES[r_i % 2],
                    color="C1", linewidth=1.0, label="solve time (worker)" if r_i == 0 else None)
        if missed:
            ax.plot([u["t"] for u in missed], [0.0] * len(missed), "rx", label="missed" if r_i == 0 else None)
    finish(ax, "per-update latency", "ms")


def finish(ax, title, unit):
    ax.set_title(title, fontsize=9)
    note = getattr(ax, "qtraj_note", "")
    ax.set_xlabel("t [s]" + ("    (%s)" % note if note else ""), fontsize=8)
    if unit:
        ax.set_ylabel(unit, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best", ncol=2 if len(ax.get_legend_handles_labels()[0]) > 3 else 1)


def ellipsoid_surface(center, A, n=18):
    import numpy as np
    w, V = np.linalg.eigh(np.array(A, dtype=float))
    w = np.maximum(w, 1e-12)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    s = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    p = s @ (V * (1.0 / np.sqrt(w))).T + np.asarray(center, dtype=float)
    return p[..., 0], p[..., 1], p[..., 2]


def panel_3d(ax, runs):
    import numpy as np
    extent = []
    drawn = set()
    path_colors = ["C0", "C3"]
    for r_i, run in enumerate(runs):
        c = path_colors[r_i % 2]
        p = run.position
        tag = run.label if len(runs) > 1 else ""
        ax.plot(p[:, 0], p[:, 1], p[:, 2], LINESTYLES[r_i % 2], color=c, linewidth=1.6,
                label=("vehicle " + tag).strip())
        ax.scatter(*p[0], color=c, marker="o", s=18)
        ax.scatter(*p[-1], color=c, marker="s", s=18)
        extent.append(p)
        thrust = run.thrust_axis()
        if thrust is not None:
            # The thrust axis (body z) at a few instants: shows the attitude, e.g. a flip.
            idx = np.linspace(0, len(p) - 1, 13).round().astype(int)
            length = 0.09 * float(np.ptp(p, axis=0).max() or 1.0)
            for n, k in enumerate(idx):
                q = p[k] + length * thrust[k]
                ax.plot([p[k, 0], q[0]], [p[k, 1], q[1]], [p[k, 2], q[2]], color="C6", linewidth=1.3,
                        label="thrust axis" if n == 0 and r_i == 0 else None)
        if run.kind == "trajectory" and len(run.tn) and run.xn.size:
            ix = [run.state_names.index(k) for k in ("x", "y", "z")]
            ax.scatter(run.xn[:, ix[0]], run.xn[:, ix[1]], run.xn[:, ix[2]], color=c, s=5)
        for name, style in (("load", "C2"), ("end_effector", "C1")):
            if name not in run.points:
                continue
            t, q = run.points[name]
            ax.plot(q[:, 0], q[:, 1], q[:, 2], LINESTYLES[r_i % 2], color=style, linewidth=1.2,
                    label=(name.replace("_", " ") + " " + tag).strip())
            extent.append(q)
            # The rod (or the arm, as the line base -> end effector) at a few instants.
            idx = np.linspace(0, len(t) - 1, 7).round().astype(int)
            vt = np.interp(t[idx], run.ts, np.arange(len(run.ts))).round().astype(int)
            for a, b in zip(vt, idx):
                ax.plot([p[a, 0], q[b, 0]], [p[a, 1], q[b, 1]], [p[a, 2], q[b, 2]], color="0.35",
                        linewidth=0.8)
                ax.scatter(*q[b], color=style, s=10)
        for tp in run.terminal_points:
            if "target" in tp:
                ax.scatter(*tp["target"], color="k", marker="*", s=60,
                           label="target (%s)" % tp.get("point", "") if r_i == 0 else None)
                extent.append(np.array([tp["target"]], dtype=float))
        labelled = set()  # one legend entry per kind and point

        def label_once(text):
            if r_i != 0 or text in labelled:
                return None
            labelled.add(text)
            return text
        for tg in run.targets:
            who = tg.get("point", "").replace("_", " ")
            if tg.get("kind") == "time_window" and "target" in tg:
                ax.scatter(*tg["target"], color="k", marker="P", s=50,
                           label=label_once("%s target at its time window" % who))
                ax.text(*tg["target"], " t=%.2f s" % float(tg.get("time", 0.0)), fontsize=6)
                extent.append(np.array([tg["target"]], dtype=float))
            elif tg.get("kind") == "tracking" and tg.get("reference"):
                ref = np.asarray(tg["reference"], dtype=float)
                if ref.ndim == 2 and ref.shape[1] == 3:
                    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], ":", color="k", linewidth=1.4,
                            label=label_once("%s reference (tracked)" % who))
                    extent.append(ref)
        if run.disturbances:
            scale = 0.15 * float(np.ptp(p, axis=0).max() or 1.0)
            fmax = max(float(np.linalg.norm(d["force"])) for d in run.disturbances) or 1.0
            for d_i, d in enumerate(run.disturbances):
                k = int(np.searchsorted(run.ts, float(d["start"])))
                k = min(k, len(run.ts) - 1)
                f = np.array(d["force"], dtype=float) * scale / fmax
                ax.quiver(p[k, 0], p[k, 1], p[k, 2], f[0], f[1], f[2], color="C5", linewidth=1.5,
                          label="gust (force direction)" if d_i == 0 and r_i == 0 else None)
        # Each obstacle once (a comparison of one task's runs has the same obstacles twice).
        key = lambda o: json.dumps([o.get(k) for k in ("center", "A", "path", "velocity", "point")])  # noqa: E731
        new = [o for o in run.obstacles if key(o) not in drawn]
        drawn.update(key(o) for o in new)
        if new:
            t_end = run.ts[-1]
            for i, o in enumerate(new):
                if obstacle_moves(o):
                    tt = np.linspace(run.ts[0], t_end, 60)
                    cc = obstacle_center(o, tt)
                    ax.plot(cc[:, 0], cc[:, 1], cc[:, 2], ":", color="C4", linewidth=1.2,
                            label="obstacle centre track" if i == 0 else None)
                    for ti in (cc[0], cc[-1]):
                        X, Y, Z = ellipsoid_surface(ti, o["A"])
                        ax.plot_wireframe(X, Y, Z, color="C4", alpha=0.25, linewidth=0.5)
                    extent.append(cc)
                else:
                    X, Y, Z = ellipsoid_surface(o["center"], o["A"])
                    ax.plot_surface(X, Y, Z, color="C4", alpha=0.3, linewidth=0)
                    extent.append(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1))
    pts = np.concatenate(extent, axis=0)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum(hi - lo, 1e-3)
    span = np.maximum(span, 0.2 * span.max())
    mid = 0.5 * (lo + hi)
    ax.set_xlim(mid[0] - 0.55 * span[0], mid[0] + 0.55 * span[0])
    ax.set_ylim(mid[1] - 0.55 * span[1], mid[1] + 0.55 * span[1])
    ax.set_zlim(mid[2] - 0.55 * span[2], mid[2] + 0.55 * span[2])
    ax.set_box_aspect(tuple(span))  # equal scale on the three axes
    from matplotlib.ticker import MaxNLocator
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(nbins=4))
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.set_zlabel("z [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title("path (o start, [] end%s)" % (", dots: nodes" if runs[0].kind == "trajectory" else ""),
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper left")


def headline(run):
    s = run.j.get("solver") or {}
    if run.kind == "mpc":
        lat = run.j.get("latency_s") or {}
        txt = "%s  (%s, closed-loop MPC, %d updates every %g s; latency p50 %.1f ms, p99 %.1f ms" % (
            run.label, run.model, int(lat.get("count", 0)), run.j.get("control_period", 0),
            1e3 * lat.get("p50", 0.0), 1e3 * lat.get("p99", 0.0))
        if "final_position_error_m" in run.j:
            txt += "; final distance to the goal %.3f m" % run.j["final_position_error_m"]
        return txt + ")"
    T = (run.j.get("parameters") or {}).get("T")
    return "%s  (%s: %s, %s iterations, %.3g s, objective %.4g, T = %s s)" % (
        run.label, run.model, s.get("status", "?"), s.get("iterations", "?"),
        s.get("solve_time_s", float("nan")), s.get("objective", float("nan")),
        "%.4g" % T if isinstance(T, (int, float)) else "?")


def draw(runs, out_path, dpi):
    import matplotlib.pyplot as plt
    first = runs[0]
    panels = []
    for title, unit, names in groups_of(first.state_names, STATE_GROUPS, "other states"):
        panels.append(lambda ax, t=title, u=unit, n=names: panel_states(ax, runs, t, u, n))
    for title, unit, names in groups_of(first.control_names, CONTROL_GROUPS, "controls"):
        panels.append(lambda ax, t=title, u=unit, n=names: panel_controls(ax, runs, t, u, n))
    if any(r.obstacles for r in runs):
        panels.append(lambda ax: panel_margins(ax, runs))
    if any(r.kind == "mpc" for r in runs):
        panels.append(lambda ax: panel_gusts(ax, runs))
        panels.append(lambda ax: panel_latency(ax, runs))
    # The 3D path takes a 2x2 block at the top left; the time panels fill 4 columns around it.
    ncol = 4
    rows = 2 + max(0, math.ceil((len(panels) - 4) / ncol))
    fig = plt.figure(figsize=(16, 3.1 * rows))
    gs = fig.add_gridspec(rows, ncol, hspace=0.55, wspace=0.28, left=0.04, right=0.985, bottom=0.05,
                          top=1.0 - 0.35 / rows)
    panel_3d(fig.add_subplot(gs[0:2, 0:2], projection="3d"), runs)
    cells = [(0, 2), (0, 3), (1, 2), (1, 3)] + [(r, c) for r in range(2, rows) for c in range(ncol)]
    for draw_panel, (r, c) in zip(panels, cells):
        draw_panel(fig.add_subplot(gs[r, c]))
    title = headline(first)
    if len(runs) > 1:
        title = "solid: " + title + "\ndashed: " + headline(runs[1])
    fig.suptitle(title, fontsize=10)
    fig.savefig(out_path, dpi=dpi)
    plt.close(fig)


def main(argv):
    ap = argparse.ArgumentParser(prog="qtraj plot", description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", help="trajectory file or MPC run file (JSON)")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"), help="overlay two files (A solid, B dashed)")
    ap.add_argument("-o", "--output", required=True, help="figure to write: .png, .svg or .pdf")
    ap.add_argument("--dpi", type=float, default=100.0, help="resolution of a PNG (default 100)")
    args = ap.parse_args(argv)
    files = list(args.compare) if args.compare else []
    if args.compare and args.files:
        ap.error("give either one file or --compare A B")
    if not args.compare and len(args.files) != 1:
        ap.error("expected one trajectory file (or --compare A B)")
    files = files or args.files
    ext = os.path.splitext(args.output)[1].lower().lstrip(".")
    if ext not in FORMATS:
        sys.stderr.write("qtraj plot: %s: the output must end in .png, .svg or .pdf\n" % args.output)
        return EXIT_INVALID
    if not (args.dpi > 0 and args.dpi <= 1000):
        sys.stderr.write("qtraj plot: --dpi must be in (0, 1000]\n")
        return EXIT_INVALID
    try:
        import numpy  # noqa: F401  (reading needs only numpy; matplotlib after the files are valid)
    except ImportError:
        _import_matplotlib()
    try:
        runs = [Run(f) for f in files]
    except InputError as e:
        sys.stderr.write("qtraj plot: %s\n" % e)
        return EXIT_INVALID
    _import_matplotlib()
    if len(runs) == 2 and runs[0].state_names != runs[1].state_names:
        sys.stderr.write("qtraj plot: --compare: %s and %s have different states (%s vs %s)\n"
                         % (files[0], files[1], runs[0].model, runs[1].model))
        return EXIT_INVALID
    if len(runs) == 2 and runs[0].label == runs[1].label:
        for r in runs:
            r.label = os.path.basename(r.path)
    try:
        draw(runs, args.output, args.dpi)
    except OSError as e:
        sys.stderr.write("qtraj plot: cannot write %s: %s\n" % (args.output, e.strerror or e))
        return EXIT_ERROR
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except SystemExit as e:
        # argparse's usage errors exit with 2, which is our "invalid" code too.
        raise e
