"""Benchmark: `identification.identify` with the geometric method on 4 legs × 60 s at 500 Hz.

Run it as a script (pytest does not collect it: it defines no `test_*` functions):

    python tests/benchmarks/bench_identify.py [--seconds 60] [--repeats 3] [--tiny]

It simulates Spirit's four legs in the air (identification.synthetic: ±20 % bodies, friction,
armature, encoder/velocity/current noise) along a multi-sine excitation, then times, in the
same run and as the best of `--repeats`:

- `identify(..., method="geometric")` end to end: filtering, the per-sample pinocchio
  regressor, noise levels, the QR reduction, lmi and the γ rule's geometric solves;
- the same programs (lmi, then the geometric γ search) on the full, un-reduced whitened
  residual instead of its QR reduction: the baseline the reduction must beat.

Target (printed, never asserted): identify ≤ 10 s. It ends with the process's peak memory.
The exit code reflects correctness only: 1 when the reduced and the full programs disagree
(γ, data term or θ), else 0.

`--tiny` (the suite's run, a few seconds): 4 s of excitation, one repeat; the target is not
judged (it is set for 60 s of log).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from identification.blas import single_threaded_blas
from identification.excitation import fourier_excitation
from identification.identify import Identification, IdentifyOptions, identify
from identification.programs import ConvexProgram, LeastSquares, select_gamma
from identification.regressor import stack_full
from identification.synthetic import SensorModel, measure, perturbed_truth
from mboreplay.robot import RobotModel

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for tests.*

from tests.benchmarks.peak_memory import peak_memory_line

TARGET_S = 10.0


def _full(result: Identification) -> LeastSquares:
    """The whitened residual with every row: what the QR reduction replaces."""
    weights = {j: 1.0 / s for j, s in result.noise_nm.items()}
    return LeastSquares(*stack_full(list(result.train.blocks.values()), weights,
                                    result.layout.size))


def _programs(ls: LeastSquares, result: Identification) -> tuple[float, float, np.ndarray]:
    """lmi then the geometric γ rule, as identify runs them: (γ, data term, θ)."""
    lmi = ConvexProgram("lmi", ls, result.whitening).solve()
    geo = ConvexProgram("geometric", ls, result.whitening)
    sol, _ = select_gamma(geo, lmi.data_term, result.info.rank / ls.rows)
    return float(sol.gamma or 0.0), sol.data_term, sol.theta


def main() -> int:
    """Run the benchmark; print the figures; exit 1 on a correctness failure."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="log duration (s)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tiny", action="store_true",
                    help="a run of a few seconds: --seconds 4 --repeats 1 (explicit sizes "
                         "still win); the target is not judged")
    if ap.parse_known_args()[0].tiny:
        ap.set_defaults(seconds=4.0, repeats=1)
    args = ap.parse_args()

    robot = RobotModel.load("spirit")
    t0 = time.perf_counter()
    truth = perturbed_truth(robot, 1, friction=dict.fromkeys(robot.joint_names, (0.3, 0.03)))
    ex = fourier_excitation(robot, args.seconds, 500.0, base_hz=0.25, seed=2, amplitude_rad=0.8)
    log = measure(robot, truth, ex, SensorModel(), seed=3)
    print(
        f"simulated {len(robot.legs)} legs × {args.seconds:g} s at 500 Hz "
        f"({len(log)} samples, {len(log.joints)} joints) in {time.perf_counter() - t0:.2f} s"
    )

    best, result = np.inf, None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        result = identify([log], robot, IdentifyOptions(method="geometric"))
        best = min(best, time.perf_counter() - t0)
    assert result is not None
    geo = result.best.solution
    lmi = result.results["lmi"].solution
    solve_s = geo.solver.seconds + lmi.solver.seconds
    print(
        f"identify (geometric): {best:.2f} s (target ≤ {TARGET_S:g} s: "
        f"{'not judged at --tiny' if args.tiny else 'met' if best <= TARGET_S else 'MISSED'}); "
        f"{result.train.samples} samples kept, "
        f"{result.train.rows} rows, {result.layout.size} parameters, rank {result.info.rank}"
    )
    print(
        f"  of which solver time {solve_s:.2f} s over {geo.solver.solves + lmi.solver.solves} "
        f"solves (γ = {geo.gamma:.3g}); the rest is filtering, regressor, QR, checks"
    )

    with single_threaded_blas():
        reduced_best, full_best = np.inf, np.inf
        reduced = full = None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            reduced = _programs(result.least_squares, result)
            reduced_best = min(reduced_best, time.perf_counter() - t0)
        ls_full = _full(result)
        for _ in range(max(1, args.repeats - 1)):
            t0 = time.perf_counter()
            full = _programs(ls_full, result)
            full_best = min(full_best, time.perf_counter() - t0)
    assert reduced is not None and full is not None
    print(
        f"programs on the QR-reduced residual ({result.least_squares.R.shape[0]} rows): "
        f"{reduced_best:.2f} s"
    )
    print(f"programs on the full residual ({ls_full.R.shape[0]} rows): {full_best:.2f} s")
    print(f"ratio full / reduced: {full_best / reduced_best:.1f}×")

    same_gamma = abs(np.log10(reduced[0]) - np.log10(full[0])) < 1e-9
    # Clarabel stops at a relative gap of 1e-7 on the objective (data term + γ·regulariser,
    # O(1)); the data term alone may move along the regulariser's near-flat directions by more
    # (measured: 2e-8 on one machine, 1.4e-6 on another, same versions). 1e-5 is still 10x
    # under the γ rule's slack (rank/rows ≥ 1e-4), the coarsest thing the result depends on.
    same_f = abs(reduced[1] - full[1]) <= 1e-5 * max(1.0, abs(full[1]))
    dtheta = float(np.abs(reduced[2] - full[2]).max() / np.abs(full[2]).max())
    print(
        f"same solution: γ {same_gamma}, data term {same_f} "
        f"({reduced[1]:.9g} vs {full[1]:.9g}), max |Δθ|/max|θ| = {dtheta:.1e}"
    )
    print(peak_memory_line())
    return 0 if (same_gamma and same_f and dtheta < 1e-3) else 1


if __name__ == "__main__":
    sys.exit(main())
