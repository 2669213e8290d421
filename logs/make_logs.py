"""Regenerate the sample logs in this directory (see logs/README.md).

Until the simulation bench lands, the sample is a synthetic Quad-SDK log: a kinematic trot with
every topic the quad-sdk profile reads. It is deterministic for a given seed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mboreplay.synthetic import write_synthetic_log

HERE = Path(__file__).resolve().parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=HERE)
    args = parser.parse_args()
    path = args.out / "sample_trot.bag"
    write_synthetic_log(path, "bag", duration_s=4.0, seed=0, compression="lz4")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
