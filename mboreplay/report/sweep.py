"""The threshold sweep as an ROC per reset rule, the table behind it and what it says.

`mboreplay.events.sweep` over the walking logs with truth: at each threshold and for each rule
(none, swing, match), the entanglements detected (the truth is fixed: swings whose raw hip or
knee obstacle torque exceeds `[events] truth_nm`, the same for every rule and threshold), the
false triggers per 100 contact-free swings, early triggers, precision, recall and latency. The
caption and the paragraph are generated from these rows (`claims`, `rules_paragraph`), so they
state only what the table on the page shows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from mboreplay.report.files import DataTable
from mboreplay.report.page import para, table
from mboreplay.report.style import POLICY_COLORS, Drawn, new_figure, style

if TYPE_CHECKING:
    from collections.abc import Sequence

    from mboreplay.report.analysis import LogAnalysis

COLUMNS = ["threshold_nm", "policy", "truth_nm", "entanglements", "detected", "missed",
           "early_triggers", "contact_free_swings", "false_triggers", "false_per_100",
           "precision", "recall", "latency_median_s", "latency_p95_s", "weak_contacts",
           "weak_triggers", "retracting_start_swings", "retracting_start_false",
           "retracting_start_entanglements", "retracting_start_detected",
           "retracting_start_early", "normal_start_swings", "normal_start_false",
           "normal_start_entanglements", "normal_start_detected", "normal_start_early"]
RULES = ("none", "swing", "match")
#: What each rule does at lift-off (DOMAIN §3, mboreplay/observer/resets.py).
RULE_TEXT = {"none": "no reset", "swing": "the robot's rule: p̂ = r = 0 for the 30 ms window "
             "after lift-off, then a restart from p̂ = 0", "match": "p̂ = p at lift-off"}
#: The thresholds the page's table shows (where the sweep has them), besides the reaction's.
TABLE_NM = (1.0, 2.0, 3.0)


def sweep_rows(analyses: Sequence[LogAnalysis], thresholds: Sequence[float]) -> list[dict[str,
                                                                                          Any]]:
    """The sweep's rows over the walking logs with truth (events.sweep)."""
    from mboreplay.events import sweep

    prepared = [a.prepared for a in sorted(analyses, key=lambda a: a.name)
                if a.walking and a.prepared is not None
                and a.log.stream("truth_contact") is not None]
    return sweep([p for p in prepared if p is not None], thresholds) if prepared else []


def _record(r: dict[str, Any]) -> list[Any]:
    split = r.get("by_start") or {}
    ret, nor = split.get("retracting", {}), split.get("normal", {})
    return [r["threshold_nm"], r["policy"], r["truth_nm"], r["entanglements"], r["detected"],
            r["missed"], r["early_triggers"], r["contact_free_swings"], r["false_triggers"],
            r["false_per_100"], r["precision"], r["recall"], r["latency_s"]["median"],
            r["latency_s"]["p95"], r["weak_contacts"], r["weak_triggers"],
            *(part.get(k) for part in (ret, nor)
              for k in ("swings", "false_triggers", "entanglements", "detected",
                        "early_triggers"))]


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100.0 * x:.0f} %"


def _per100(x: float | None) -> str:
    return "—" if x is None else f"{x:.1f}"


def _ms(x: float | None) -> str:
    return "—" if x is None else f"{1000.0 * x:.0f} ms"


def at(rows: Sequence[dict[str, Any]], threshold: float) -> dict[str, dict[str, Any]]:
    """The rows at one threshold, by rule."""
    return {r["policy"]: r for r in rows if abs(r["threshold_nm"] - threshold) < 1e-9}


def claims(rows: Sequence[dict[str, Any]], threshold: float) -> list[dict[str, Any]]:
    """What the caption states, per rule at the reaction's threshold: the rows' own numbers."""
    mine = at(rows, threshold)
    return [{"policy": pol, "threshold_nm": threshold, "detected": mine[pol]["detected"],
             "entanglements": mine[pol]["entanglements"],
             "false_per_100": mine[pol]["false_per_100"],
             "early_triggers": mine[pol]["early_triggers"]} for pol in RULES if pol in mine]


def caption(rows: Sequence[dict[str, Any]], threshold: float) -> str:
    """The ROC's caption: what is drawn, and the rules at the reaction's threshold."""
    base = ("Over the walking logs with truth, one curve per reset rule: recall (the share of "
            "the entanglements detected) against false triggers per 100 contact-free swings "
            "(log scale above 1), one point per threshold, labelled in Nm; the ringed point "
            "is the reaction's threshold. The entanglements are fixed by the truth alone "
            "(raw hip or knee obstacle torque above truth_nm), the same for every rule and "
            "threshold.")
    parts = [f"{c['policy']} {c['detected']}/{c['entanglements']} with "
             f"{_per100(c['false_per_100'])} false per 100 and {c['early_triggers']} early"
             for c in claims(rows, threshold)]
    if not parts:
        return base
    return f"{base} At {threshold:g} Nm: " + "; ".join(parts) + "."


def rules_paragraph(rows: Sequence[dict[str, Any]], threshold: float) -> str | None:
    """What each reset rule does on these logs, from the sweep's numbers (None without them)."""
    mine = at(rows, threshold)
    if not all(p in mine for p in RULES):
        return None
    n, free = mine["none"]["entanglements"], mine["none"]["contact_free_swings"]
    truth_nm = mine["none"]["truth_nm"]
    text = [f"What the three reset rules do on these logs, at the reaction's threshold of "
            f"{threshold:g} Nm, against {n} entanglements (swings whose raw hip or knee "
            f"obstacle torque exceeds {truth_nm:g} Nm) and {free} contact-free swings."]
    for pol in RULES:
        r = mine[pol]
        text.append(
            f"{pol} ({RULE_TEXT[pol]}) detects {r['detected']} of {r['entanglements']} "
            f"(recall {_pct(r['recall'])}, latency median {_ms(r['latency_s']['median'])}, "
            f"p95 {_ms(r['latency_s']['p95'])}), with {r['false_triggers']} false triggers "
            f"({_per100(r['false_per_100'])} per 100 contact-free swings), "
            f"{r['early_triggers']} early trigger{'' if r['early_triggers'] == 1 else 's'} "
            f"and a precision of "
            f"{_pct(r['precision'])}.")
    split = {pol: mine[pol].get("by_start") for pol in RULES}
    if all(split.values()):
        ret = {pol: split[pol]["retracting"] for pol in RULES}  # type: ignore[index]
        nor = {pol: split[pol]["normal"] for pol in RULES}  # type: ignore[index]
        text.append(
            f"Where swing's false triggers come from, by how the swing starts: "
            f"{ret['swing']['false_triggers']} in the {ret['swing']['swings']} contact-free "
            "swings that start in a carry-over retraction (the leg commanded to retract in "
            f"the reset window after a stuck touchdown), {nor['swing']['false_triggers']} in "
            f"the {nor['swing']['swings']} that start normally (match: "
            f"{ret['match']['false_triggers']} and {nor['match']['false_triggers']}; none: "
            f"{ret['none']['false_triggers']} and {nor['none']['false_triggers']}). A leg that "
            "starts its swing retracting is fast when the window ends, and swing restarts "
            "there from p̂ = 0, so its output starts at K_O·p (DOMAIN §3); match starts from "
            "p̂ = p at lift-off instead.")
        unknown = split["swing"].get("unknown")  # type: ignore[union-attr]
        if unknown:
            text.append(f"({unknown['swings']} contact-free swings and "
                        f"{unknown['entanglements']} entanglements are of logs without logged "
                        "commands, in neither group.)")
        text.append(
            f"The same split for the entanglements: of the {ret['swing']['entanglements']} "
            f"that start retracting, swing detects {ret['swing']['detected']} (with "
            f"{ret['swing']['early_triggers']} early triggers), match "
            f"{ret['match']['detected']} and none {ret['none']['detected']}; of the "
            f"{nor['swing']['entanglements']} that start normally, swing detects "
            f"{nor['swing']['detected']}, match {nor['match']['detected']} and none "
            f"{nor['none']['detected']}.")
    text.append("These are offline numbers: every rule is replayed on the same recorded "
                "motion, which the robot's own controller produced. What a rule would do to "
                "the robot, once the reaction acts on its triggers, is a closed-loop "
                "question, answered by running the bench with that estimator variant, not "
                "by this page; the page "
                "recommends no rule.")
    return " ".join(text)


def draw_sweep(rows: Sequence[dict[str, Any]], threshold: float, logs: Sequence[str]) -> Drawn:
    """The ROC per reset rule, with its table and the rules' paragraph."""
    drawn = Drawn("sweep", "Threshold sweep — ROC per reset rule", caption(rows, threshold))
    data = DataTable(COLUMNS, [_record(r) for r in rows])
    drawn.data = {"sweep": data}
    drawn.info = {"logs": list(logs), "claims": claims(rows, threshold)}
    if not rows:
        drawn.missing = "no walking log with truth (the sweep counts against the truth)"
        return drawn
    shown = [r for r in rows if any(abs(r["threshold_nm"] - x) < 1e-9
                                    for x in (*TABLE_NM, threshold))]
    drawn.parts.append(table(
        ["threshold (Nm)", "rule", "detected", "missed", "false per 100", "early",
         "precision", "recall", "latency median", "latency p95"],
        [[f"{r['threshold_nm']:g}", r["policy"], f"{r['detected']}/{r['entanglements']}",
          r["missed"], _per100(r["false_per_100"]), r["early_triggers"],
          _pct(r["precision"]), _pct(r["recall"]), _ms(r["latency_s"]["median"]),
          _ms(r["latency_s"]["p95"])] for r in shown], numeric=tuple(range(2, 10))))
    paragraph = rules_paragraph(rows, threshold)
    if paragraph:
        drawn.parts.append(para(paragraph))
    with style():
        fig = new_figure(7.5, 4.6)
        ax = fig.subplots(1, 1)
        for policy in [p for p in RULES if any(r["policy"] == p for r in rows)]:
            mine = [r for r in rows if r["policy"] == policy and r["recall"] is not None
                    and r["false_per_100"] is not None]
            x = [r["false_per_100"] for r in mine]
            y = [100.0 * r["recall"] for r in mine]
            color = POLICY_COLORS.get(policy)
            ax.plot(x, y, marker="o", markersize=3.5, color=color, label=f"reset {policy}")
            for r, xi, yi in zip(mine, x, y, strict=True):
                if abs(r["threshold_nm"] - threshold) < 1e-9:
                    ax.plot(xi, yi, marker="o", markersize=10, markerfacecolor="none",
                            color=color, linestyle="none")
                if abs(r["threshold_nm"] * 2 - round(r["threshold_nm"] * 2)) < 1e-9:
                    ax.annotate(f"{r['threshold_nm']:g}", (xi, yi), textcoords="offset points",
                                xytext=(4, -9), fontsize=7.5, color=color)
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlim(-0.2, 150.0)
        ax.set_ylim(-3, 103)
        ax.set_xlabel("false triggers per 100 contact-free swings")
        ax.set_ylabel("recall: entanglements detected (%)")
        ax.legend(loc="lower right")
    drawn.figure = fig
    return drawn
