"""Baseline against now: the changes beyond the tolerances, per log, leg and metric.

What is compared (the summaries of mboreplay.regress.stages):
- counts (swings, events, retractions, agreeing swings) exactly: an event or a decision either
  happened or did not;
- events by swing (the plan's, which the observer does not change): an event in a swing that had
  none is `new`, one that is no more `gone`; the others compare their trigger time (within
  `time_s`), peak (`peak_abs_nm` + `peak_rel`·|baseline|), joint and class;
- retractions: one overlapping a baseline retraction is the same decision, whose start and end
  compare within `time_s`; the others are `new` or `gone`;
- the check's mismatching swings by (swing, kind), and the first differing tick within `time_s`;
- τ̂ quantiles within `tau_abs_nm` + `tau_rel`·|baseline|;
- the log's content hash (another log under the same name), and anything else present on one
  side only.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from collections.abc import Iterator, Mapping, Sequence

#: The leg of a change that concerns the whole log.
WHOLE_LOG = "-"


@dataclass(frozen=True)
class Tolerances:
    """How closely now must match the baseline ([regress] in the configuration; see there)."""

    time_s: float = 0.001
    peak_abs_nm: float = 1e-5
    peak_rel: float = 1e-6
    tau_abs_nm: float = 1e-6
    tau_rel: float = 1e-6

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> Tolerances:
        """The tolerances of a configuration's [regress] section."""
        section = cfg["regress"]
        return cls(**{k: float(section[k]) for k in asdict(cls())})


@dataclass(frozen=True)
class Change:
    """One difference: where (log, leg, metric), the baseline's value, now's, and Δ.

    `delta` is now − baseline for numbers, else "new", "gone" or "changed".
    """

    log: str
    leg: str
    metric: str
    baseline: Any
    now: Any
    delta: Any

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return asdict(self)


def close(base: float | None, now: float | None, abs_tol: float, rel_tol: float) -> bool:
    """|now − base| ≤ abs_tol + rel_tol·|base| (both None counts as equal)."""
    if base is None or now is None:
        return base is None and now is None
    return abs(now - base) <= abs_tol + rel_tol * abs(base)


def compare_logs(base: Mapping[str, Any], now: Mapping[str, Any], tol: Tolerances,
                 only: Sequence[str] | None = None) -> list[Change]:
    """The changes of every log (baseline's `logs` against now's), in the logs' order.

    `only` restricts the comparison to those logs (a run over part of the baseline's corpus
    does not report the rest as gone).
    """
    names = list(only) if only is not None else sorted(set(base) | set(now))
    out: list[Change] = []
    for name in names:
        if name not in base:
            out.append(Change(name, WHOLE_LOG, "log", None, "new in the corpus", "new"))
        elif name not in now:
            out.append(Change(name, WHOLE_LOG, "log", "in the baseline", None, "gone"))
        else:
            out += compare_log(name, base[name], now[name], tol)
    return out


def compare_log(name: str, base: Mapping[str, Any], now: Mapping[str, Any],
                tol: Tolerances) -> list[Change]:
    """The changes of one log's summary."""
    out: list[Change] = []
    # a baseline from before the content hash (its "sha256" key) cannot say whether the bytes
    # changed: no change is claimed on it
    if "content_hash" in base and base.get("content_hash") != now.get("content_hash"):
        out.append(Change(name, WHOLE_LOG, "log.content_hash", base.get("content_hash"),
                          now.get("content_hash"), "changed"))
    for key, metric in (("preset", "log.preset"), ("duration_s", "log.duration_s"),
                        ("agreement", "check.agreement")):
        if base.get(key) != now.get(key):
            out.append(_scalar(name, WHOLE_LOG, metric, base.get(key), now.get(key)))
    legs_b, legs_n = base.get("legs", {}), now.get("legs", {})
    per_leg: list[Change] = []
    for leg in sorted(set(legs_b) | set(legs_n)):
        if leg not in legs_n or leg not in legs_b:
            out.append(Change(name, leg, "leg", "present" if leg in legs_b else None,
                              "present" if leg in legs_n else None,
                              "gone" if leg in legs_b else "new"))
            continue
        per_leg += _leg(name, leg, legs_b[leg], legs_n[leg], tol)
    # what a reviewer reads first: the decisions, the check, the events, then τ̂
    return out + sorted(per_leg, key=lambda c: SECTION_ORDER.index(section_of(c.metric)))


#: The order of a log's changes in a report.
SECTION_ORDER = ("log", "decisions", "check", "events", "tau_ext", "other")


def section_of(metric: str) -> str:
    """The part of a summary a change's metric belongs to (one of SECTION_ORDER)."""
    head = metric.split(".", 1)[0]
    return head if head in SECTION_ORDER else "other"


def _scalar(log: str, leg: str, metric: str, base: Any, now: Any) -> Change:
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (base, now))
    delta = (rounded_delta(now - base) if numbers
             else "new" if base is None else "gone" if now is None else "changed")
    return Change(log, leg, metric, base, now, delta)


def rounded_delta(x: float) -> float:
    """A difference shown without the round-off of the subtraction (10 significant digits)."""
    return x if isinstance(x, int) else float(f"{x:.10g}")


def _leg(log: str, leg: str, base: Mapping[str, Any], now: Mapping[str, Any],
         tol: Tolerances) -> list[Change]:
    out: list[Change] = []
    for section in sorted(set(base) | set(now)):
        b: Any = base.get(section)
        n: Any = now.get(section)
        if (b is None) != (n is None):
            out.append(Change(log, leg, section, "computed" if b is not None else None,
                              "computed" if n is not None else None,
                              "gone" if n is None else "new"))
        elif section == "events":
            out += _events(log, leg, b, n, tol)
        elif section == "decisions":
            out += _intervals(log, leg, "decisions.retraction", b["retractions"],
                              n["retractions"], tol.time_s)
        elif section == "check":
            out += _check(log, leg, b, n, tol)
        elif section == "tau_ext":
            out += [Change(log, leg, f"tau_ext.{path}", x, y,
                           "changed" if x is None or y is None else rounded_delta(y - x))
                    for path, x, y in _leaves(b, n)
                    if not close(x, y, tol.tau_abs_nm, tol.tau_rel)]
        elif b != n:
            out.append(_scalar(log, leg, section, b, n))
    return out


def _leaves(base: Any, now: Any, path: str = "") -> Iterator[tuple[str, Any, Any]]:
    """(dotted path, baseline value, now's value) of two nested mappings' leaves."""
    if isinstance(base, dict) and isinstance(now, dict):
        for key in sorted(set(base) | set(now)):
            yield from _leaves(base.get(key), now.get(key), f"{path}.{key}" if path else key)
    else:
        yield path, base, now


def _events(log: str, leg: str, base: Mapping[str, Any], now: Mapping[str, Any],
            tol: Tolerances) -> list[Change]:
    out: list[Change] = []
    for pol in sorted(set(base) | set(now)):
        b, n = base.get(pol), now.get(pol)
        name = f"events.{pol}"
        if b is None or n is None:
            out.append(Change(log, leg, name, b and "computed", n and "computed",
                              "new" if b is None else "gone"))
            continue
        for key in ("swings", "count"):
            if b[key] != n[key]:
                out.append(_scalar(log, leg, f"{name}.{key}", b[key], n[key]))
        by_b = {e["swing"]: e for e in b["triggers"]}
        by_n = {e["swing"]: e for e in n["triggers"]}
        for swing in sorted(set(by_b) | set(by_n)):
            x, y = by_b.get(swing), by_n.get(swing)
            if x is None or y is None:
                out.append(Change(log, leg, f"{name}.trigger", x, y,
                                  "new" if x is None else "gone"))
                continue
            at = f"{name}.swing {swing}"
            if not close(x["t_s"], y["t_s"], tol.time_s, 0.0):
                out.append(_scalar(log, leg, f"{at}.t_s", x["t_s"], y["t_s"]))
            if not close(x["peak_nm"], y["peak_nm"], tol.peak_abs_nm, tol.peak_rel):
                out.append(_scalar(log, leg, f"{at}.peak_nm", x["peak_nm"], y["peak_nm"]))
            for key in ("joint", "class"):
                if x[key] != y[key]:
                    out.append(Change(log, leg, f"{at}.{key}", x[key], y[key], "changed"))
    return out


def _intervals(log: str, leg: str, metric: str, base: list[list[float]],
               now: list[list[float]], time_s: float) -> list[Change]:
    """Intervals [start, end]: overlapping ones are the same decision; its ends may move."""
    out: list[Change] = []
    if len(base) != len(now):
        out.append(_scalar(log, leg, f"{metric}s", len(base), len(now)))
    pairs, gone, new = overlapping(base, now)
    out += [Change(log, leg, metric, iv, None, "gone") for iv in gone]
    out += [Change(log, leg, metric, None, iv, "new") for iv in new]
    for x, y in pairs:
        for i, end in enumerate(("start", "end")):
            if not close(x[i], y[i], time_s, 0.0):
                out.append(_scalar(log, leg, f"{metric}@{x[0]:.3f}s.{end}", x[i], y[i]))
    return out


def _check(log: str, leg: str, base: Mapping[str, Any], now: Mapping[str, Any],
           tol: Tolerances) -> list[Change]:
    out = [_scalar(log, leg, f"check.{key}", base[key], now[key])
           for key in ("swings", "agree") if base[key] != now[key]]
    keyed_b = {(m["swing"], m["kind"]): m for m in base["mismatches"]}
    keyed_n = {(m["swing"], m["kind"]): m for m in now["mismatches"]}
    for key in sorted(set(keyed_b) | set(keyed_n), key=lambda k: (k[0], k[1])):
        x, y = keyed_b.get(key), keyed_n.get(key)
        if x is None or y is None:
            out.append(Change(log, leg, "check.mismatch", x, y, "new" if x is None else "gone"))
        elif not close(x["tick_s"], y["tick_s"], tol.time_s, 0.0):
            out.append(_scalar(log, leg, f"check.mismatch@swing {key[0]}.tick_s", x["tick_s"],
                               y["tick_s"]))
    return out


def overlapping(base: Sequence[Sequence[float]], now: Sequence[Sequence[float]]) -> tuple[
        list[tuple[Any, Any]], list[Any], list[Any]]:
    """Pair intervals [start, end] that overlap (or touch), nearest start first.

    Both lists sorted by start; returns the pairs, and the unpaired of each.
    """
    starts = [iv[0] for iv in now]
    used: set[int] = set()
    pairs, gone = [], []
    for x in base:
        # now's intervals that start before x ends and end after x starts
        hi = bisect_right(starts, x[1])
        lo = bisect_left(starts, x[0])
        while lo > 0 and now[lo - 1][1] >= x[0]:
            lo -= 1
        free = [j for j in range(lo, hi) if j not in used and now[j][1] >= x[0]]
        if not free:
            gone.append(x)
            continue
        best = min(free, key=lambda j: abs(now[j][0] - x[0]))
        used.add(best)
        pairs.append((x, now[best]))
    return pairs, gone, [y for j, y in enumerate(now) if j not in used]
