"""The page's sections, from the report's tables and figures (the words around the numbers).

Each function returns the section and the data tables it shows, so that the page, the CSV
files and report.json hold the same values.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from mboreplay import outcome
from mboreplay.numbers import cell
from mboreplay.report.files import DataTable
from mboreplay.report.page import (
    Section,
    bullets,
    definitions,
    figure,
    files_line,
    para,
    preformatted,
    table,
)

if TYPE_CHECKING:
    from collections.abc import Sequence

    from mboreplay.performance import Margins
    from mboreplay.report.style import Drawn


def _w(x: float | None) -> str:
    return cell(x, "w")


def _mps(x: float | None) -> str:
    return cell(x, "mps")


def _success_cell(row: dict[str, Any]) -> str:
    """"k/n" of the judged logs, with how many were not judged (or had no truth)."""
    if row["success"]:
        return row["success"] + (f" (+{row['not_judged']} not judged)" if row["not_judged"]
                                 else "")
    if row["not_judged"] and row["cleared"] is None:
        return "— (no truth)"
    return "— (not judged)" if row["not_judged"] else "—"


def _csv_link(name: str) -> tuple[str, str]:
    return (f"data/{name}.csv", f"{name}.csv")


TABLE_I_COLUMNS = ["variant", "strategy", "logs", "success", "judged", "not_judged", "cleared",
                   "not_reached", "power_free_w", "power_obstacles_w", "speed_free_mps",
                   "speed_obstacles_mps", "split", "paper_success", "paper_cleared",
                   "paper_power_free_w", "paper_power_obstacles_w", "paper_speed_free_mps",
                   "paper_speed_obstacles_mps", "power_free_w_sd", "power_obstacles_w_sd",
                   "speed_free_mps_sd", "speed_obstacles_mps_sd"]
_SPREAD = ("power_free_w", "power_obstacles_w", "speed_free_mps", "speed_obstacles_mps")


def _with_sd(x: float | None, sd: float | None, fmt: Any) -> str | None:
    """The mean, and ± the spread over the logs where there are several."""
    shown = fmt(x)
    return shown if shown is None or sd is None else f"{shown} ± {fmt(sd)}"


def table_i_section(rows: Sequence[dict[str, Any]], margins: Margins) -> tuple[Section,
                                                                                DataTable]:
    """Table I, each strategy's row with the paper's under it; one block per estimator variant."""
    data = DataTable(TABLE_I_COLUMNS)
    blocks: dict[str | None, tuple[list[list[Any]], list[str | None]]] = {}
    notes: list[str] = []
    for r in rows:
        p = r["paper"] or {}
        sd = r.get("spread") or {}
        data.rows.append([r.get("variant"), r["strategy"], r["logs"], r["success"], r["judged"],
                          r["not_judged"],
                          r["cleared"], r["not_reached"], r["power_free_w"],
                          r["power_obstacles_w"], r["speed_free_mps"], r["speed_obstacles_mps"],
                          r["split"], p.get("success"), p.get("cleared"), p.get("power_free_w"),
                          p.get("power_obstacles_w"), p.get("speed_free_mps"),
                          p.get("speed_obstacles_mps"), *(sd.get(k) for k in _SPREAD)])
        shown, classes = blocks.setdefault(r.get("variant"), ([], []))
        cleared = r["cleared"]
        if cleared and r["not_reached"]:
            cleared += f" ({r['not_reached']} not reached)"
        success = _success_cell(r)
        shown.append([f"{r['label']} ({r['strategy']})" if r["paper"] else r["label"],
                      ", ".join(r["logs"]), success, cleared or "—",
                      _with_sd(r["power_free_w"], sd.get("power_free_w"), _w),
                      _with_sd(r["power_obstacles_w"], sd.get("power_obstacles_w"), _w),
                      _with_sd(r["speed_free_mps"], sd.get("speed_free_mps"), _mps),
                      _with_sd(r["speed_obstacles_mps"], sd.get("speed_obstacles_mps"), _mps)])
        classes.append(None)
        if r["paper"]:
            shown.append(["paper: " + r["label"], "Yim et al., Table I (3 trials)",
                          p["success"], p["cleared"], _w(p["power_free_w"]),
                          _w(p["power_obstacles_w"]), _mps(p["speed_free_mps"]),
                          _mps(p["speed_obstacles_mps"])])
            classes.append("paper")
        notes += r["notes"]
    sec = Section("table1", "Table I — strategies on the bungee cords")
    sec.parts.append(para(
        "One row per controller over the logs of the bench's bungee-cord scenario (four cords "
        "at anchors A–D, Table I's setting), and one per walking log without truth (a robot's "
        "own log, named by its file). Each log is one trial; P and v are the mean of its "
        "logs' values. The paper's row (italic) is under each of the bench's."))
    if len([v for v in blocks if v is not None]) > 1:
        sec.parts.append(para(
            "One block per variant of the robot's estimator that the bench logs record (its "
            "reset rule, friction compensation, gain or window: simulate --estimator-…); "
            "where a row has several logs (seeds), P and v are their mean ± their standard "
            "deviation (ddof 1)."))
    for variant, (shown, classes) in blocks.items():
        caption = (None if len(blocks) == 1 and variant in (None, "as-coded") else
                   f"robot estimator: {variant}" if variant else "robots' own logs")
        sec.parts.append(table(
            ["strategy", "logs", "success", "obstacles cleared", "P_f (W)", "P_o (W)",
             "v_f (m/s)", "v_o (m/s)"], shown, caption=caption, numeric=(4, 5, 6, 7),
            row_classes=classes))
    if not rows:
        sec.parts.append(para("No bungee-scenario log and no walking log without truth.",
                              "note"))
    sec.parts.append(para(
        f"P: electrical power Σ τ·q̇ + (τ/k_t)²·R over the joints (DOMAIN §1: R = 0.174 Ω, "
        "k_t = 0.546, 0.546, 1.092 Nm/A for abad, hip, knee) from the logged effort and "
        "velocity; v: the body's speed along its direction of travel. f: walking free; o: "
        f"among obstacles, within {margins.obstacle_s:g} s of any leg's obstacle contact (the "
        "truth where the log has it, else the detected events' onset to touchdown); both "
        f"from {margins.ramp_s:g} s after the first planned lift-off on.", "note"))
    if notes:
        sec.parts.append(bullets(notes, "note"))
    sec.parts.append(files_line([_csv_link("table1")]))
    return sec, data


TABLE_II_COLUMNS = ["obstacle", "in_paper", "total", "logs", "success", "judged", "not_judged",
                    "cleared", "not_reached", "paper_success"]


def table_ii_section(rows: Sequence[dict[str, Any]]) -> tuple[Section, DataTable]:
    """Table II: the reaction's success per obstacle type, the paper's beside it."""
    data = DataTable(TABLE_II_COLUMNS)
    shown: list[list[Any]] = []
    classes: list[str | None] = []
    notes: list[str] = []
    for r in rows:
        data.rows.append([r["obstacle"], r["in_paper"], r["total"], r["logs"], r["success"],
                          r["judged"], r["not_judged"], r["cleared"], r["not_reached"],
                          r["paper"]])
        success = _success_cell(r)
        label = (r["obstacle"] if r["in_paper"] or r["total"]
                 else f"{r['obstacle']} (not in the paper's table)")
        logs = (f"{len(r['logs'])} log{'s' if len(r['logs']) != 1 else ''}" if r["total"]
                else ", ".join(r["logs"]) or "no log")
        cleared = r["cleared"]
        if cleared and r["not_reached"]:
            cleared += f" ({r['not_reached']} not reached)"
        shown.append([label, logs, success, cleared, r["paper"] or "—"])
        classes.append("total" if r["total"] else None)
        notes += r["notes"] if r["obstacle"] != "net" else []
    sec = Section("table2", "Table II — the reaction by obstacle type")
    sec.parts.append(para(
        "The underbrush reaction's runs (and walking logs without truth) by obstacle type: "
        "the bench's scenario, or, without truth, the class of the detected events (one "
        "class, or mixed). Each total is the sum of the rows it covers: \"total\" the paper's "
        "five types (the paper's 14/16 beside it), \"total, every type\" every row. The bench "
        "has no net."))
    sec.parts.append(table(["obstacle", "logs", "success", "obstacles cleared",
                            "paper (Yim et al., Table II)"], shown, row_classes=classes))
    if notes:
        sec.parts.append(bullets(notes, "note"))
    sec.parts.append(files_line([_csv_link("table2")]))
    return sec, data


RUN_COLUMNS = ["log", "scenario", "controller", "success", "why", "cleared", "obstacles",
               "distance_m", "stopped", "split", "walking_from_s", "free_s", "obstacles_s",
               "power_note", "power_free_w", "power_obstacles_w", "speed_free_mps",
               "speed_obstacles_mps"]


def runs_section(rows: Sequence[dict[str, Any]], margins: Margins) -> tuple[Section,
                                                                            DataTable]:
    """Every walking log: its judgement and measures."""
    data = DataTable(RUN_COLUMNS, [[r[c] for c in RUN_COLUMNS] for r in rows])
    shown = [[r["log"], r["scenario"], r["controller"], r["success"], r["why"], r["cleared"],
              r["distance_m"], _w(r["power_free_w"]),
              _w(r["power_obstacles_w"]), _mps(r["speed_free_mps"]),
              _mps(r["speed_obstacles_mps"])] for r in rows]
    sec = Section("runs", "Runs — success and obstacles cleared, per log")
    sec.parts.append(para(
        "From the truth a bench log records (its obstacles' positions and the legs' obstacle "
        "contact) and the body's travel. Rules, with the margins of this report "
        f"(reach ±{margins.reach_m:g} m, passed {margins.pass_m:g} m beyond, stopped below "
        f"{margins.stall_mps:g} m/s over the last {margins.stall_window_s:g} s, the log's end "
        f"= its last {margins.end_window_s:g} s):"))
    sec.parts.append(preformatted(_rules()))
    sec.parts.append(table(["log", "scenario", "controller", "success", "why", "cleared",
                            "distance (m)", "P_f (W)", "P_o (W)", "v_f (m/s)", "v_o (m/s)"],
                           shown, numeric=(6, 7, 8, 9, 10),
                           units=(*["text"] * 6, "m", "w", "w", "mps", "mps")))
    sec.parts.append(para("Each obstacle's status is in runs.csv (column obstacles).", "note"))
    sec.parts.append(files_line([_csv_link("runs")]))
    return sec, data


def _rules() -> str:
    """The outcome rules, from mboreplay.outcome's docstring (one source of truth)."""
    doc = outcome.__doc__ or ""
    start = doc.find("each obstacle at x is:")
    end = doc.find("The bench's own summary")
    body = doc[start:end] if start >= 0 and end > start else doc
    return "\n".join(line.rstrip() for line in body.strip().splitlines())


def figure_section(drawn: Drawn, anchor: str, files: Sequence[str]) -> Section:
    """A figure, its caption and the links to its files and data."""
    sec = Section(anchor, drawn.title)
    if drawn.figure is None:
        sec.parts.append(para(f"Not drawn: {drawn.missing}.", "note"))
    else:
        sec.parts.append(figure(f"figures/{drawn.name}.png", drawn.title, drawn.caption,
                                drawn.panels))
        sec.parts += drawn.parts
    links = [(f"figures/{f}", f) for f in files] + [_csv_link(n) for n in drawn.data]
    if links:
        sec.parts.append(files_line(links))
    return sec


EVENT_SUMMARY_COLUMNS = ["log", "policy", "swings", "obstructed", "rigid", "rope", "soft",
                         "unclassified", "entanglements", "detected", "missed", "false_triggers",
                         "contact_free_swings", "weak_contacts", "latency_median_s"]


def events_section(rows: Sequence[Sequence[Any]], threshold: float, policy: str) -> tuple[
        Section, DataTable]:
    """The events per log: obstructed swings and their classes, detection against truth."""
    data = DataTable(EVENT_SUMMARY_COLUMNS, [list(r) for r in rows])
    sec = Section("events", "Events — obstructed swings per log")
    sec.parts.append(para(
        f"Every planned swing of every leg, after the 30 ms reset window: obstructed when the "
        f"hip or knee τ̂ crosses {threshold:g} Nm upwards (the reaction's tau_contact_start), "
        "with a class (rigid, rope, soft, or unclassified; see Event classes). With truth: "
        "entanglements (swings whose raw hip or knee obstacle torque exceeds [events] "
        "truth_nm, the same for every policy) detected and missed, and false triggers in "
        "contact-free swings. The table shows the "
        f"{policy} policy; events.csv has every swing of every policy."))
    shown = [r for r in data.rows if r[1] == policy]
    sec.parts.append(table(["log", "policy", "swings", "obstructed", "rigid", "rope", "soft",
                            "unclassified", "entanglements", "detected", "missed",
                            "false triggers", "contact-free swings", "weak contacts",
                            "latency median (s)"],
                           shown, numeric=tuple(range(2, 15)),
                           units=(*["text"] * 2, *["count"] * 12, "s")))
    sec.parts.append(files_line([_csv_link("events_summary"), _csv_link("events")]))
    return sec, data


CHECK_COLUMNS = ["log", "estimates", "swings", "agree", "agreement", "offline_only",
                 "logged_only", "entry_dt_median_ms", "exit_dt_median_ms", "explained",
                 "unexplained", "note"]


def check_section(rows: Sequence[Sequence[Any]]) -> tuple[Section, DataTable]:
    """The reaction run offline against the controller's logged decisions."""
    data = DataTable(CHECK_COLUMNS, [list(r) for r in rows])
    sec = Section("check", "Check — the reaction offline against the logged decisions")
    sec.parts.append(para(
        "The underbrush state machine (DOMAIN §4) run offline on the robot's logged estimates, "
        "compared per swing with the retractions read back from control/joint_command. "
        "Explained: a logged retraction with a truth obstacle contact in its swing (or the "
        "carry-over of one)."))
    sec.parts.append(table(["log", "estimates", "swings", "agree", "agreement",
                            "offline only", "logged only", "entry Δ median (ms)",
                            "exit Δ median (ms)", "explained", "unexplained"],
                           [r[:-1] for r in data.rows], numeric=tuple(range(2, 11)),
                           units=("text", "text", "count", "count", "ratio", "count", "count",
                                  "ms", "ms", "count", "count")))
    notes = [f"{r[0]}: {r[-1]}" for r in data.rows if r[-1]]
    if notes:
        sec.parts.append(bullets(notes, "note"))
    sec.parts.append(files_line([_csv_link("check")]))
    return sec, data


IDENT_COLUMNS = ["joint", "c_nm", "d_nms_per_rad", "armature_kgm2", "free_swing_rms_params_nm",
                 "free_swing_rms_model_nm"]


def identification_section(provenance: dict[str, Any], rows: Sequence[Sequence[Any]],
                           bodies: Sequence[Sequence[Any]], source: str) -> tuple[Section,
                                                                                  DataTable]:
    """The parameters given with --params: friction, armature, fit and consistency."""
    data = DataTable(IDENT_COLUMNS, [list(r) for r in rows])
    sec = Section("identification", "Identification — the parameters given")
    consistent = provenance.get("consistent")
    facts = [("file", source),
             ("method", str(provenance.get("method", "—"))),
             ("physically consistent", {True: "yes (every body's pseudo-inertia ⪰ 0, as "
                                        "identified)", False: "no (as identified)",
                                        None: "not recorded"}[consistent]),
             ("rank / parameters", f"{provenance.get('rank', '—')} / "
                                   f"{provenance.get('parameters', '—')}"),
             ("identified from", ", ".join(str(p).replace("\\", "/").rsplit("/", 1)[-1]
                                           for p in provenance.get("logs", [])) or "—")]
    sec.parts.append(definitions(facts))
    sec.parts.append(para(
        "Per joint: the identified Coulomb c and viscous d friction (τ_f = −c·sign(q̇) − d·q̇) "
        "and armature; and the fit, as the observer sees it: the RMS of τ̂ (reset swing) on the "
        "contact-free swings of the walking logs, where it is the model's torque error plus "
        "noise, with these parameters and with the model's own.", "note"))
    sec.parts.append(table(["joint", "c (Nm)", "d (Nm·s/rad)", "armature (kg·m²)",
                            "free-swing τ̂ RMS, these (Nm)", "free-swing τ̂ RMS, model (Nm)"],
                           rows, numeric=(1, 2, 3, 4, 5),
                           units=("text", "nm", "nms_rad", "kgm2", "nm", "nm")))
    if bodies:
        sec.parts.append(table(["body (joint)", "link", "mass (kg)"], bodies, numeric=(2,),
                                units=("text", "text", "kg")))
    sec.parts.append(files_line([_csv_link("identification")]))
    return sec, data


def provenance_section(tool: str, made_with: str, logs: Sequence[Sequence[Any]],
                       options: dict[str, Any], config_text: str) -> tuple[Section, DataTable]:
    """Tool and software, configuration, and every log's identity and maker."""
    data = DataTable(["log", "format", "profile", "duration_s", "content_hash", "written_by",
                      "walking", "note"], [list(r) for r in logs])
    sec = Section("provenance", "Provenance")
    sec.parts.append(definitions([("tool", tool), ("computed and drawn with", made_with)]
                                 + [(k, _flat(v)) for k, v in options.items()]))
    sec.parts.append(table(["log", "format", "profile", "duration (s)", "content hash",
                            "written by", "walking"], [[*r[:5], r[5] or "not recorded", r[6]]
                                         for r in data.rows], numeric=(3,), mono=(4,),
                           units=("text", "text", "text", "s", "text", "text", "text")))
    notes = [f"{r[0]}: {r[7]}" for r in data.rows if r[7]]
    if notes:
        sec.parts.append(bullets(notes, "note"))
    sec.parts.append(para("The effective configuration (defaults, the configuration file, "
                          "the flags):", "note"))
    sec.parts.append(preformatted(config_text))
    sec.parts.append(files_line([_csv_link("logs"), ("report.json", "report.json")]))
    return sec, data


def _flat(value: Any) -> str:
    """A setting as one line: key = value pairs, or a comma-separated list."""
    if isinstance(value, dict):
        return ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                         for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return ", ".join(str(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)
