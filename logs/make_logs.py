"""Regenerate the sample logs in this directory (see logs/README.md).

Every log comes from the simulation bench (`mboreplay simulate`), deterministic for its seeds;
`sample_trot.bag` is a synthetic kinematic log kept for the ingestion examples.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mboreplay.sim.run import RunOptions, simulate
from mboreplay.sim.synthetic import write_synthetic_log

HERE = Path(__file__).resolve().parent

#: name → (scenario, controller, duration s, format)
SAMPLES: dict[str, tuple[str, str, float, str]] = {
    "free.bag": ("free", "default", 6.0, "bag"),
    "bungee.bag": ("bungee", "underbrush", 10.0, "bag"),
    "bungee_default.bag": ("bungee", "default", 8.0, "bag"),
    "mixed_rosbag2": ("mixed", "underbrush", 10.0, "rosbag2-mcap"),
    "wire.bag": ("wire", "underbrush", 6.0, "bag"),
    "excitation.bag": ("excitation", "default", 12.0, "bag"),
    # one log per remaining Table I strategy on bungee cords A-D, each long enough to be
    # judged: past the last cord (d > 3.0 + reach 0.30 + pass 0.03 m: always-retract at
    # 8.35 s, high-step at 7.93 s with these seeds), or stopped in front of one for longer
    # than the stall window (knee-forward stops at cord B at 5.64 s; 1 s stall window)
    "always_retract.bag": ("bungee", "always-retract", 8.8, "bag"),
    "high_step.bag": ("bungee", "high-step", 8.5, "bag"),
    "knee_forward.bag": ("bungee", "knee-forward", 7.5, "bag"),
    # and one per Table II obstacle type (the underbrush controller)
    "soft.bag": ("soft", "underbrush", 7.5, "bag"),
    "rope.bag": ("rope", "underbrush", 9.0, "bag"),  # past the second rope at 8.48 s
    "rigid.bag": ("rigid", "underbrush", 6.3, "bag"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=HERE)
    parser.add_argument("names", nargs="*", help="only these samples")
    args = parser.parse_args()
    path = args.out / "sample_trot.bag"
    if not args.names or path.name in args.names:
        write_synthetic_log(path, "bag", duration_s=4.0, seed=0, compression="lz4")
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    for name, (scenario, controller, duration, fmt) in SAMPLES.items():
        if args.names and name not in args.names:
            continue
        opts = RunOptions(scenario, controller, duration_s=duration, seed=0, truth_seed=1)
        compression = "bz2" if fmt == "bag" else "zstd"
        summary = simulate(opts, args.out / name, fmt, compression)  # type: ignore[arg-type]
        size = (
            sum(p.stat().st_size for p in (args.out / name).rglob("*") if p.is_file())
            if (args.out / name).is_dir()
            else (args.out / name).stat().st_size
        )
        print(f"wrote {args.out / name} ({size / 1e6:.2f} MB): {json.dumps(summary)}")


if __name__ == "__main__":
    main()
