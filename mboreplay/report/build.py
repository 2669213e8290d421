"""`build_report`: logs in, DIR/index.html and everything it references out.

Layout of DIR:
    index.html          the page (self-contained: inline CSS, relative links only)
    figures/NAME.png    every figure (and .svg, .pdf when asked for)
    data/NAME.csv       the rows behind every figure and table
    report.json         every file written and every table value (what --json prints)
The report is built in a temporary directory beside DIR and moved into place at the end, so a
failure leaves DIR as it was; an existing DIR is replaced only when it is a previous report
(it has a report.json written by this function) or empty. The page holds no time and no
absolute path: the same logs give the same page. A log that fails is reported (page, record)
and the others go on; with no usable log at all, nothing is written.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mboreplay import __version__
from mboreplay.errors import ConfigError, MboreplayError, ReportError
from mboreplay.paper import REACTION_CONTROLLER
from mboreplay.report.analysis import POLICIES, LogAnalysis, analyse
from mboreplay.report.classes import classes_section
from mboreplay.report.files import DataTable, csv_text, save_figure
from mboreplay.report.options import FORMATS, ReportOptions
from mboreplay.report.page import Section, bullets, para, render
from mboreplay.report.sections import (
    check_section,
    events_section,
    figure_section,
    identification_section,
    provenance_section,
    runs_section,
    table_i_section,
    table_ii_section,
)
from mboreplay.versions import REPORT_PACKAGES, describe, software

GENERATOR = "mboreplay report"


@dataclass
class BuildOptions:
    """Everything a report depends on besides its logs."""

    title: str = "mboreplay report"
    formats: tuple[str, ...] = ("png",)
    threshold_nm: float = 2.0
    truth_nm: float = 1.0  # [events] truth_nm (mboreplay.events.TRUTH_NM)
    reaction: Any = None  # ReactionParams (None: the defaults)
    report: ReportOptions = field(default_factory=ReportOptions)
    replay: dict[str, Any] = field(default_factory=dict)  # model, lock, params, preset
    config: dict[str, Any] = field(default_factory=dict)  # the effective configuration


def check_out(out: Path) -> None:
    """Refuse an output directory the report must not replace (before any work)."""
    parent = out.absolute().parent
    if not parent.is_dir():
        raise ConfigError(f"--out {out}: the directory {parent} does not exist; create it first")
    if out.exists() and not (out.is_dir() and (not any(out.iterdir()) or _is_report(out))):
        found = "a file" if not out.is_dir() else "a directory that is not a previous report"
        raise ConfigError(f"--out {out}: {found} (no report.json from {GENERATOR}); choose a "
                          "new or empty directory, or a previous report to replace")


def _is_report(path: Path) -> bool:
    try:
        return json.loads((path / "report.json").read_text(encoding="utf-8")).get(
            "generator") == GENERATOR
    except (OSError, ValueError, AttributeError):
        return False


def log_names(logs: Sequence[Path], args: Sequence[Path]) -> dict[Path, str]:
    """Each log's name as the page shows it: relative to the argument that named it.

    A log named on its own is its file name; one found in a directory is that directory's
    name and the path below it. Names are made unique with " (2)", " (3)", ….
    """
    out: dict[Path, str] = {}
    seen: dict[str, int] = {}
    for log in logs:
        name = log.name
        for arg in args:
            if arg.is_dir() and not (arg / "metadata.yaml").is_file() and log != arg:
                try:
                    rel = log.relative_to(arg)
                except ValueError:
                    continue
                name = f"{arg.resolve().name}/{rel.as_posix()}"
                break
        seen[name] = seen.get(name, 0) + 1
        out[log] = name if seen[name] == 1 else f"{name} ({seen[name]})"
    return out


def build_report(args: Sequence[str | Path], out: str | Path, read: Callable[[Path], Any],
                 options: BuildOptions | None = None,
                 step: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Write the report of the logs under `args` to `out`; its record (report.json).

    `read(path)` ingests one log (the CLI's read choices); `step(name)` is called after each
    log (a progress bar).
    """
    from mboreplay.corpus import expand
    from mboreplay.reaction import ReactionParams

    opts = options or BuildOptions()
    out = Path(out)
    check_out(out)
    bad = [f for f in opts.formats if f not in FORMATS]
    if bad:
        raise ConfigError(f"--format {','.join(bad)}: choose from {', '.join(FORMATS)}")
    paths = [Path(a) for a in args]
    logs = expand(paths)
    names = log_names(logs, paths)
    reaction = opts.reaction or ReactionParams()
    params = opts.replay.get("params")
    fit_against = ({k: v for k, v in opts.replay.items() if k != "params"}
                   if params not in (None, "truth") else None)
    analyses: list[LogAnalysis] = []
    errors: list[dict[str, str]] = []
    raw: list[str] = []  # the errors as they name the files given (for the exit-2 line)
    for path in logs:
        try:
            log = read(path)
            analyses.append(analyse(path, names[path], log, threshold_nm=opts.threshold_nm,
                                    reaction=reaction, margins=opts.report.margins,
                                    replay_options=opts.replay, fit_against=fit_against,
                                    truth_nm=opts.truth_nm))
        except MboreplayError as err:
            message = " ".join(str(err).split())
            raw.append(message)
            errors.append({"log": names[path], "error": _relative(message, path, names[path])})
        if step is not None:
            step(names[path])
    if not analyses:
        more = f" (and {len(raw) - 1} more)" if len(raw) > 1 else ""
        raise ReportError(f"no usable log: {raw[0] if raw else 'no logs'}{more}")
    params_file = None
    if params not in (None, "truth"):
        from mboreplay.params import Params

        params_file = Params.load(params)
    parent = out.absolute().parent
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        tmp.chmod(0o777 & ~_umask())
        record = _write(tmp, analyses, errors, opts, params_file,
                        None if params is None else Path(str(params)).name)
        _replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return record


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _replace(tmp: Path, out: Path) -> None:
    """Move the finished report onto `out` (a previous report is removed after)."""
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=tmp.parent))
        os.replace(out, old / "report")
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)


def _relative(message: str, path: Path, name: str) -> str:
    """A message without the log's path (as given, or absolute): the page names the log."""
    for form in (str(path.absolute()), str(path)):
        message = message.replace(f"{form}: ", "").replace(form, name)
    return message


def _write(tmp: Path, analyses: list[LogAnalysis], errors: list[dict[str, str]],
           opts: BuildOptions, params_file: Any, params_name: str | None) -> dict[str, Any]:
    """Compute the tables and figures, and write every file into `tmp`; the record."""
    from mboreplay.report.fig6 import draw_fig6
    from mboreplay.report.fig8 import draw_fig8
    from mboreplay.report.sweep import draw_sweep, sweep_rows
    from mboreplay.tables import runs_table, table_i, table_ii

    (tmp / "figures").mkdir()
    (tmp / "data").mkdir()
    margins = opts.report.margins
    walking = [a for a in analyses if a.walking]
    runs = [a.run() for a in walking]
    t1, t2, per_run = table_i(runs), table_ii(runs), runs_table(runs)
    sections: list[Section] = []
    data: dict[str, DataTable] = {}
    tables: dict[str, Any] = {"table1": t1, "table2": t2, "runs": per_run}

    sec, data["table1"] = table_i_section(t1, margins)
    sections.append(sec)
    sec, data["table2"] = table_ii_section(t2)
    sections.append(sec)
    sec, data["runs"] = runs_section(per_run, margins)
    sections.append(sec)

    thr = opts.threshold_nm
    sweep_logs = [a.name for a in sorted(walking, key=lambda a: a.name)
                  if a.log.stream("truth_contact") is not None]
    drawings = [draw_fig6(walking, thr, opts.report.fig6_cycles), draw_fig8(walking, thr),
                draw_sweep(sweep_rows(walking, opts.report.thresholds), thr, sweep_logs)]
    figures: dict[str, Any] = {}
    for drawn, anchor in zip(drawings, ("fig6", "fig8", "sweep"), strict=True):
        files = ([] if drawn.figure is None
                 else save_figure(drawn.figure, tmp / "figures", drawn.name, opts.formats))
        data.update(drawn.data)
        sections.append(figure_section(drawn, anchor, files))
        figures[drawn.name] = {"title": drawn.title, "files": [f"figures/{f}" for f in files],
                               "data": [f"data/{n}.csv" for n in drawn.data],
                               "info": drawn.info, "missing": drawn.missing,
                               "panels": drawn.panels}
    tables["sweep"] = data["sweep"].records()

    events_rows, all_events = _events(walking)
    sec, data["events_summary"] = events_section(events_rows, thr, "swing")
    data["events"] = all_events
    sections.append(sec)
    tables["events"] = data["events_summary"].records()
    sec, data["classes"], tables["classes"] = classes_section(walking)
    sections.append(sec)
    sec, data["check"] = check_section(_checks(walking))
    sections.append(sec)
    tables["check"] = data["check"].records()
    if params_file is not None:
        rows, bodies = _identification(params_file, walking)
        sec, data["identification"] = identification_section(
            params_file.provenance, rows, bodies, params_name or "")
        sections.append(sec)
        tables["identification"] = data["identification"].records()

    tool = f"mboreplay {__version__}"
    made_with = software(REPORT_PACKAGES)
    options = _options(opts, params_name)
    log_rows = [[a.name, a.log.meta.format, a.log.meta.profile, round(a.log.duration_s, 3),
                 a.log.meta.content_hash, _written_by(a), a.walking,
                 None if a.walking else "not a walking log (no leg has both planned stance "
                 "and swing): listed here only"] for a in analyses]
    log_rows += [[e["log"], None, None, None, None, None, None, f"error: {e['error']}"]
                 for e in errors]
    config_text = json.dumps(_config(opts.config), indent=2, sort_keys=True)
    sec, data["logs"] = provenance_section(tool, describe(made_with), log_rows, options,
                                           config_text)
    sections.append(sec)
    tables["logs"] = data["logs"].records()

    if errors:
        err = Section("errors", "Logs that could not be used")
        err.parts.append(bullets([f"{e['log']}: {e['error']}" for e in errors], "error"))
        sections.insert(0, err)
    for name, table in data.items():
        (tmp / "data" / f"{name}.csv").write_text(csv_text(table), encoding="utf-8")
    subtitle = (f"{len(analyses)} logs ({len(walking)} walking)"
                + (f", {len(errors)} unusable" if errors else "")
                + f"; τ̂ replayed with the {options['preset']} preset, policies "
                f"{', '.join(POLICIES)}; threshold {thr:g} Nm; {tool}.")
    html = render(opts.title, subtitle, sections, intro=_INTRO)
    (tmp / "index.html").write_text(html, encoding="utf-8")
    files = sorted([*(p.relative_to(tmp).as_posix() for p in tmp.rglob("*") if p.is_file()),
                    "report.json"])
    record = {"generator": GENERATOR, "tool": tool, "software": made_with,
              "title": opts.title, "files": files,
              "logs": [_log_record(a) for a in analyses], "errors": errors,
              "options": options, "configuration": _config(opts.config),
              "tables": tables, "figures": figures}
    # plain Python values only (the library's records are): a numpy value here is a bug
    (tmp / "report.json").write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return record


_INTRO = para(
    "Figures and tables in the style of Yim et al., \"Proprioception and reaction for walking "
    "among entanglements\", computed from the logs listed under Provenance. Every figure and "
    "table links the CSV behind it; report.json holds every value and file.")


def _options(opts: BuildOptions, params_name: str | None) -> dict[str, Any]:
    replay = opts.replay
    return {"preset": replay.get("preset", "exact"), "policies": list(POLICIES),
            "params": params_name or "the model's own",
            "model": str(replay.get("model") or "detected from the log"),
            "threshold_nm": opts.threshold_nm, "truth_nm": opts.truth_nm,
            "formats": list(opts.formats),
            "report": opts.report.to_dict(),
            "reaction": opts.reaction.to_dict() if opts.reaction is not None else None}


def _config(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The configuration without machine-specific paths (files are named, not located).

    The configuration file, and the files flags name (a parameter YAML, a profile TOML, a
    URDF, message directories), by their file names, as the provenance names the parameters.
    """
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in cfg.items()
           if k != "source"}
    source = cfg.get("source")
    out["source"] = None if source is None else Path(str(source)).name
    for section, key in (("replay", "params"), ("ingest", "profile"), ("model", "name")):
        value = out.get(section, {}).get(key)
        if isinstance(value, (str, Path)) and ("/" in str(value) or "\\" in str(value)):
            out[section][key] = Path(str(value)).name
    if "msg_dirs" in out.get("ingest", {}):
        out["ingest"]["msg_dirs"] = [Path(str(d)).name for d in out["ingest"]["msg_dirs"]]
    return out


def _written_by(a: LogAnalysis) -> str | None:
    """The software a bench log records as having written it (None: not recorded)."""
    made = a.log.meta.written_by
    return None if made is None else describe(made)


def _log_record(a: LogAnalysis) -> dict[str, Any]:
    truth = a.truth
    return {"name": a.name, "format": a.log.meta.format, "profile": a.log.meta.profile,
            "duration_s": round(a.log.duration_s, 3), "content_hash": a.log.meta.content_hash,
            "written_by": _written_by(a),
            "walking": a.walking, "scenario": None if truth is None else truth["scenario"],
            "controller": None if truth is None else truth.get("controller")}


def _events(walking: Sequence[LogAnalysis]) -> tuple[list[list[Any]], DataTable]:
    from dataclasses import fields

    from mboreplay.events import Event

    columns = ["class" if f.name == "cls" else f.name for f in fields(Event)]
    rows: list[list[Any]] = []
    every = DataTable(["log", "policy", *columns])
    for a in sorted(walking, key=lambda a: a.name):
        for pol, ev in a.events.items():
            rec = ev.to_dict()
            tr = rec.get("truth")
            rows.append([a.name, pol, rec["swings"], rec["obstructed"],
                         rec["classes"]["rigid"], rec["classes"]["rope"], rec["classes"]["soft"],
                         rec["classes"]["unclassified"],
                         tr and tr["entanglements"], tr and tr["detected"], tr and tr["missed"],
                         tr and tr["false_triggers"], tr and tr["contact_free_swings"],
                         tr and tr["weak_contacts"], tr and tr["latency_s"]["median"]])
            every.rows += [[a.name, pol, *(e[k] for k in columns)] for e in rec["events"]]
    return rows, every


def _checks(walking: Sequence[LogAnalysis]) -> list[list[Any]]:
    rows: list[list[Any]] = []
    for a in sorted(walking, key=lambda a: a.name):
        c = a.check
        if c is None:
            rows.append([a.name, None, None, None, None, None, None, None, None, None, None,
                         a.check_note])
            continue
        ex = c["explained"]
        controller = (a.truth or {}).get("controller")
        note = (None if controller in (None, REACTION_CONTROLLER) else
                f"the {controller} controller does not run the reaction: differences are "
                "expected")
        rows.append([a.name, c["estimates"], c["swings"], c["agree"], c["agreement"],
                     c["offline_only"], c["logged_only"], c["entry_dt_ms"]["median"],
                     c["exit_dt_ms"]["median"], ex and ex["explained"], ex and ex["unexplained"],
                     note])
    return rows


def _identification(params: Any, walking: Sequence[LogAnalysis]) -> tuple[list[list[Any]],
                                                                           list[list[Any]]]:
    """Per joint: friction, armature and the mean free-swing residual over the logs."""
    import numpy as np

    fits = [a.fit for a in walking if a.fit is not None]
    rows = []
    for joint, jp in params.joints.items():
        mine = [f["params"].get(joint) for f in fits if f["params"].get(joint) is not None]
        theirs = [f["model"].get(joint) for f in fits if f["model"].get(joint) is not None]
        rows.append([_joint_label(joint, walking), jp.c, jp.d, jp.armature,
                     round(float(np.mean(mine)), 6) if mine else None,
                     round(float(np.mean(theirs)), 6) if theirs else None])
    bodies = [[b, params.links.get(b, ""), round(float(phi[0]), 6)]
              for b, phi in params.bodies.items()]
    return rows, bodies


def _joint_label(joint: str, walking: Sequence[LogAnalysis]) -> str:
    from mboreplay.quadsdk import JOINT_KINDS

    for a in walking:
        if a.prepared is None:
            continue
        for leg, joints in a.prepared.legs.items():
            if joint in joints and len(joints) == len(JOINT_KINDS):
                return f"{leg} {JOINT_KINDS[joints.index(joint)]} ({joint})"
    return joint
