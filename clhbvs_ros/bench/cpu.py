r"""CPU per node: CPU seconds per simulated second of every demo process, next to an echo peer.

Usage (environment of .venv/env.sh)::

    python -m clhbvs_ros.bench.cpu [--lockstep-s 10] [--realtime-s 12] [--peer-s 10]
                                   [--modes lockstep,realtime] [--json FILE]
    python -m clhbvs_ros.bench.cpu --recorder-costs [--peer-s 8]

Runs ``bash scripts/demo_sim.sh --duration S`` (lockstep) and ``--realtime --duration S``
(the paper's scenario, recorder on with the demo's topics) and samples the CPU time
(utime + stime of ``/proc/<pid>/stat``) of each node process (sim_bridge, feature_node,
homography_node, controller_node, recorder) every ``SAMPLE_S``. Two figures per process and
mode, in CPU seconds per simulated second:

* ``all``: the process's CPU time from its start to its exit (imports, discovery, the
  lockstep start-up wait, shutdown included) divided by the run's sim seconds;
* ``run``: the CPU time spent while sim time advanced, divided by the sim time it advanced
  (from the first to the last progress line of the recorder with sim t > 0; the CPU at
  those instants is interpolated between samples): the steady-state cost.

The peer, measured in the same run: a bare rclpy echo pair - one process publishing
sensor_msgs/JointState at 1 kHz (a paced loop on an EventsExecutor) and one answering each with a
std_msgs/Float64MultiArray (the EventsExecutor echo of :mod:`clhbvs_ros.bench.ros`) -
for ``--peer-s`` seconds; its CPU seconds per second (= per sim second in real time) is what
rclpy itself costs at the demo's rate. Other processes on the machine load it: the load
average before and after is printed with the table.

``--recorder-costs`` runs :func:`clhbvs_ros.bench.recorder_cost.recorder_costs` instead
(where a recorder's time goes at the demo's rates).
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time

from clhbvs_ros.lib.procs import cpu_s

from .ros import _ECHO_EVENTS

# <repository>/clhbvs_ros/bench/cpu.py
_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
NODES = ("sim_bridge", "controller_node", "feature_node", "homography_node", "recorder")
#: Realtime goals [CPU s per sim s]; feature_node + homography_node together.
GOALS = {"sim_bridge": 0.35, "controller_node": 0.25, "recorder": 0.15,
         "feature_node + homography_node": 0.15, "total": 1.0}
SAMPLE_S = 0.1
_PROGRESS = re.compile(r"sim t =\s*([0-9.]+)")

#: The peer's publisher: JointState at 1 kHz (paced loop, EventsExecutor), counts replies.
_PUBLISHER = """
import sys, time, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
seconds = float(sys.argv[1])
rclpy.init()
n = Node('echo_pair_publisher')
pub = n.create_publisher(JointState, '/joint_states', 10)
got = [0]
n.create_subscription(Float64MultiArray, '/effort_controller/commands',
                      lambda m: got.__setitem__(0, got[0] + 1), 10)
msg = JointState()
msg.name = [f'panda_joint{i}' for i in range(1, 8)]
msg.position = [0.0] * 7
msg.velocity = [0.0] * 7
sent = [0]
def tick():
    msg.header.stamp = n.get_clock().now().to_msg()
    pub.publish(msg)
    sent[0] += 1
ex = EventsExecutor()
ex.add_node(n)
end = time.monotonic() + 30
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
time.sleep(1.0)
print('start', flush=True)
t0 = time.monotonic()
k = 0
while True:
    now = time.monotonic()
    if now - t0 >= seconds:
        break
    target = t0 + k * 1e-3                  # 1 kHz, catching up after an overrun
    if now < target:
        ex.spin_once(timeout_sec=target - now)
        continue
    tick()
    k += 1
    ex.spin_once(timeout_sec=0.0)
print(f'stop {sent[0]} {got[0]} {time.monotonic() - t0:.3f}', flush=True)
"""


def _children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children", encoding="ascii") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


def _node_name(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            argv = f.read().split(b"\0")
    except OSError:
        return None
    for a in argv[:3]:
        a = a.decode(errors="replace")
        if "/lib/clhbvs_ros/" in a and os.path.basename(a) in NODES:
            return os.path.basename(a)
    return None


class Sampler:
    """Sample the CPU time of processes every SAMPLE_S in a thread; (t, cpu) per process."""

    def __init__(self):
        self.samples = {}           # key -> [(monotonic t, cpu s)]
        self.pids = {}              # key -> pid
        self.parents = []           # (pid, naming function): their children are adopted
        self.marks = []             # (monotonic t, label, value)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def watch(self, key, pid):
        """Sample ``pid`` under the name ``key``."""
        self.pids[key] = pid
        self.samples.setdefault(key, [])

    def adopt_children(self, pid, name):
        """Also sample every child of ``pid`` for which ``name(child)`` gives a name."""
        self.parents.append((pid, name))

    def start(self):
        """Start sampling."""
        self._thread.start()
        return self

    def stop(self):
        """Take a last sample and stop."""
        self._stop.set()
        self._thread.join()

    def _loop(self):
        while True:
            stop = self._stop.is_set()
            for parent, name in self.parents:
                known = set(self.pids.values())
                for c in _children(parent):
                    if c not in known:
                        key = name(c)
                        if key and key not in self.pids:
                            self.watch(key, c)
            now = time.monotonic()
            for key, pid in list(self.pids.items()):
                c = cpu_s(pid)
                if c is not None:
                    self.samples[key].append((now, c))
            if stop:
                return
            self._stop.wait(SAMPLE_S)

    def total(self, key):
        """CPU time of ``key`` at its last sample [s] (its start to its exit)."""
        s = self.samples.get(key)
        return s[-1][1] if s else float("nan")

    def at(self, key, t):
        """CPU time of ``key`` at monotonic time ``t`` (interpolated) [s]."""
        s = self.samples.get(key) or []
        if not s:
            return float("nan")
        if t <= s[0][0]:
            return s[0][1]
        for (t0, c0), (t1, c1) in zip(s, s[1:]):
            if t0 <= t <= t1:
                return c0 + (c1 - c0) * (t - t0) / (t1 - t0) if t1 > t0 else c1
        return s[-1][1]


def _follow(path, sampler, stop):
    """Mark (monotonic time, sim time) of each recorder progress line as it is written."""
    f, rest = None, ""
    try:
        while not stop.is_set():
            if f is None:
                try:
                    f = open(path, encoding="utf-8", errors="replace")
                except OSError:
                    stop.wait(0.05)
                    continue
            chunk = f.read()
            now = time.monotonic()
            if chunk:
                *lines, rest = (rest + chunk).split("\n")
                for line in lines:
                    m = _PROGRESS.search(line)
                    if m:
                        sampler.marks.append((now, float(m.group(1))))
            stop.wait(0.05)
    finally:
        if f is not None:
            f.close()


def run_demo(mode, duration, log=print):
    """Run the demo in ``mode`` for ``duration`` sim s; return its per-process figures."""
    with tempfile.TemporaryDirectory(prefix=f"clhbvs_cpu_{mode}_") as out:
        cmd = ["bash", os.path.join(_ROOT, "scripts", "demo_sim.sh"), "--duration",
               f"{duration:g}", "--out", out] + (["--realtime"] if mode == "realtime" else [])
        os.makedirs(os.path.join(out, "logs"), exist_ok=True)
        t0 = time.monotonic()
        with open(os.path.join(out, "demo.log"), "w", encoding="utf-8") as dlog:
            proc = subprocess.Popen(cmd, stdout=dlog, stderr=subprocess.STDOUT,
                                    start_new_session=True)
            sampler = Sampler()
            sampler.adopt_children(proc.pid, _node_name)
            sampler.start()
            stop = threading.Event()
            follower = threading.Thread(target=_follow, args=(
                os.path.join(out, "logs", "recorder_progress.log"), sampler, stop), daemon=True)
            follower.start()
            try:
                rc = proc.wait(timeout=120 + 20 * duration)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, 2)
                proc.wait(timeout=30)
                rc = "timeout"
            finally:
                stop.set()
                follower.join()
                sampler.stop()
        wall = time.monotonic() - t0
        if rc != 0:
            with open(os.path.join(out, "demo.log"), encoding="utf-8", errors="replace") as f:
                tail = f.read()[-600:]
            raise RuntimeError(f"demo_sim.sh ({mode}) exited {rc}: {tail.strip()}")
    missing = [n for n in NODES if n not in sampler.samples]
    if missing:
        raise RuntimeError(f"{mode}: processes not seen: {', '.join(missing)}")
    moving = [(t, s) for t, s in sampler.marks if s > 0.0]
    if len(moving) < 2 or moving[-1][1] - moving[0][1] <= 0:
        raise RuntimeError(f"{mode}: fewer than two progress lines with sim time advancing")
    (ta, sa), (tb, sb) = moving[0], moving[-1]
    procs = {}
    for n in NODES:
        procs[n] = {"all": sampler.total(n) / duration,
                    "run": (sampler.at(n, tb) - sampler.at(n, ta)) / (sb - sa),
                    "cpu_s": sampler.total(n)}
    log(f"  {mode}: {duration:g} sim s in {wall:.1f} s wall (run window {sa:.1f} -> "
        f"{sb:.1f} sim s over {tb - ta:.1f} s wall)")
    return {"mode": mode, "duration_s": duration, "wall_s": wall,
            "window_sim_s": sb - sa, "window_wall_s": tb - ta, "procs": procs}


def echo_pair(seconds):
    """Run the bare rclpy echo pair at 1 kHz for ``seconds``; its CPU per second."""
    echo = subprocess.Popen([sys.executable, "-c", _ECHO_EVENTS], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    pub = subprocess.Popen([sys.executable, "-c", _PUBLISHER, f"{seconds:g}"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           start_new_session=True)
    sampler = Sampler()
    sampler.watch("publisher", pub.pid)
    sampler.watch("echo", echo.pid)
    sampler.start()
    t_start = t_stop = None
    stop_line = ""
    try:
        for line in pub.stdout:
            if line.startswith("start"):
                t_start = time.monotonic()
            elif line.startswith("stop"):
                t_stop, stop_line = time.monotonic(), line
        pub.wait(timeout=60)
        err = pub.stderr.read()
    finally:
        from clhbvs_ros.lib.procs import stop_process
        time.sleep(2 * SAMPLE_S)
        stop_process(echo)
        if pub.poll() is None:
            stop_process(pub)
        sampler.stop()
    if t_start is None or t_stop is None:
        raise RuntimeError(f"echo pair: the publisher did not run ({err.strip()[-300:]})")
    _, sent, got, dt = stop_line.split()
    sent, got, dt = int(sent), int(got), float(dt)
    out = {"seconds": dt, "sent": sent, "answered": got, "rate_hz": sent / dt}
    for key in ("publisher", "echo"):
        out[key] = {"all": sampler.total(key) / dt,
                    "run": (sampler.at(key, t_stop) - sampler.at(key, t_start)) /
                    (t_stop - t_start)}
    return out


def _load():
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def measure(lockstep_s=10.0, realtime_s=12.0, peer_s=10.0, modes=("lockstep", "realtime"),
            log=print):
    """Run the demo in each mode and the echo pair; return every figure (JSON-ready)."""
    res = {"load_before": _load(), "modes": {}}
    for mode in modes:
        res["modes"][mode] = run_demo(mode, lockstep_s if mode == "lockstep" else realtime_s,
                                      log)
    res["peer"] = echo_pair(peer_s)
    p = res["peer"]
    log(f"  echo pair: {p['sent']} JointState in {p['seconds']:.1f} s ({p['rate_hz']:.0f} Hz), "
        f"{p['answered']} answered")
    res["load_after"] = _load()
    return res


def _row_values(procs, key):
    vals = {n: procs[n][key] for n in NODES}
    vals["feature_node + homography_node"] = vals["feature_node"] + vals["homography_node"]
    vals["total"] = sum(procs[n][key] for n in NODES)
    return vals


def table(res):
    """Return the figures as Markdown lines: process | per mode all / run | goal | ratio."""
    modes = list(res["modes"])
    peer = res["peer"]
    echo = peer["echo"]["run"]
    pair = peer["echo"]["run"] + peer["publisher"]["run"]
    head = "| process |" + "".join(
        f" {m}: all / run [CPU s per sim s] |" for m in modes) + \
        " goal (realtime, run) | realtime run / echo node | realtime run / echo pair |"
    lines = [head, "|---" * (len(modes) + 4) + "|"]
    vals = {m: (_row_values(res["modes"][m]["procs"], "all"),
                _row_values(res["modes"][m]["procs"], "run")) for m in modes}
    for name in NODES + ("feature_node + homography_node", "total"):
        cells = "".join(f" {vals[m][0][name]:.2f} / {vals[m][1][name]:.2f} |" for m in modes)
        goal = GOALS.get(name)
        rt = vals["realtime"][1][name] if "realtime" in vals else None
        g = "-" if goal is None else f"<= {goal:.2f}" + (
            "" if rt is None else (" met" if rt <= goal else " **not met**"))
        r1 = "-" if rt is None else f"{rt / echo:.1f}x"
        r2 = "-" if rt is None else f"{rt / pair:.1f}x"
        label = f"**{name}**" if name == "total" else name
        lines.append(f"| {label} |{cells} {g} | {r1} | {r2} |")
    for key, label in (("publisher", "peer: 1 kHz JointState publisher"),
                       ("echo", "peer: echo node (Float64MultiArray reply)")):
        v = peer[key]
        cells = "".join(f" {v['all']:.2f} / {v['run']:.2f} (per s) |" for _ in modes)
        lines.append(f"| {label} |{cells} - | - | - |")
    return lines


def notes(res):
    """One paragraph: what was run, on what load."""
    p = res["peer"]
    runs = "; ".join(f"{m} {r['duration_s']:g} sim s in {r['wall_s']:.1f} s wall "
                     f"(run window {r['window_sim_s']:.1f} sim s)"
                     for m, r in res["modes"].items())
    return (f"`python -m clhbvs_ros.bench.cpu` ({runs}; `bash scripts/demo_sim.sh "
            f"[--realtime] --duration S`, the paper's scenario, recorder on). all: CPU from "
            f"process start to exit / sim s; run: CPU while sim time advanced / the sim time "
            f"it advanced. Peer in the same run: bare rclpy echo pair at "
            f"{p['rate_hz']:.0f} Hz for {p['seconds']:.0f} s ({p['answered']}/{p['sent']} "
            f"answered), CPU s per s. Load average {res['load_before']:.1f} -> "
            f"{res['load_after']:.1f} on {os.cpu_count()} cores.")


def main(argv=None):
    """CLI: measure, print the table, optionally write JSON."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.cpu",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--lockstep-s", type=float, default=10.0, help="lockstep sim seconds")
    ap.add_argument("--realtime-s", type=float, default=12.0, help="realtime sim seconds")
    ap.add_argument("--peer-s", type=float, default=10.0, help="echo pair seconds")
    ap.add_argument("--modes", default="lockstep,realtime",
                    help="comma-separated: lockstep, realtime (default both)")
    ap.add_argument("--json", default=None, help="also write the figures here")
    ap.add_argument("--recorder-costs", action="store_true",
                    help="instead: where a recorder's time goes (see the module docstring)")
    args = ap.parse_args(argv)
    if args.recorder_costs:
        from .recorder_cost import recorder_costs
        res = recorder_costs(args.peer_s)
        if args.json:
            with open(args.json, "w", encoding="utf-8") as f:
                json.dump(res, f, indent=2)
        return 0
    modes = tuple(m for m in args.modes.split(",") if m)
    if not modes or set(modes) - {"lockstep", "realtime"}:
        print(f"cpu: error: --modes = {args.modes!r}: expected lockstep and/or realtime",
              file=sys.stderr)
        return 2
    for name in ("lockstep_s", "realtime_s", "peer_s"):
        if not getattr(args, name) > 0:
            print(f"cpu: error: --{name.replace('_', '-')} = {getattr(args, name)!r}: must "
                  f"be > 0", file=sys.stderr)
            return 2
    res = measure(args.lockstep_s, args.realtime_s, args.peer_s, modes)
    print("\n".join(table(res)))
    print(notes(res))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
