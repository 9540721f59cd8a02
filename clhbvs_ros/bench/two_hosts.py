"""The 1 kHz joint state -> command round trip across two hosts (network namespaces).

Run in the robot's namespace by ``scripts/demo_two_hosts.sh``::

    ip netns exec NS_ROBOT python -m clhbvs_ros.bench.two_hosts --peer-netns NS_VISION

This process plays the robot (``/joint_states`` at 1 kHz, like sim_bridge or franka_ros2);
the answering process runs in ``--peer-netns`` (the other host): controller_node, then the
bare rclpy echo node (the peer of :mod:`clhbvs_ros.bench.ros`); the same echo node in this
namespace is the same-host reference measured in the same run. Needs root (ip netns exec).

``--compare DIR_A DIR_B`` compares two demo run folders instead (demo_two_hosts.sh
--compare): the Table II analogs byte for byte, every joint state (position, velocity) and
every x_hat estimate at the stamps both bags hold, bit for bit, and run.csv without the
commanded-torque columns (resampled at the recorder's receive times, which depend on the
transport, not on the control) and u_r, v_r (medians over the recorded span, which depends
on where each recorder stopped). Exit 1 when anything differs.
"""

import argparse
import os
import sys

import numpy as np

from .ros import _ECHO, _LIB, _config, _pct, round_trip


def _line(name, lat, missed, seconds):
    return (f"{name}: p50 {_pct(lat, 50):.3f} ms, p99 {_pct(lat, 99):.3f} ms, "
            f"> 1 ms {100 * np.mean(lat > 1) if lat.size else float('nan'):.2f} %, "
            f"missed {missed} of {int(seconds * 1000)}")


def _by_stamp(msgs, fields):
    out = {}
    for _, m in msgs:
        key = (m.header.stamp.sec, m.header.stamp.nanosec)
        out[key] = tuple(tuple(float(x) for x in getattr(m, f)) if hasattr(
            getattr(m, f), "__len__") else float(getattr(m, f)) for f in fields)
    return out


def _point_by_stamp(msgs):
    return {(m.header.stamp.sec, m.header.stamp.nanosec): (m.point.x, m.point.y, m.point.z)
            for _, m in msgs}


def compare(dir_a, dir_b):
    """Compare two demo run folders; return (lines to print, identical)."""
    import csv
    from ..bag_plot import read_bag
    lines, same = [], True
    ta, tb = (open(os.path.join(d, "table.md"), encoding="utf-8").read() for d in (dir_a, dir_b))
    n_rows = sum(1 for ln in ta.splitlines() if ln.startswith("| ") and ln[2:3].isdigit())
    if ta == tb:
        lines.append(f"table.md: identical ({n_rows} Table II rows)")
    else:
        same = False
        lines.append("table.md: DIFFERS")
    bags = [read_bag(os.path.join(d, "bag")) for d in (dir_a, dir_b)]
    checks = (("/joint_states", lambda ms: _by_stamp(ms, ("position", "velocity"))),
              ("/clhbvs/x_hat", _point_by_stamp))
    for topic, key in checks:
        a, b = (key(bag[topic]) for bag in bags)
        common = sorted(set(a) & set(b))
        diff = [k for k in common if a[k] != b[k]]
        if not common or diff:
            same = False
            first = f", first at t = {diff[0][0] + 1e-9 * diff[0][1]:.3f} s" if diff else ""
            lines.append(f"{topic}: DIFFERS at {len(diff)} of {len(common)} common stamps"
                         + first)
        else:
            lines.append(f"{topic}: bit-identical at all {len(common)} common stamps "
                         f"({len(a)} and {len(b)} recorded)")
    ra, rb = ([r for r in csv.reader(open(os.path.join(d, "run.csv"), encoding="utf-8"))]
              for d in (dir_a, dir_b))
    # tau: resampled at the recorder's receive times (transport timing); u_r, v_r: medians
    # over the recorded span (where each recorder stopped). Every other column is stamped.
    keep = [i for i, c in enumerate(ra[0]) if not c.startswith("tau") and c not in
            ("u_r", "v_r")]
    pa = [[r[i] for i in keep] for r in ra[1:]]
    pb = [[r[i] for i in keep] for r in rb[1:]]
    # the rows both recordings cover (at the ends a topic may be interpolated in one and
    # not the other: nan beside a value, an artefact of where each recorder stopped)
    rows = [i for i in range(min(len(pa), len(pb))) if "nan" not in pa[i] + pb[i]]
    bad = [i for i in rows if pa[i] != pb[i]]
    if ra[0] != rb[0] or bad or not rows:
        same = False
        lines.append(f"run.csv (without tau, u_r, v_r): DIFFERS in {len(bad)} of {len(rows)} rows"
                     + (f", first at t = {pa[bad[0]][0]}" if bad else ""))
    else:
        lines.append(f"run.csv (without tau, u_r, v_r): identical in all {len(rows)} rows "
                     f"both cover "
                     f"({len(keep)} columns, 6 significant digits)")
    lines += _diagnose(dir_a, dir_b, bags)
    return lines, same


def _diagnose(dir_a, dir_b, bags):
    """Why two runs may differ that is not the transport: a timed-out wait, a lossy bag."""
    notes = []
    for d, bag in zip((dir_a, dir_b), bags):
        log = os.path.join(d, "logs", "controller_node.log")
        text = open(log, encoding="utf-8", errors="replace").read() \
            if os.path.exists(log) else ""
        waits = text.count("within vision_wait_timeout_s")
        if waits:
            notes.append(f"note: {d}: the controller's wait for a frame's measurement timed "
                         f"out {waits} time(s) (a wall-clock timeout: lockstep is then not "
                         f"deterministic, the runs cannot be equal)")
        log = os.path.join(d, "logs", "sim_bridge.log")
        if os.path.exists(log) and "no command within lockstep_timeout_s" in \
                open(log, encoding="utf-8", errors="replace").read():
            notes.append(f"note: {d}: the bridge stepped without a command after "
                         f"lockstep_timeout_s (a wall-clock timeout: the runs cannot be equal)")
        js = bag["/joint_states"]
        if js:
            last = js[-1][1].header.stamp
            expected = int(round((last.sec + 1e-9 * last.nanosec) * 1000.0)) + 1
            if len(js) < 0.99 * expected:
                notes.append(f"note: {d}: the recorder kept {len(js)} of {expected} joint "
                             f"states ({100.0 * len(js) / expected:.0f} %): the bag is "
                             f"incomplete, its Table II analog may miss rows")
    return notes


def main(argv=None):
    """Measure and print the three round trips (or compare two run folders)."""
    ap = argparse.ArgumentParser(prog="python -m clhbvs_ros.bench.two_hosts")
    ap.add_argument("--peer-netns", help="network namespace of the other host")
    ap.add_argument("--seconds", type=float, default=5.0, help="length of each 1 kHz run")
    ap.add_argument("--compare", nargs=2, metavar=("DIR_A", "DIR_B"),
                    help="compare two demo run folders instead")
    args = ap.parse_args(argv)
    if args.compare:
        lines, same = compare(*args.compare)
        print("\n".join(lines))
        return 0 if same else 1
    if not args.peer_netns:
        ap.error("--peer-netns is required (or --compare DIR_A DIR_B)")
    there = ["ip", "netns", "exec", args.peer_netns]
    ctl = [os.path.join(_LIB, "controller_node"), "--ros-args", "--params-file",
           _config("controller_node.yaml"), "-p", "switch_period_s:=0.0"]
    s = args.seconds
    lat, missed, _ = round_trip(there + ctl, s)
    print(_line(f"cross-host controller_node joint_state->command at 1 kHz ({s:g} s)",
                lat, missed, s), flush=True)
    peer, peer_missed, _ = round_trip(there + [sys.executable, "-c", _ECHO], s)
    print(_line("cross-host bare rclpy echo node", peer, peer_missed, s), flush=True)
    local, local_missed, _ = round_trip([sys.executable, "-c", _ECHO], s)
    print(_line("same-host bare rclpy echo node (peer, same run)", local, local_missed, s))
    if local.size and peer.size:
        print(f"cross-host / same-host echo p50: {_pct(peer, 50) / _pct(local, 50):.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
