"""CSV and plain-text logs → JointLog.

A table holds no serialized messages and no type definitions, so it does not open as a
`source.Source`: it is read and assembled here in one step, with `timing`'s repairs, while
bags and MCAP files go through `containers` and `assemble`.

The default layout: a `time` column in seconds, `<joint>.position`, `<joint>.velocity` and
`<joint>.effort` columns, and optional `<leg>.contact` columns (a leg by any common name,
with a threshold per profile: mboreplay.ingest.csvcontact). A TOML profile maps other
layouts:

    [csv]
    time = "Time"            # column name (or index, for header = false)
    time_scale = 0.001       # ms → s
    delimiter = ","
    header = true            # false: columns are numbered from 0, or named by `columns`
    [csv.joints.joint_1]     # model joint name → its columns
    position = "Position1"
    velocity = "Velocity1"
    effort = "Cur1"
    effort_scale = 0.11      # current → torque

`layout = "files"` reads one value per line from separate files in a directory, row-major
(sample, joint), as in the Franka Panda identification logs:

    [csv]
    layout = "files"
    joints = ["panda_joint1", ...]
    files = { time = "t.txt", position = "q.txt", velocity = "qd.txt", effort = "tau.txt" }
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any
from warnings import catch_warnings, simplefilter

import numpy as np

from mboreplay.errors import LogFormatError, ProfileError
from mboreplay.ingest import timing
from mboreplay.ingest.csvcontact import contact_flags
from mboreplay.ingest.profiles import Profile, shipped_profiles
from mboreplay.log import JointLog, LogMeta, Stream
from mboreplay.timegrid import find_gaps

QUANTITIES = ("position", "velocity", "effort")
#: How a missing velocity column is made from position (said in the warning).
VELOCITY_FILTER = "central differences, then a centred 5-sample moving average"


def _fill_velocity(t_s: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Velocity (units of q per s) from position: `VELOCITY_FILTER`."""
    if len(t_s) < 2:
        return np.zeros_like(q)
    qd = np.gradient(q, t_s, axis=0)
    if len(t_s) < 5:
        return qd
    kernel = np.ones(5) / 5.0
    padded = np.pad(qd, ((2, 2), (0, 0)), mode="edge")
    return np.stack([np.convolve(padded[:, j], kernel, mode="valid")
                     for j in range(q.shape[1])], axis=1)


def _load_numbers(text: str, delimiter: str) -> tuple[np.ndarray, np.ndarray | None]:
    """The table's numbers, and where its cells were blank (None: no blank cell).

    A blank cell (PlotJuggler writes them where a series has no sample at a row's time) is
    missing, not zero: it reads as NaN and its mask is returned, so the caller can say so.
    """
    from io import StringIO

    with catch_warnings():  # "input contained no data": our error says it
        simplefilter("ignore", UserWarning)
        try:
            return np.loadtxt(StringIO(text), delimiter=delimiter, ndmin=2,
                              dtype=np.float64), None
        except ValueError as err:
            if "''" not in str(err):
                raise

        def number(cell: str) -> float:
            return float(cell) if cell.strip() else np.nan

        data = np.loadtxt(StringIO(text), delimiter=delimiter, ndmin=2, dtype=np.float64,
                          converters=number)
        cells = (row.split(delimiter) for row in text.splitlines() if row.strip())
        blank = np.array([[not c.strip() for c in row] for row in cells], dtype=bool)
    return data, blank if blank.shape == data.shape else np.isnan(data)


def _read_table(
    path: Path, delimiter: str | None, header: bool
) -> tuple[list[str], np.ndarray, np.ndarray | None]:
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            sample = f.read(4096)
            f.seek(0)
            if delimiter is None:
                try:
                    delimiter = csv.Sniffer().sniff(sample, delimiters=",;\t ").delimiter
                except csv.Error:
                    delimiter = ","
            names: list[str] = []
            if header:
                names = [c.strip() for c in next(csv.reader(f, delimiter=delimiter))]
            data, blank = _load_numbers(f.read(), delimiter)
    except (UnicodeDecodeError, StopIteration) as err:
        raise LogFormatError(f"{path}: not a text table ({type(err).__name__})") from None
    except ValueError as err:
        raise LogFormatError(f"{path}: not a numeric table after the header ({err})") from None
    if data.size == 0:
        raise LogFormatError(f"{path}: the table has no rows")
    if not header:
        names = [str(i) for i in range(data.shape[1])]
    if len(names) != data.shape[1]:
        raise LogFormatError(
            f"{path}: the header names {len(names)} columns but rows have {data.shape[1]}"
        )
    return names, data, blank


def _blank_gaps(
    path: Path, log: JointLog, t_s: np.ndarray, names: list[str], blank: np.ndarray,
    used: list[int],
) -> None:
    """Warn about the blank cells of the columns read, and make their rows gaps in `log`.

    The rows themselves are dropped as non-finite; a gap (the kept samples on either side)
    keeps the observer from integrating across them even where the gap rule would not see
    one missing row.
    """
    counts = blank[:, used].sum(axis=0)
    if not counts.any():
        return
    shown = [f"{names[c]} ({int(n)})" for c, n in zip(used, counts, strict=True) if n]
    more = f" and {len(shown) - 6} more columns" if len(shown) > 6 else ""
    rows = np.flatnonzero(blank[:, used].any(axis=1))
    log.meta.warnings.append(
        f"{path.name}: {int(counts.sum())} blank cells read as missing, in {len(rows)} rows"
        f" (columns {', '.join(shown[:6])}{more}); those rows are gaps")
    known = np.isfinite(t_s)
    before = np.maximum.accumulate(np.where(known, np.arange(len(t_s)), -1))
    at = t_s[before[rows].clip(0)] - t_s[np.flatnonzero(known)].min() if known.any() else []
    gaps = set(log.meta.gaps)
    for when in np.unique(np.asarray(at, dtype=np.float64)):
        i = int(np.searchsorted(log.t, when, side="right"))
        if 0 < i < len(log.t) and not any(a <= log.t[i - 1] and log.t[i] <= b
                                          for a, b in gaps):
            gaps.add((float(log.t[i - 1]), float(log.t[i])))
    log.meta.gaps = sorted(gaps)


def _column(names: list[str], data: np.ndarray, key: Any, path: Path) -> np.ndarray:
    key = str(key)
    if key not in names:
        shown = ", ".join(names[:12]) + (" …" if len(names) > 12 else "")
        raise ProfileError(f"{path}: no column {key!r}; the columns are: {shown}")
    return data[:, names.index(key)]


def _hint(names: list[str]) -> str:
    """What would read a table the csv profile cannot: `header = false`, or a TOML profile."""
    try:
        [float(n) for n in names]
    except ValueError:
        return ("Map the columns with --profile FILE.toml ([csv] time = ..., [csv.joints.NAME]"
                " position/velocity/effort = column; README, CSV and text profiles), or use a"
                f" shipped profile ({', '.join(shipped_profiles())})")
    return ("Its first row is numbers, not a header: use --profile FILE.toml with [csv]"
            " header = false and columns by index (time = 0, position = 1, ...; README, CSV"
            " and text profiles)")


def _default_mapping(names: list[str]) -> dict[str, dict[str, str]]:
    joints: dict[str, dict[str, str]] = {}
    for name in names:
        base, _, quantity = name.rpartition(".")
        if quantity in QUANTITIES and base:
            joints.setdefault(base, {})[quantity] = name
    return joints


def read_csv(path: Path, profile: Profile) -> JointLog:
    """Ingest a CSV file (or a directory of value-per-line files) with a csv-based profile."""
    opts = profile.options.get("csv", {})
    if opts.get("layout") == "files":
        return _read_files(path, profile, opts)
    names, data, blank = _read_table(path, opts.get("delimiter"), bool(opts.get("header", True)))
    if "columns" in opts:
        if len(opts["columns"]) != data.shape[1]:
            raise ProfileError(
                f"{profile.path}: csv.columns names {len(opts['columns'])} columns;"
                f" {path} has {data.shape[1]}"
            )
        names = [str(c) for c in opts["columns"]]
    time_key = opts.get("time", "time")
    mapping = opts.get("joints") or _default_mapping(names)
    if not mapping or str(time_key) not in names:
        shown = ", ".join(names[:12]) + (" …" if len(names) > 12 else "")
        raise ProfileError(
            f"{path}: no joint data; profile {profile.name} expects a {time_key!r} column and"
            f" <joint>.position/.velocity/.effort columns. The file has: {shown}. {_hint(names)}"
        )
    t_s = _column(names, data, time_key, path) * float(opts.get("time_scale", 1.0))
    joints = tuple(mapping)
    cols = {}
    absent: dict[str, dict[str, str]] = {q: {} for q in QUANTITIES}
    for quantity in QUANTITIES:
        block = np.zeros((len(data), len(joints)))
        for j, joint in enumerate(joints):
            spec = mapping[joint]
            if quantity not in spec:
                where = (f"csv.joints.{joint}.{quantity} in the profile" if opts.get("joints")
                         else f"column '{joint}.{quantity}'")
                absent[quantity][joint] = f"{quantity} of {joint} ({where})"
                continue
            scale = float(spec.get(f"{quantity}_scale", 1.0))
            block[:, j] = _column(names, data, spec[quantity], path) * scale
        cols[quantity] = block
    contact = contact_flags(names, data, opts, path, profile.path)  # legs by any common name
    log = _assemble(path, profile, t_s, joints, cols, contact, absent, "csv")
    if blank is not None:
        read = [str(time_key)] + [str(v) for spec in mapping.values() for k, v in spec.items()
                                  if k in QUANTITIES]
        _blank_gaps(path, log, t_s, names, blank, [names.index(c) for c in read if c in names])
    return log


def _read_files(path: Path, profile: Profile, opts: dict[str, Any]) -> JointLog:
    if not path.is_dir():
        raise ProfileError(f"{path}: profile {profile.name} reads a directory of files")
    joints = tuple(opts.get("joints", ()))
    files = opts.get("files", {})
    if not joints or "time" not in files:
        raise ProfileError(f"{profile.path}: layout 'files' needs csv.joints and csv.files.time")

    def values(name: str) -> np.ndarray:
        f = path / name
        if not f.is_file():
            raise LogFormatError(f"{f}: file named by profile {profile.name} is missing")
        try:
            with catch_warnings():
                simplefilter("ignore", UserWarning)
                v = np.loadtxt(f, dtype=np.float64, ndmin=1)
        except ValueError as err:
            raise LogFormatError(f"{f}: not one number per line ({err})") from None
        if v.size == 0:
            raise LogFormatError(f"{f}: no values")
        return v

    t_s = values(files["time"]) * float(opts.get("time_scale", 1.0))
    cols = {}
    absent: dict[str, dict[str, str]] = {q: {} for q in QUANTITIES}
    for quantity in QUANTITIES:
        if quantity not in files:
            cols[quantity] = np.zeros((len(t_s), len(joints)))
            absent[quantity] = {j: f"{quantity} of {j} (csv.files.{quantity} in the profile)"
                                for j in joints}
            continue
        v = values(files[quantity])
        if v.size != len(t_s) * len(joints):
            raise LogFormatError(
                f"{path / files[quantity]}: {v.size} values; expected {len(t_s)} samples ×"
                f" {len(joints)} joints"
            )
        cols[quantity] = v.reshape(len(t_s), len(joints)) * float(opts.get(f"{quantity}_scale", 1))
    return _assemble(path, profile, t_s, joints, cols, {}, absent, "text-files")


def _assemble(
    path: Path,
    profile: Profile,
    t_s: np.ndarray,
    joints: tuple[str, ...],
    cols: dict[str, np.ndarray],
    contact: dict[str, np.ndarray],
    absent: dict[str, dict[str, str]],
    fmt: str,
) -> JointLog:
    """Order, dedupe and check the rows; fill what the file lacks (see `_fill_velocity`)."""
    warnings: list[str] = []
    if absent["position"]:
        shown = ", ".join(list(absent["position"].values())[:3])
        raise ProfileError(f"{path}: profile {profile.name} finds no {shown}")
    ns = np.round(t_s * 1e9).astype(np.int64)
    order, warn = timing.order_and_dedupe(ns, path.name)
    warnings += warn
    ok, warn = timing.finite_rows([t_s[order]] + [cols[q][order] for q in QUANTITIES], path.name)
    warnings += warn
    order = order[ok]
    if len(order) == 0:
        raise LogFormatError(f"{path}: no usable rows")
    t = t_s[order] - t_s[order[0]]
    gaps, warn = find_gaps(t, path.name)
    warnings += warn
    qd = cols["velocity"][order]
    missing_qd = [j for j, joint in enumerate(joints) if joint in absent["velocity"]]
    if missing_qd:
        qd[:, missing_qd] = _fill_velocity(t, cols["position"][order][:, missing_qd])
        warnings.append(
            f"{path.name}: no velocity for {len(missing_qd)} joint(s)"
            f" ({', '.join(list(absent['velocity'].values())[:3])}); differentiated from position"
            f" ({VELOCITY_FILTER})")
    streams = {}
    if contact:
        legs = tuple(contact)
        streams["contact_measured"] = Stream(
            t.copy(),
            {"contact": np.stack([contact[k][order] for k in legs], axis=1)},
            legs,
            "csv",
            "log",
        )
    meta = LogMeta(
        format=fmt,
        profile=profile.name,
        time_base="log",
        gaps=gaps,
        sources={"joints": path.name},
        warnings=warnings,
        missing_effort=list(absent["effort"].values()),
    )
    return JointLog(
        t,
        round(float(t_s[order[0]]) * 1e9),
        joints,
        cols["position"][order],
        qd,
        cols["effort"][order],
        streams,
        meta,
    )
