"""Benchmark: the vectorised observer replay against a per-sample Python loop with pinocchio.

Run it as a script (pytest does not collect it: it defines no `test_*` functions):

    python tests/benchmarks/bench_replay.py [--minutes 10] [--loop-samples 20000] [--tiny]

It synthesises a 12-joint, 500 Hz log of Spirit (the kinematic trot of mboreplay.sim.synthetic,
with ±2 % jitter on the sample period and planned contact), then times, in the same run:

- the baseline: for each sample, pin.crba + pin.computeCoriolisMatrix +
  pin.computeGeneralizedGravity, p = M·q̇, β = G − Cᵀ·q̇ and one Euler update of the observer
  (one policy). It is timed on the first `--loop-samples` samples and extrapolated to the whole
  log (it is linear in the number of samples), and the printout says so;
- `mboreplay.observer.observe` with the exact preset (every sample, three reset policies);
- the same with the quad-sdk preset (250 Hz ticks, three policies), for reference;
- `mboreplay.dynamics.BatchDynamics` alone (p and β for every sample).

Replays are timed as the best of `--repeats`; the speed-up is reported in CPU time (steadier on
a shared machine) and in wall time. Targets (printed, never asserted): the exact replay ≥ 50×
faster than the loop, one hour of log in ≤ 2 s, peak memory ≤ 2 GB for one hour (the process's
peak RSS, log included). With `--minutes 60` the hour is measured; otherwise time and memory
are scaled linearly from the measured duration (an overestimate of memory: the interpreter and
libraries do not grow with the log). The exit code reflects correctness only: 1 when the
replay's p and β differ from the loop's on the timed subset by more than 1e-9, else 0.

`--tiny` (the suite's run, about a second): 6 s of log, 1000 loop samples, one repeat; every
figure is printed, but the targets are not judged (fixed costs dominate so short a log, and
scaling its memory to an hour would multiply the interpreter's too).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import numpy as np
import pinocchio as pin

from mboreplay.dynamics import BatchDynamics
from mboreplay.log import JointLog, LogMeta, Stream
from mboreplay.observer import make_config, observe
from mboreplay.phases import detect_phases
from mboreplay.quadsdk import JOINT_NAMES, LEGS
from mboreplay.robot import RobotModel
from mboreplay.sim.synthetic import motion, planned_contact

RATE_HZ = 500
SPEED_TARGET = 50.0  # loop time / replay time
HOUR_TARGET_S = 2.0
MEMORY_TARGET_GB = 2.0


def synthesise(minutes: float, seed: int = 0) -> JointLog:
    """A Quad-SDK-shaped JointLog: 12 joints at 500 Hz with jitter, and planned contact."""
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 * RATE_HZ)
    t = np.cumsum(np.full(n, 1.0 / RATE_HZ) * (1 + rng.uniform(-0.02, 0.02, n)))
    t -= t[0]
    q, qd, tau = motion(t, seed)
    contact = planned_contact(t)
    streams = {"contact_plan": Stream(t.copy(), {"contact": contact}, LEGS, "synthetic")}
    return JointLog(t, 0, JOINT_NAMES, q, qd, tau, streams,
                    LogMeta(path="synthetic", profile="quad-sdk"))


def baseline(robot: RobotModel, log: JointLog, n: int) -> tuple[float, float, np.ndarray,
                                                                  np.ndarray]:
    """Wall and CPU seconds for n samples of the per-sample loop; and its p, β (Quad-SDK order)."""
    model, data = robot.model, robot.model.createData()
    vi = np.array([robot.v_index[j] for j in JOINT_NAMES])
    p_hat, r = np.zeros(12), np.zeros(12)
    gain = 25.0
    ps, betas = np.empty((n, 12)), np.empty((n, 12))
    qv, vv = np.zeros(12), np.zeros(12)
    wall, cpu = time.perf_counter(), time.process_time()
    for k in range(n):
        qv[vi], vv[vi] = log.q[k], log.qd[k]
        mass = pin.crba(model, data, qv)
        mass = np.triu(mass) + np.triu(mass, 1).T
        cor = pin.computeCoriolisMatrix(model, data, qv, vv)
        grav = pin.computeGeneralizedGravity(model, data, qv)
        p = (mass @ vv)[vi]
        beta = (grav - cor.T @ vv)[vi]
        dt = log.t[k + 1] - log.t[k] if k + 1 < len(log.t) else 0.0
        r_new = gain * (p - p_hat)
        p_hat = p_hat + (log.tau[k] - beta + r) * dt
        r = r_new
        ps[k], betas[k] = p, beta
    return time.perf_counter() - wall, time.process_time() - cpu, ps, betas


def best_of(repeats: int, run: object) -> tuple[float, float, object]:
    """The fastest of `repeats` runs of run(): (wall s, CPU s, last result)."""
    walls, cpus, result = [], [], None
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        result = run()  # type: ignore[operator]
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
        del result
        result = None
    return min(walls), min(cpus), result


def peak_gb() -> float:
    """The process's peak resident memory so far (Linux reports kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="log duration (default 10)")
    ap.add_argument("--loop-samples", type=int, default=20000,
                    help="samples of the per-sample loop to time (default 20000)")
    ap.add_argument("--repeats", type=int, default=3, help="replays to time; the best counts")
    ap.add_argument("--tiny", action="store_true",
                    help="a run of about a second: --minutes 0.1 --loop-samples 1000 --repeats 1 "
                         "(explicit sizes still win); targets not judged")
    if ap.parse_known_args()[0].tiny:
        ap.set_defaults(minutes=0.1, loop_samples=1000, repeats=1)
    args = ap.parse_args()

    def verdict(ok: bool, miss: str) -> str:
        return "(not judged at --tiny)" if args.tiny else "OK" if ok else miss
    robot = RobotModel.load("spirit")
    log = synthesise(args.minutes)
    n = len(log.t)
    hours = log.duration_s / 3600.0
    print(f"log: {n} samples x 12 joints, {log.duration_s:.0f} s at {log.rate_hz:.1f} Hz "
          f"(synthetic Spirit trot, jittered dt); q, qd, tau {3 * log.q.nbytes / 1e9:.2f} GB")
    phases = detect_phases(log, robot)

    loop_n = min(args.loop_samples, n)
    loop_wall, loop_cpu, p_ref, beta_ref = baseline(robot, log, loop_n)
    print(f"baseline per-sample loop (crba + Coriolis + gravity + Euler), timed on the first "
          f"{loop_n} samples and extrapolated linearly to all {n}: "
          f"{loop_cpu / loop_n * 1e6:.1f} us/sample CPU ({loop_wall / loop_n * 1e6:.1f} wall) "
          f"-> {loop_cpu / loop_n * n:.1f} s for this log, "
          f"{loop_cpu / loop_n * RATE_HZ * 3600:.0f} s per hour")

    dyn = BatchDynamics(robot, [robot.v_index[j] for j in JOINT_NAMES])
    p, beta = dyn.momentum_beta(log.q[:loop_n], log.qd[:loop_n])
    err = max(float(np.abs(p - p_ref).max()), float(np.abs(beta - beta_ref).max()))
    dyn_wall, dyn_cpu, _ = best_of(args.repeats, lambda: dyn.momentum_beta(log.q, log.qd))
    print(f"batch dynamics alone (p, beta): {dyn_cpu:.2f} s CPU ({dyn_wall:.2f} wall), "
          f"{n / dyn_cpu:,.0f} samples/s; max |difference| from the loop {err:.1e}")

    before = peak_gb()
    timings = {}
    for preset in ("exact", "quad-sdk"):
        cfg = make_config(preset, log.joints, robot.legs, quad_sdk_signs=True)
        timings[preset] = best_of(
            args.repeats, lambda cfg=cfg: len(observe(log, robot, cfg, phases, ticks="uniform").t))
    peak = peak_gb()
    wall, cpu, _ = timings["exact"]
    print(f"replay exact (every sample, policies none/swing/match, best of {args.repeats}): "
          f"{cpu:.2f} s CPU ({wall:.2f} wall), {n / cpu:,.0f} samples/s, "
          f"{cpu / hours:.2f} s per hour of log")
    qwall, qcpu, _ = timings["quad-sdk"]
    print(f"replay quad-sdk (250 Hz ticks, three policies): {qcpu:.2f} s CPU ({qwall:.2f} wall),"
          f" {qcpu / hours:.2f} s per hour of log")
    ratio, ratio_wall = loop_cpu / loop_n * n / cpu, loop_wall / loop_n * n / wall
    print(f"speed-up of the exact replay over the per-sample loop: {ratio:.0f}x in CPU time "
          f"({ratio_wall:.0f}x in wall time; the machine may be shared, CPU time is steadier) "
          f"(target >= {SPEED_TARGET:.0f}x) {verdict(ratio >= SPEED_TARGET, 'BELOW TARGET')}")
    per_hour = cpu / hours
    print(f"one hour of log: {per_hour:.2f} s CPU (target <= {HOUR_TARGET_S:.0f} s) "
          f"{verdict(per_hour <= HOUR_TARGET_S, 'ABOVE TARGET')}"
          + ("" if args.minutes >= 60 else " (scaled from the measured duration)"))
    if args.minutes >= 60:
        hour_gb, how = peak, "measured"
    else:  # the log, the outputs and the replay's chunks: all linear in the duration or fixed
        hour_gb, how = peak / hours, f"scaled from {peak:.2f} GB at {args.minutes:g} min"
    print(f"peak memory (process RSS, log included): {peak:.2f} GB (before the replays "
          f"{before:.2f} GB); one hour: {hour_gb:.2f} GB ({how}; target <= "
          f"{MEMORY_TARGET_GB:.0f} GB) {verdict(hour_gb <= MEMORY_TARGET_GB, 'ABOVE TARGET')}")
    return 0 if err <= 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
