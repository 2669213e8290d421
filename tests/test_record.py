"""The byte template of mboreplay.record: a batch of messages equals one-by-one filling and
rosbags' own serialization of the same values, in both encodings."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mboreplay.quadsdk import JOINT_NAMES, Builders
from mboreplay.record import LogWriter, Template


@pytest.mark.parametrize("fmt", ["bag", "mcap-ros2"])
def test_fill_batch_rows_equal_fill_and_rosbags(tmp_path: Path, fmt: str) -> None:
    rng = np.random.default_rng(11)
    n = 5
    # stamps across a second boundary, one at 0 and one with sec in the upper int32 range
    stamps = np.array([0, 999_999_999, 1_000_000_000, 1_700_000_123_456_789_012,
                       2_000_000_000_999_999_999], dtype=np.int64)
    effort = rng.normal(size=(n, 12))
    contact = rng.integers(0, 2, size=(n, 4)).astype(bool)
    force = rng.normal(size=(n, 12))
    kp = rng.normal(size=(n, 12))  # float32 in MotorCommand: every path rounds it the same way
    with LogWriter(tmp_path / ("x.bag" if fmt == "bag" else "x.mcap"), fmt) as w:
        b = Builders(w.store)
        cases = [
            ("sensor_msgs/msg/JointState",
             b.joint_state(0, JOINT_NAMES, np.zeros(0), np.zeros(0), np.zeros(12)),
             {"effort": effort},
             lambda i: b.joint_state(int(stamps[i]), JOINT_NAMES, np.zeros(0), np.zeros(0),
                                     effort[i])),
            ("quad_msgs/msg/GRFArray", b.grf_array(0, [False] * 4),
             {"contact_states": contact, "vectors.*.*": force},
             lambda i: b.grf_array(int(stamps[i]), contact[i], forces=force[i])),
            ("quad_msgs/msg/LegCommandArray", b.leg_command_array(0),
             {"leg_commands.*.motor_commands.*.kp": kp},
             lambda i: b.leg_command_array(int(stamps[i]), kp=kp[i])),
        ]
        for msgtype, example, values, message in cases:
            template = Template(w.store, msgtype, w.serialize(example, msgtype), not w.ros1)
            rows = template.fill_batch(values, stamps)
            assert rows.shape == (n, len(template.raw)) and rows.dtype == np.uint8
            for i in range(n):
                one = template.fill({k: v[i] for k, v in values.items()}, int(stamps[i]))
                assert rows[i].tobytes() == one, (msgtype, i)
                assert one == w.serialize(message(i), msgtype), (msgtype, i)
            # without stamps the example's stamp stays
            plain = template.fill_batch(values)
            assert plain[0].tobytes() == template.fill({k: v[0] for k, v in values.items()})


def test_fill_batch_refuses_values_of_the_wrong_shape(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "x.mcap", "mcap-ros2") as w:
        b = Builders(w.store)
        msgtype = "sensor_msgs/msg/JointState"
        raw = w.serialize(b.joint_state(0, JOINT_NAMES, [], [], np.zeros(12)), msgtype)
        template = Template(w.store, msgtype, raw, cdr=True)
        with pytest.raises(ValueError, match="values of shape"):
            template.fill_batch({"effort": np.zeros((3, 11))})
        with pytest.raises(ValueError, match="values of shape"):
            template.fill_batch({"effort": np.zeros((3, 12))}, np.zeros(4, dtype=np.int64))
        assert template.fill_batch({"effort": np.zeros((0, 12))}).shape == (0, len(raw))
