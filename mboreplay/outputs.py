"""The replay's outputs: the estimates as a table (Parquet, CSV, NPZ) or as an MCAP log.

`write_output(result, path)` writes, atomically, the table of `ReplayResult.table()` (`time`
and `tau_ext.<policy>.<joint>` columns), or an MCAP file with the estimates and the phases as
ROS 2 topics on the input's time base, to open next to the original in Foxglove or
PlotJuggler. The MCAP messages are serialised in batches by the layout-aware byte template of
mboreplay.record.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mboreplay.atomic import write_atomically
from mboreplay.errors import ReplayError

if TYPE_CHECKING:
    from mboreplay.replay import ReplayResult

TABLE_SUFFIXES = (".parquet", ".csv", ".npz")
OUTPUT_SUFFIXES = (*TABLE_SUFFIXES, ".mcap")
TOPIC_PREFIX = "/mboreplay/tau_ext/"
PHASES_TOPIC = "/mboreplay/phases"
TOE_FORCES_PREFIX = "/mboreplay/toe_forces/"


def write_output(result: ReplayResult, path: str | Path) -> Path:
    """Write the table (.parquet, .csv, .npz) or an MCAP log (.mcap), atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise ReplayError(
            f"{path}: unknown output type {suffix or '(none)'}; use one of "
            f"{', '.join(OUTPUT_SUFFIXES)}"
        )
    if suffix == ".mcap":
        return _write_mcap(result, path)
    table = result.table()
    if suffix == ".parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise ReplayError(
                f"{path}: writing Parquet needs pyarrow, which is not installed; "
                "pip install pyarrow, or write .csv or .npz"
            ) from None

        def parquet(tmp: Path) -> None:
            meta = {b"mboreplay": json.dumps(result.to_dict(path), default=str).encode()}
            tab = pa.table(table).replace_schema_metadata(meta)
            pq.write_table(tab, tmp)

        return write_atomically(path, parquet)
    if suffix == ".csv":
        names = list(table)
        data = np.column_stack([table[n] for n in names])

        def csv(tmp: Path) -> None:
            np.savetxt(tmp, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")

        return write_atomically(path, csv)

    def npz(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez(f, allow_pickle=False, **table)

    return write_atomically(path, npz)


def _write_mcap(result: ReplayResult, path: Path) -> Path:
    """Estimates as sensor_msgs/JointState per policy, phases as quad_msgs/GRFArray.

    With the quad-sdk preset's estimator model, the toe forces too, as quad_msgs/GRFArray per
    policy (vectors in FL, BL, FR, BR order, as body_force/toe_forces).

    Each topic's messages differ from one example (serialised by rosbags) only in the header
    stamp and the values, so they are filled in one batch by a record.Template. Stamps and log
    times are start_ns + t, the input's time base; stale points (inside a gap) are left out.
    """
    from mboreplay.quadsdk import Builders
    from mboreplay.record import LogWriter, Template

    est = result.estimate
    keep = np.flatnonzero(est.valid)
    stamps = result.start_ns + np.round(est.t[keep] * 1e9).astype(np.int64)
    nj = len(est.joints)
    with LogWriter(path, "mcap-ros2") as w:
        b = Builders(w.store)

        def write_batch(topic_name: str, msgtype: str, example: object,
                        values: dict[str, np.ndarray]) -> None:
            topic = w.topic(topic_name, msgtype)
            template = Template(w.store, msgtype, w.serialize(example, msgtype), not w.ros1)
            rows = template.fill_batch(values, stamps)
            for i, ns in enumerate(stamps.tolist()):
                w.write_raw(topic, ns, rows[i].tobytes())

        for pol, values in est.tau_ext.items():
            write_batch(f"{TOPIC_PREFIX}{pol}", "sensor_msgs/msg/JointState",
                        b.joint_state(0, est.joints, np.zeros(0), np.zeros(0), np.zeros(nj)),
                        {"effort": values[keep]})
        for pol, forces in (result.toe_forces or {}).items():
            n_legs = forces.shape[1]
            write_batch(f"{TOE_FORCES_PREFIX}{pol}", "quad_msgs/msg/GRFArray",
                        b.grf_array(0, [False] * n_legs),
                        {"vectors.*.*": forces[keep].reshape(len(keep), 3 * n_legs)})
        if result.phases is not None and est.stance:
            legs = list(est.stance)
            write_batch(PHASES_TOPIC, "quad_msgs/msg/GRFArray",
                        b.grf_array(0, [False] * len(legs)),
                        {"contact_states": np.column_stack([est.stance[leg][keep]
                                                            for leg in legs])})
    return path
