"""`mboreplay report logs/ --out DIR`: the committed example, the figures' content, the page.

The report of the shipped logs is made once per module (through the CLI, the README's main
command) and checked against reports/example/, for what its figures show, as HTML and in a
real browser.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mboreplay.versions import describe

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "reports" / "example"
THRESHOLD_NM = 2.0  # the reaction's tau_contact_start, the report's threshold
#: Written by the browser test into the generated report, never part of the report itself.
SCREENSHOT = "screenshot.png"


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The README's main job, run into a temporary directory (the test's ingest cache)."""
    base = tmp_path_factory.mktemp("example")
    env = dict(os.environ)
    out = base / "example"
    done = subprocess.run([sys.executable, "-m", "mboreplay", "report", "logs/", "--out",
                           str(out)], cwd=ROOT, capture_output=True, text=True, env=env,
                          check=False)
    assert done.returncode == 0, done.stderr
    return out


def _files(directory: Path) -> list[str]:
    return sorted(p.relative_to(directory).as_posix() for p in directory.rglob("*")
                  if p.is_file() and p.name != SCREENSHOT)


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


# Floats are written with 6 significant digits; a replay on another machine (another BLAS)
# may differ in the last bits, which can move a value across a rounding edge: one unit in the
# 6th digit, 1e-5 relative. Anything larger is a real change.
REL, ABS = 2e-5, 1e-9


def _same(a: Any, b: Any, where: str) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        assert list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, (int, float)) and isinstance(b, (int, float)), where
        assert a == pytest.approx(b, rel=REL, abs=ABS), where
    else:
        assert a == b, where


def _cells_same(a: str, b: str, where: str) -> None:
    x, y = _number(a), _number(b)
    if x is not None and y is not None and not (a.isdigit() and b.isdigit()):
        assert x == pytest.approx(y, rel=REL, abs=ABS), where
    else:
        assert a == b, where


def _page_text(html: str) -> list[str]:
    import html5lib

    doc = html5lib.parse(html, namespaceHTMLElements=False)
    body = doc.find("body")
    assert body is not None
    return " ".join(" ".join(body.itertext()).split()).split(" ")


def test_example_is_what_the_command_produces(generated: Path) -> None:
    """reports/example/ is exactly what `mboreplay report logs/ --out reports/example`
    writes: the same files, every table (CSV and report.json) and the page's text."""
    assert _files(generated) == _files(EXAMPLE)
    for name in _files(EXAMPLE):
        if name.endswith(".csv"):
            new = list(csv.reader((generated / name).open(encoding="utf-8")))
            old = list(csv.reader((EXAMPLE / name).open(encoding="utf-8")))
            assert len(new) == len(old) and new[0] == old[0], name
            for r, (row, ref) in enumerate(zip(new, old, strict=True)):
                assert len(row) == len(ref), (name, r)
                for c, (a, b) in enumerate(zip(row, ref, strict=True)):
                    _cells_same(a, b, f"{name} row {r} column {ref and old[0][c]}")
    new_record = json.loads((generated / "report.json").read_text(encoding="utf-8"))
    old_record = json.loads((EXAMPLE / "report.json").read_text(encoding="utf-8"))
    new_html = (generated / "index.html").read_text(encoding="utf-8")
    made_with, installed = old_record.pop("software"), new_record.pop("software")
    if made_with != installed:
        # another numpy, scipy, pinocchio or matplotlib than the example's: every table and
        # the text are still compared, within the tolerances above (REL covers the last-bit
        # differences another BLAS or release makes); only the software line differs
        warnings.warn(f"reports/example was made with {describe(made_with)}; this is "
                      f"{describe(installed)}: compared within REL = {REL:g}", stacklevel=1)
        new_html = new_html.replace(describe(installed), describe(made_with))
    _same(new_record, old_record, "report.json")
    new_text = _page_text(new_html)
    old_text = _page_text((EXAMPLE / "index.html").read_text(encoding="utf-8"))
    assert len(new_text) == len(old_text)
    for a, b in zip(new_text, old_text, strict=True):
        x, y = _number(a), _number(b)
        if x is not None and y is not None and a != b:
            # shown rounded (0 or 2 decimals): one unit in the last shown digit at most
            unit = 10.0 ** -(len(b.split(".")[1]) if "." in b else 0)
            assert abs(x - y) <= unit + 1e-12, (a, b)
        else:
            assert a == b


def _panel_swings(rows: list[dict[str, str]], panel: str) -> list[tuple[float, np.ndarray,
                                                                        np.ndarray]]:
    """(lift-off, t, max(|hip|, |knee|)) of each swing that starts inside the panel."""
    mine = [r for r in rows if r["panel"] == panel]
    t = np.array([float(r["t_s"]) for r in mine])
    stance = np.array([r["stance"] == "true" for r in mine])
    tau = np.array([[float(r["hip_nm"]), float(r["knee_nm"])] for r in mine])
    lifts = np.flatnonzero(stance[:-1] & ~stance[1:]) + 1
    return [(float(t[k]), t, np.max(np.abs(tau), axis=1)) for k in lifts]


def test_fig6_stance_torque_leaks_into_swing_only_without_reset(generated: Path) -> None:
    rows = list(csv.DictReader((generated / "data" / "fig6.csv").open(encoding="utf-8")))
    none, swing = _panel_swings(rows, "a"), _panel_swings(rows, "b")
    assert len(none) >= 2 and len(none) == len(swing)  # a few gait cycles, the same swings
    for lo, t, mag in none:
        early = mag[(t >= lo) & (t < lo + 0.030)]
        # without re-zeroing the first 30 ms of swing carry the stance torque (decaying with
        # 1/K_O = 40 ms from its value at lift-off): far above the threshold with nothing there
        assert np.median(early) > THRESHOLD_NM
        assert early[0] > 0.5 * mag[np.searchsorted(t, lo) - 1]  # continuous with stance
    for lo, t, mag in swing:
        early = mag[(t >= lo) & (t < lo + 0.060)]
        # re-zeroed: near zero over the window and after it, well under the threshold
        assert early.max() < 0.5 * THRESHOLD_NM
    record = json.loads((generated / "report.json").read_text(encoding="utf-8"))
    info = record["figures"]["fig6"]["info"]
    assert info["log"] == "logs/free.bag" and info["weak"]["log"] == "logs/wire.bag"
    match = _panel_swings(rows, "c")
    assert [lo for lo, _t, _m in match] == [lo for lo, _t, _m in swing]
    for lo, t, mag in match:
        # p̂ = p at lift-off: no stance torque carried in, no forced zero either
        assert mag[(t >= lo) & (t < lo + 0.060)].max() < 0.5 * THRESHOLD_NM
    weak = [r for r in rows if r["panel"] == "d"]
    truth = np.array([float(r["truth_hip_nm"]) for r in weak])
    # the weak obstacle registers as a small force: a truth bump well under the threshold
    assert 0.0 < truth.max() < 0.5 * THRESHOLD_NM


def _caption(generated: Path, name: str) -> str:
    import html5lib

    doc = html5lib.parse((generated / "index.html").read_text(encoding="utf-8"),
                         namespaceHTMLElements=False)
    for fig in doc.iter("figure"):
        img = fig.find("img")
        if img is not None and img.get("src") == f"figures/{name}.png":
            cap = fig.find("figcaption")
            assert cap is not None
            return " ".join(" ".join(cap.itertext()).split())
    raise AssertionError(f"no figure {name}")


def test_fig6_caption_states_what_its_samples_show(generated: Path) -> None:
    """Each number of Fig. 6's caption, recomputed here from data/fig6.csv."""
    rows = list(csv.DictReader((generated / "data" / "fig6.csv").open(encoding="utf-8")))
    text = _caption(generated, "fig6")
    names = {"a": "(a) none", "b": "(b) swing", "c": "(c) match"}
    for panel, name in names.items():
        swings = _panel_swings(rows, panel)
        mine = [r for r in rows if r["panel"] == panel]
        t = np.array([float(r["t_s"]) for r in mine])
        stance = np.array([r["stance"] == "true" for r in mine])
        tau = np.array([[float(r["hip_nm"]), float(r["knee_nm"])] for r in mine])
        early, late = [], []
        for lo, _t, mag in swings:
            k = int(np.searchsorted(t, lo))
            stop = k + int(np.argmax(stance[k:])) if stance[k:].any() else len(t)
            early.append(mag[(t >= lo) & (t < lo + 0.030)].max())
            late.append(tau[k:stop][t[k:stop] >= lo + 0.030].max())
        crossed = sum(v > THRESHOLD_NM for v in late)
        claim = (f"{name}: over its {len(swings)} swings, the largest |τ̂| in the first 30 ms "
                 f"has a median of {np.median(early):.2f} Nm; after them τ̂ rises to at most "
                 f"{max(late):.2f} Nm and crosses {THRESHOLD_NM:g} Nm in {crossed} of "
                 f"{len(swings)} swings")
        assert claim in text, (claim, text)
    weak = [r for r in rows if r["panel"] == "d"]
    peak = max(max(float(r["truth_hip_nm"]), float(r["truth_knee_nm"])) for r in weak)
    assert f"the filtered truth peaks at {peak:.2f} Nm" in text


def _sweep_csv(generated: Path) -> list[dict[str, str]]:
    return list(csv.DictReader((generated / "data" / "sweep.csv").open(encoding="utf-8")))


def test_roc_caption_and_paragraph_state_the_sweeps_numbers(generated: Path) -> None:
    """The ROC's caption and the rules' paragraph, number by number from data/sweep.csv."""
    rows = _sweep_csv(generated)
    assert {r["policy"] for r in rows} == {"none", "swing", "match"}
    # one truth: the same entanglements in every row
    assert len({r["entanglements"] for r in rows}) == 1 and int(rows[0]["entanglements"]) > 50
    at = {r["policy"]: r for r in rows if float(r["threshold_nm"]) == THRESHOLD_NM}
    text = _caption(generated, "sweep")
    for pol, r in at.items():
        f100 = float(r["false_per_100"])
        assert (f"{pol} {r['detected']}/{r['entanglements']} with {f100:.1f} false per 100 "
                f"and {r['early_triggers']} early") in text
    page = " ".join(_page_text((generated / "index.html").read_text(encoding="utf-8")))
    for pol, r in at.items():
        assert (f"{pol} (" in page and f"detects {r['detected']} of {r['entanglements']} "
                f"(recall {100 * float(r['recall']):.0f} %") in page, pol
        assert f"with {r['false_triggers']} false triggers" in page
    sw, ma, no = at["swing"], at["match"], at["none"]
    assert (f"{sw['retracting_start_false']} in the {sw['retracting_start_swings']} "
            "contact-free swings that start in a carry-over retraction") in page
    assert f"{sw['normal_start_false']} in the {sw['normal_start_swings']} that start" in page
    assert (f"(match: {ma['retracting_start_false']} and {ma['normal_start_false']}; none: "
            f"{no['retracting_start_false']} and {no['normal_start_false']})") in page
    assert (f"of the {sw['retracting_start_entanglements']} that start retracting, swing "
            f"detects {sw['retracting_start_detected']} (with {sw['retracting_start_early']} "
            f"early triggers), match {ma['retracting_start_detected']} and none "
            f"{no['retracting_start_detected']}; of the {sw['normal_start_entanglements']} "
            f"that start normally, swing detects {sw['normal_start_detected']}, match "
            f"{ma['normal_start_detected']} and none {no['normal_start_detected']}") in page
    # the split adds up to the whole
    for r in at.values():
        assert (int(r["retracting_start_false"]) + int(r["normal_start_false"])
                == int(r["false_triggers"]))
        assert (int(r["retracting_start_detected"]) + int(r["normal_start_detected"])
                == int(r["detected"]))
    assert "closed-loop question" in page and "recommends no rule" in page


def test_roc_recall_never_rises_with_the_threshold(generated: Path) -> None:
    rows = _sweep_csv(generated)
    for pol in ("none", "swing", "match"):
        mine = sorted((r for r in rows if r["policy"] == pol),
                      key=lambda r: float(r["threshold_nm"]))
        recall = [int(r["detected"]) for r in mine]
        assert recall == sorted(recall, reverse=True), (pol, recall)
        assert all(r["latency_median_s"] == "" or float(r["latency_median_s"]) >= 0
                   for r in mine)


def test_fig8_traces_start_at_contact_and_differ_by_obstacle(generated: Path) -> None:
    rows = list(csv.DictReader((generated / "data" / "fig8.csv").open(encoding="utf-8")))
    kinds = sorted({r["kind"] for r in rows})
    assert {"bungee", "rigid", "rope", "soft"} <= set(kinds)
    crossing, traces = {}, {}
    for kind in kinds:
        mine = [r for r in rows if r["kind"] == kind]
        t = np.array(sorted({float(r["t_rel_s"]) for r in mine}))
        both = np.full((len(t), 2), np.nan)
        for r in mine:
            both[np.searchsorted(t, float(r["t_rel_s"])), ("hip", "knee").index(r["joint"])] = (
                float(r["tau_nm"]))
        peak = np.nanmax(both, axis=1)
        # nothing before the contact: the trace rises from t = 0 on
        assert np.all(peak[t < 0] < THRESHOLD_NM), kind
        after = np.flatnonzero((t >= 0) & (peak > THRESHOLD_NM))
        assert len(after), kind
        crossing[kind] = float(t[after[0]])
        traces[kind] = (t, peak)
    # the caption states these crossings, to the ms
    text = _caption(generated, "fig8")
    for kind, t_s in crossing.items():
        assert f"{1000 * t_s:.0f} ms ({kind})" in text, (kind, text)
    # the paper's Fig. 8: the rigid beam crosses at once, the soft bungee late
    assert crossing["rigid"] < 0.02 < crossing["soft"]
    assert crossing["rigid"] < crossing["bungee"]
    for i, a in enumerate(kinds):  # and the traces differ by obstacle type
        for b in kinds[i + 1:]:
            common = np.intersect1d(np.round(traces[a][0], 6), np.round(traces[b][0], 6))
            pa = np.interp(common, traces[a][0], traces[a][1])
            pb = np.interp(common, traces[b][0], traces[b][1])
            assert np.sqrt(np.mean((pa - pb) ** 2)) > 0.3, (a, b)


def _local_links(html: str) -> tuple[list[str], list[str]]:
    import html5lib

    doc = html5lib.HTMLParser(strict=True, namespaceHTMLElements=False).parse(html)
    refs = [el.get(attr) for el in doc.iter() for attr in ("src", "href") if el.get(attr)]
    ids = [el.get("id") for el in doc.iter() if el.get("id")]
    return [r for r in refs if r is not None], [i for i in ids if i is not None]


def test_page_is_valid_html_with_local_links_only(generated: Path) -> None:
    html = (generated / "index.html").read_text(encoding="utf-8")
    refs, ids = _local_links(html)  # html5lib's strict parser raises on any parse error
    assert "://" not in html and "url(" not in html  # no external URL, no CSS fetch
    assert len(refs) > 20
    for ref in refs:
        if ref.startswith("#"):
            assert ref[1:] in ids, ref
            continue
        assert not re.match(r"^[a-z][a-z0-9+.-]*:|^/", ref), ref  # relative: no scheme, no /
        assert (generated / ref).is_file(), ref
    record = json.loads((generated / "report.json").read_text(encoding="utf-8"))
    for name in record["files"]:
        assert (generated / name).is_file(), name
    # every figure and table has its CSV behind it, linked from the page
    for name in ("table1", "table2", "runs", "fig6", "fig8", "sweep", "events", "check",
                 "logs"):
        assert f"data/{name}.csv" in refs, name
    assert str(ROOT) not in html and "/tmp" not in html  # no absolute path


def test_page_in_headless_chromium(generated: Path) -> None:
    from tests.browser import BrowserUnavailableError, open_page

    shot = generated / SCREENSHOT
    try:
        seen = open_page(generated / "index.html", shot)
    except BrowserUnavailableError as why:
        pytest.skip(f"headless Chromium cannot run here: {why}")
    assert seen.console_errors == []
    assert seen.failed_requests == []
    assert all(u.startswith("file://") for u in seen.requests), seen.requests
    html = (generated / "index.html").read_text(encoding="utf-8")
    assert len(seen.images) == html.count("<img ") == 3
    for img in seen.images:
        assert img["complete"] and img["width"] > 0 and img["height"] > 0, img
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert seen.size[1] > 3000  # the whole page, not one screen


def test_the_classes_section_counts_the_events_it_shows(generated: Path) -> None:
    """The confusion matrix is the swing policy's detected entanglements of the single-type
    bench logs (events.csv), by scenario and class, and the page shows it."""
    record = json.loads((generated / "report.json").read_text(encoding="utf-8"))
    scenario = {r["name"]: r["scenario"] for r in record["logs"]}
    truth_of = {"rigid": "rigid", "rope": "rope", "soft": "soft", "bungee": "soft"}
    expected: dict[str, dict[str, int]] = {}
    with (generated / "data" / "events.csv").open(encoding="utf-8") as f:
        for r in csv.DictReader(f):
            kind = scenario.get(r["log"])
            if (r["policy"] != "swing" or kind not in truth_of or r["obstructed"] != "true"
                    or r["truth_contact"] != "true" or not r["latency_s"]
                    or float(r["latency_s"]) < 0):
                continue
            row = expected.setdefault(truth_of[kind], {})
            row[r["class"]] = row.get(r["class"], 0) + 1
    counts = record["tables"]["classes"]["counts"]
    assert {t: {c: n for c, n in row.items() if n} for t, row in counts.items()
            if any(row.values())} == expected
    assert sum(sum(row.values()) for row in expected.values()) > 20
    html = (generated / "index.html").read_text(encoding="utf-8")
    assert 'id="classes"' in html and "Event classes" in html
    # every class the events give is one measured at 0.8 or better (the rest: unclassified)
    given = {c for row in expected.values() for c in row}
    for c in given - {"unclassified"}:
        m = record["tables"]["classes"]["measured"][c]
        assert m["right"] / m["given"] >= 0.8, c
    # a class these logs give right less often than 0.8 is said so, with events.csv's counts
    text = " ".join(_page_text(html))
    for c in given - {"unclassified"}:
        n_given = sum(row.get(c, 0) for row in expected.values())
        n_right = expected.get(c, {}).get(c, 0)
        wrong = record["tables"]["classes"]["wrong_by_log"][c]
        assert sum(wrong.values()) == n_given - n_right, c
        claim = f"On these logs {c} is right {n_right} of {n_given}"
        assert (claim in text) == (n_right / n_given < 0.8), (c, n_right, n_given)


def test_the_page_prints_no_long_floats_and_no_reprs(generated: Path) -> None:
    """Numbers at one precision per unit (mboreplay.numbers): no float with more than 6
    decimals and no Python repr of a dict or list anywhere on the page."""
    html = (generated / "index.html").read_text(encoding="utf-8")
    text = " ".join(_page_text(html))
    assert not re.search(r"\d\.\d{7,}", text), re.search(r".{40}\d\.\d{7,}.{10}", text)
    assert "{'" not in text and "['" not in text, text[max(0, text.find("['") - 80):][:160]
