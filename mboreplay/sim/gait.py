"""The trot schedule (DOMAIN.md §2): per-leg phase, planned contact, lift-off and touchdown."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OFFSETS = (0.0, 0.5, 0.5, 0.0)  # FL, BL, FR, BR


@dataclass(frozen=True)
class Gait:
    """A periodic gait: stance for the first `duty` of each leg's cycle."""

    period_s: float = 0.54
    duty: float = 0.5
    offsets: tuple[float, ...] = OFFSETS
    start_s: float = 0.5  # all legs stand until then

    def phase(self, t: float) -> np.ndarray:
        """Phase in [0, 1) per leg (stance first); before `start_s`, 0."""
        if t < self.start_s:
            return np.zeros(len(self.offsets))
        return ((t - self.start_s) / self.period_s + np.asarray(self.offsets)) % 1.0

    def stance(self, t: float) -> np.ndarray:
        """Planned contact per leg."""
        if t < self.start_s:
            return np.ones(len(self.offsets), dtype=bool)
        return self.phase(t) < self.duty

    @property
    def swing_s(self) -> float:
        """Swing duration (s)."""
        return (1 - self.duty) * self.period_s

    @property
    def stance_s(self) -> float:
        """Stance duration (s)."""
        return self.duty * self.period_s

    def swing_progress(self, t: float) -> np.ndarray:
        """0 at lift-off, 1 at touchdown, for legs in swing (nan for legs in stance)."""
        ph = self.phase(t)
        s = (ph - self.duty) / (1 - self.duty)
        return np.where(self.stance(t), np.nan, s)

    def last_liftoff(self, t: float) -> np.ndarray:
        """Time of each swinging leg's lift-off (nan in stance)."""
        return t - self.swing_progress(t) * self.swing_s

    def next_touchdown(self, t: float) -> np.ndarray:
        """Time of each swinging leg's next touchdown (nan in stance)."""
        return t + (1 - self.swing_progress(t)) * self.swing_s
