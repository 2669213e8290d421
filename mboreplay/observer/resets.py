"""Where each reset policy resets the observer, per chain, on the observer's grid.

A policy's resets for one chain (`reset_points`) are the grid's restarts (the start and after
every gap) and, from the chain's planned lift-offs: `match` sets p̂ = p at each lift-off;
`swing` forces the output to 0 for a window after it and restarts from p̂ = 0 at the first
point after the window. The exact runner flattens every chain's resets of a policy into one
`ResetPlan` before the first chunk (`flat_plan`), so that a chunk applies them all at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mboreplay.timegrid import first_at_or_after

#: Reset kinds: p̂ = 0 (and the Euler scheme's r_old = 0), or p̂ = p (r = 0).
ZERO, MOMENTUM = 0, 1
#: The kind of a plan entry that is no reset: the state carried in from the previous chunk.
CARRIED = -1


@dataclass
class Resets:
    """For one policy and one group of joints: sorted reset points, kinds and zeroed windows."""

    pos: np.ndarray  # grid indices
    kind: np.ndarray  # ZERO or MOMENTUM
    zeroed: list[tuple[int, int]]  # [start, end) grid ranges where the output is forced to 0


def reset_points(policy: str, t: np.ndarray, restarts: np.ndarray, init_kind: int,
                 lift_offs: np.ndarray | None, touchdowns: np.ndarray | None,
                 window_s: float, window_from: str = "lift_off") -> Resets:
    """Reset points of a policy for one chain on the grid `t` (restarting at `restarts`).

    The restarts have kind `init_kind`. Later entries win at the same grid point. A `swing`
    window counts from the lift-off, or with `window_from="last_stance_tick"` from the grid
    point before the first swing point (Quad-SDK's t_up; a lift-off at the grid's first point
    has none, and is not re-zeroed).
    """
    pos = [restarts]
    kind = [np.full(len(restarts), init_kind)]
    zeroed: list[tuple[int, int]] = []
    m = len(t)
    if policy != "none" and lift_offs is not None and len(lift_offs):
        g0 = first_at_or_after(t, lift_offs)
        on_grid = g0 < m
        g0, lo = g0[on_grid], lift_offs[on_grid]
        if policy == "match":
            pos.append(g0)
            kind.append(np.full(len(g0), MOMENTUM))
        else:
            if window_from == "last_stance_tick":
                known = g0 >= 1
                g0, lo = g0[known], t[g0[known] - 1]
            elif window_from != "lift_off":
                raise ValueError(f"window_from {window_from!r}: lift_off or last_stance_tick")
            end = lo + window_s
            if touchdowns is not None and len(touchdowns):
                nxt = np.searchsorted(touchdowns, lo, side="right")
                has = nxt < len(touchdowns)
                td = np.where(has, touchdowns[np.minimum(nxt, len(touchdowns) - 1)], np.inf)
                end = np.minimum(end, td)
            g1 = first_at_or_after(t, end)  # t − t_up ≥ window: the first point updated again
            g1 = np.maximum(g1, g0)
            nonempty = g1 > g0
            zeroed = list(zip(g0[nonempty].tolist(), g1[nonempty].tolist(), strict=True))
            after = g1[g1 < m]
            pos.append(after)
            kind.append(np.full(len(after), ZERO))
    p = np.concatenate(pos)
    k = np.concatenate(kind)
    order = np.argsort(p, kind="stable")
    p, k = p[order], k[order]
    last = np.ones(len(p), dtype=bool)
    last[:-1] = p[1:] != p[:-1]
    return Resets(p[last], k[last], zeroed)


def waiting_until(resets: Resets, start: int) -> Resets:
    """`resets` with nothing computed before grid point `start`: output 0, then p̂ = 0 there."""
    if start <= 0:
        return resets
    keep = resets.pos > start
    pos = np.concatenate([[start], resets.pos[keep]])
    kind = np.concatenate([[ZERO], resets.kind[keep]])
    zeroed = [(0, start)] + [(a, b) for a, b in resets.zeroed if b > start]
    return Resets(pos, kind, zeroed)


@dataclass
class JointGroup:
    """Joint rows that reset together (one chain), with the leg whose phases they follow."""

    rows: np.ndarray
    leg: str | None
    sel: slice | np.ndarray = field(init=False)  # the rows, as a slice when contiguous

    def __post_init__(self) -> None:
        r = self.rows
        contiguous = len(r) and np.array_equal(r, np.arange(r[0], r[0] + len(r)))
        self.sel = slice(int(r[0]), int(r[0]) + len(r)) if contiguous else r


@dataclass
class ResetPlan:
    """One policy's reset points for every chunk, flattened over the joint rows (exact preset).

    Entries are sorted by chunk, then row, then position; each chunk starts every row with an
    entry at its first point (a reset there, or the state carried in: kind CARRIED). Per
    entry: its flat index row·n + column into the chunk's J × n arrays, its column, kind and the
    number of points it holds (up to the row's next entry), so that one `np.repeat` builds a
    J × n hold.
    """

    bounds: list[int]  # chunk c's entries are [bounds[c], bounds[c + 1])
    flat: np.ndarray
    col: np.ndarray
    row: np.ndarray
    momentum: np.ndarray  # kind == MOMENTUM
    lead: np.ndarray  # kind == CARRIED
    count: np.ndarray
    group_first: np.ndarray  # chunks × groups: offset of each group's first entry
    group_len: np.ndarray  # chunks × groups: entries of each group
    row_last: np.ndarray  # chunks × rows: offset of each row's last entry
    group_rows: np.ndarray  # groups: the number of joint rows of each


def flat_plan(resets: list[Resets], groups: list[JointGroup], edges: np.ndarray,
              nj: int) -> ResetPlan | None:
    """The flattened plan of one policy over chunks [edges[c], edges[c + 1]), or None.

    None when its layout does not allow one: it needs the groups to be contiguous runs of rows
    in increasing order covering every row, and a reset at point 0 of every group (always so:
    the grid restarts there).
    """
    spans: list[slice] = []
    row0 = 0
    for grp in groups:
        if not isinstance(grp.sel, slice) or grp.sel.start != row0:
            return None
        spans.append(grp.sel)
        row0 = grp.sel.stop
    if row0 != nj:
        return None
    m = int(edges[-1])
    starts = edges[:-1]
    lens = np.diff(edges)
    parts: list[tuple[np.ndarray, ...]] = []
    for span, rs in zip(spans, resets, strict=True):
        if len(rs.pos) == 0 or rs.pos[0] != 0:
            return None
        lead = starts[1:][~np.isin(starts[1:], rs.pos)]
        pos = np.concatenate([rs.pos, lead])
        kind = np.concatenate([rs.kind, np.full(len(lead), CARRIED, dtype=rs.kind.dtype)])
        order = np.argsort(pos, kind="stable")
        pos, kind = pos[order], kind[order]
        count = np.diff(pos, append=m)
        chunk = np.searchsorted(edges, pos, side="right") - 1
        for r in range(span.start, span.stop):
            parts.append((np.full(len(pos), r), pos, kind, count, chunk))
    row, pos, kind, count, chunk = (np.concatenate(x) for x in zip(*parts, strict=True))
    order = np.argsort(chunk, kind="stable")  # (chunk, row, position) order
    row, pos, kind, count, chunk = row[order], pos[order], kind[order], count[order], chunk[order]
    col = pos - starts[chunk]
    flat = row * lens[chunk] + col
    nc = len(starts)
    bounds = np.searchsorted(chunk, np.arange(nc + 1))
    # offsets, inside each chunk's entries, of every row's first entry (every row has one)
    key = chunk * nj + row  # sorted
    first = np.searchsorted(key, np.arange(nc * nj + 1))
    row_first = first[:-1].reshape(nc, nj) - bounds[:-1, None]
    row_last = first[1:].reshape(nc, nj) - bounds[:-1, None] - 1
    group_first = row_first[:, np.array([span.start for span in spans])]
    group_len = np.diff(group_first, axis=1, append=np.diff(bounds)[:, None])
    group_rows = np.array([span.stop - span.start for span in spans])
    return ResetPlan(bounds.tolist(), flat, col, row, kind == MOMENTUM, kind == CARRIED, count,
                     group_first, group_len, row_last, group_rows)
