"""Batch checks of many designs for a design-review pipeline: each design's
spec, and its figures against a baseline (a previous check's JSON).

A design fails when its spec is not met (forward, and after calibration when
asked) or when one of its figures got worse than the baseline's by more than
`spec.regression_margin` (DEFAULT_MARGIN without one). A design file that is
invalid is reported as such and makes the batch exit 2; an internal error
exits 3 — a crash never looks like a failed spec. Results are deterministic
(same seed, same numbers), so a change of a figure is a change of the design
or of the tool, not noise.
"""
from __future__ import annotations

import bisect
import contextlib
import json
import math
import re
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional
from xml.sax.saxutils import escape, quoteattr

from . import __version__

DEFAULT_MARGIN = 0.05
CHECK_SCHEMA = 1
# figure key → (where in a design's entry, better is "lower" | "higher")
FIGURES = {"mean_mm": "lower", "p95_mm": "lower", "p99_73_mm": "lower", "max_mm": "lower",
           "yield": "higher", "after_calibration_p95_mm": "lower"}
EXIT = {"met": 0, "not_met": 1, "regression": 1, "invalid": 2, "error": 3}


@dataclass
class DesignCheck:
    file: str
    status: str                      # met | not_met | regression | invalid | error
    name: Optional[str] = None
    sha256: Optional[str] = None
    figures: dict = field(default_factory=dict)
    spec: dict = field(default_factory=dict)
    baseline: Optional[dict] = None
    regressions: list = field(default_factory=list)
    message: str = ""
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("file", "name", "sha256", "status", "figures",
                                              "spec", "baseline", "regressions", "message",
                                              "seconds")}


def figures_of(result: dict) -> dict:
    """The figures a check compares, from an `analyse` JSON result (mm)."""
    acc = result["accuracy"]
    out = {k: acc[k] for k in ("mean_mm", "p95_mm", "p99_73_mm", "max_mm", "yield")}
    after = result.get("accuracy_after_calibration")
    if after is not None and after.get("robot_metric_p95_mm") is not None:
        # the after-calibration population is small: its P95 of the robot metric,
        # named for what it is
        out["after_calibration_p95_mm"] = after.get("robot_metric_p95_mm")
    return out


def compare(figures: dict, base: dict, margin: float) -> list:
    """Figures worse than the baseline's by more than `margin` (relative)."""
    out = []
    for key, better in FIGURES.items():
        new, old = figures.get(key), base.get(key)
        if new is None or old is None:
            continue
        if better == "lower":
            worse = new > old * (1.0 + margin) and new - old > 1e-9
        else:
            worse = new < old - margin * max(old, 1e-12) and old - new > 1e-12
        if worse:
            out.append({"figure": key, "baseline": old, "now": new,
                        "change": (new - old) / old if old else None, "margin": margin})
    return out


def check_design(path, *, baselines: Optional[dict] = None, samples: Optional[int] = None,
                 calibration: bool = False, allow_large: bool = False) -> DesignCheck:
    """One design: analyse it (forward; with the simulated calibration when
    asked and the design has a `calibration` section) and judge it.

    baselines : an earlier check's entries by design name (`load_baseline`);
        this design's is found by its name once it is loaded.
    """
    import time
    from .analysis import analyse
    from .schema import DesignError, load_design
    t0 = time.perf_counter()
    path = Path(path)
    try:
        d = load_design(path)
    except DesignError as e:
        return DesignCheck(str(path), "invalid", message=str(e))
    except OSError as e:
        return DesignCheck(str(path), "invalid", message=f"{path}: cannot read: {e.strerror or e}")
    entry = DesignCheck(str(path), "met", name=d.name, sha256=d.sha256)
    if not allow_large:
        # on a Dask worker this is the worker's own machine: what it runs on
        from .budget import estimate, too_large
        why = too_large(estimate(d, samples=samples, calibration=calibration))
        if why is not None:
            entry.status, entry.message = "invalid", f"{path}: {why}"
            return entry
    try:
        data = analyse(d, samples=samples).to_dict()
        if calibration and d.calibration is not None:
            from .decisions import calibration_and_decisions
            cal, _ = calibration_and_decisions(d, factors=False)   # only its verdict is read
            data["accuracy_after_calibration"] = cal["after"]
    except Exception:                                   # a bug: report it, keep going
        entry.status, entry.message = "error", traceback.format_exc(limit=8)
        return entry
    acc = data["accuracy"]
    entry.figures = figures_of(data)
    entry.spec = {"accuracy_mm": acc["spec_accuracy_mm"], "metric": acc["metric"],
                  "yield_required": acc["yield_required"], "spec_met": acc["spec_met"],
                  "verdict": _verdict_of(acc), "binding": acc.get("binding", True),
                  "yield_ci": acc.get("verdict_yield_ci", acc.get("yield_ci"))}
    # a design passes only when every binding verdict is `met` (shown by its interval)
    met = entry.spec["verdict"] == "met" or not entry.spec["binding"]
    after = data.get("accuracy_after_calibration")
    if after is not None and after.get("spec_met") is not None:
        entry.spec["after_calibration_mm"] = after.get("spec_mm")
        entry.spec["after_calibration_met"] = after["spec_met"]
        entry.spec["after_calibration_verdict"] = _verdict_of(after)
        if after.get("binding", True):
            met = met and entry.spec["after_calibration_verdict"] == "met"
    if not met:
        entry.status = "not_met"
    if baselines is not None:
        baseline = baselines.get(d.name, {})
        margin = d.spec.regression_margin if d.spec.regression_margin is not None else DEFAULT_MARGIN
        entry.baseline = {"figures": baseline.get("figures", {}), "sha256": baseline.get("sha256"),
                          "margin": margin}
        entry.regressions = compare(entry.figures, baseline.get("figures", {}), margin)
        if entry.regressions and entry.status == "met":
            entry.status = "regression"
    entry.seconds = round(time.perf_counter() - t0, 3)
    return entry


class _NonFinite(str):
    """NaN, Infinity or -Infinity as written in a JSON file (Python's json reads them)."""


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _baseline_errors(data) -> list:
    """What is wrong with a baseline's structure, as (path, message) with the
    path of the value at fault: [(("designs", 1, "figures", "mean_mm"), "…")]."""
    if not isinstance(data, dict):
        return [((), f"expected the JSON object of `tolerance check`, got a {type(data).__name__}")]
    if data.get("kind") not in ("check", "tolerance-check"):    # the latter: before 0.3
        return [(("kind",), 'not the JSON of `tolerance check` (no "kind": "check")')]
    errors = []
    version = data.get("schema_version")
    if version != CHECK_SCHEMA or isinstance(version, bool):
        errors.append((("schema_version",), f"this tool reads {CHECK_SCHEMA}, got {version!r}"))
    designs = data.get("designs")
    if not isinstance(designs, list):
        return errors + [(("designs",), f"expected a list of designs, got {designs!r}")]
    for i, e in enumerate(designs):
        where = ("designs", i)
        if not isinstance(e, dict):
            errors.append((where, f"expected an object with name and figures, got {e!r}"))
            continue
        if e.get("name") is not None and not isinstance(e["name"], str):
            errors.append((where + ("name",), f"expected a string, got {e['name']!r}"))
        figures = e.get("figures", {})
        if not isinstance(figures, dict):
            errors.append((where + ("figures",), f"expected an object of figures, got {figures!r}"))
            continue
        for key, v in figures.items():
            if key in FIGURES and not _is_number(v):
                shown = str(v) if isinstance(v, _NonFinite) else repr(v)
                errors.append((where + ("figures", key), f"expected a finite number, got {shown}"))
    return errors


def _path_text(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


_JSON_SPACE = re.compile(r"[ \t\n\r]*")


class _JsonLocator:
    """Where values start in a JSON text: offset(path) of the value at path
    (the last of duplicate keys, as json.loads keeps it), or of the deepest
    part of the path that is there. Each object's members and each array's
    elements are scanned once and kept."""

    def __init__(self, text: str):
        self.text = text
        self.decoder = json.JSONDecoder(parse_constant=_NonFinite)
        self.members = {}
        self.newlines = None

    def _ws(self, i):
        return _JSON_SPACE.match(self.text, i).end()

    def _scan(self, pos):
        """{key or index: offset of its value} of the object or array at pos."""
        got = self.members.get(pos)
        if got is not None:
            return got
        text, got = self.text, {}
        if text[pos] == "{":
            i = self._ws(pos + 1)
            while i < len(text) and text[i] == '"':
                key, i = json.decoder.scanstring(text, i + 1)
                i = self._ws(self._ws(i) + 1)            # past the colon
                got[key] = i
                _, i = self.decoder.raw_decode(text, i)
                i = self._ws(i)
                if i < len(text) and text[i] == ",":
                    i = self._ws(i + 1)
        elif text[pos] == "[":
            i, k = self._ws(pos + 1), 0
            while i < len(text) and text[i] != "]":
                got[k] = i
                _, i = self.decoder.raw_decode(text, i)
                i, k = self._ws(i), k + 1
                if i < len(text) and text[i] == ",":
                    i = self._ws(i + 1)
        self.members[pos] = got
        return got

    def offset(self, path) -> int:
        pos = self._ws(0)
        for part in path:
            if pos >= len(self.text) or self.text[pos] not in "{[":
                break
            nxt = self._scan(pos).get(part)
            if nxt is None:
                break
            pos = nxt
        return pos

    def line(self, path) -> int:
        if self.newlines is None:
            self.newlines = [m.start() for m in re.finditer("\n", self.text)]
        return bisect.bisect_left(self.newlines, self.offset(path)) + 1


def load_baseline(path) -> dict:
    """Entries of a previous check's JSON, by design name, validated as a
    design is (kind, schema version, shape, finite figures; every error at
    once). ValueError names the line and the field of every error."""
    from .limits import DATA, FileTooLarge, read_limited
    try:
        raw = read_limited(path, DATA, "a result or baseline JSON file")
    except FileTooLarge as e:
        raise ValueError(str(e)) from None
    except OSError as e:
        raise ValueError(f"cannot read: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        raise ValueError(f"line {line}: not UTF-8 text (byte {e.start})") from None
    try:
        data = json.loads(text, parse_constant=_NonFinite)
    except json.JSONDecodeError as e:
        raise ValueError(f"line {e.lineno} column {e.colno}: not valid JSON: {e.msg}") from None
    except RecursionError:
        raise ValueError("not valid JSON: nested too deeply") from None
    errors = _baseline_errors(data)
    if errors:
        lines, locate = [], _JsonLocator(text)
        for where, msg in errors:
            line = None
            with contextlib.suppress(ValueError, RecursionError):   # a help, not a must
                line = locate.line(where)
            field = _path_text(where)
            lines.append((f"line {line}: " if line else "") + (f"{field}: " if field else "") + msg)
        raise ValueError("\n".join(lines))
    return {e["name"]: e for e in data["designs"] if e.get("name")}


def check_designs(paths, *, baseline: Optional[dict] = None, samples: Optional[int] = None,
                  calibration: bool = False, client=None, allow_large: bool = False,
                  progress: Optional[Callable[[int, int], None]] = None) -> dict:
    """Check every design; the batch's JSON-ready result with its exit code.

    client : a `dask.distributed.Client` — one task per design on its workers.
    """
    paths = [str(p) for p in paths]
    if client is not None:
        futures = [client.submit(check_design, p, baselines=baseline, samples=samples,
                                 calibration=calibration, allow_large=allow_large, pure=False)
                   for p in paths]
        entries = []
        try:
            for i, f in enumerate(futures):
                entries.append(f.result())
                if progress:
                    progress(i + 1, len(paths))
        except BaseException:          # an interrupt: the cluster stops the batch too
            client.cancel(futures, force=True)
            raise
    else:
        entries = []
        for i, p in enumerate(paths):
            entries.append(check_design(p, baselines=baseline, samples=samples,
                                        calibration=calibration, allow_large=allow_large))
            if progress:
                progress(i + 1, len(paths))
    named = [e.name for e in entries if e.name]
    twins = sorted({n for n in named if named.count(n) > 1})
    counts = {s: sum(e.status == s for e in entries) for s in EXIT}
    code = max((EXIT[e.status] for e in entries), default=0)
    missing = [] if baseline is None else sorted(set(baseline) - {e.name for e in entries})
    return {"kind": "check", "schema_version": CHECK_SCHEMA, "tool_version": __version__,
            "designs": [e.to_dict() for e in entries], "summary": counts,
            "baseline_designs_not_checked": missing, "exit_code": code,
            "notes": [f"several designs are named {n!r}: a baseline matches designs by name"
                      for n in twins]}


def _pct(y) -> str:
    return f"{100.0 * y:.2f} %"


def _verdict_of(block: dict) -> str:
    """A block's verdict; from its point estimate for results without one."""
    v = block.get("verdict")
    return v if v is not None else ("met" if block.get("spec_met") else "not_met")


def spec_missed_text(entry: dict) -> str:
    """What a design missed, in words: 'spec not met: yield 97.10 % of robots
    within 1.2 mm (max error), 99.73 % required'."""
    spec, fig = entry["spec"], entry["figures"]
    parts = []
    verdict = spec.get("verdict", "met" if spec.get("spec_met", True) else "not_met")
    if verdict != "met" and spec.get("binding", True):
        got = f"yield {_pct(fig['yield'])}" if fig.get("yield") is not None else "the yield"
        text = (f"{got} of robots within {spec['accuracy_mm']:g} mm ({spec['metric']} "
                f"error), {_pct(spec['yield_required'])} required")
        if verdict == "not_shown":
            ci = spec.get("yield_ci")
            text += (" — not shown by the sample" + ("" if not ci else
                     f" (interval {_pct(ci[0])} … {_pct(ci[1])}): more robots would tell"))
        parts.append(text)
    if spec.get("after_calibration_verdict") == "not_shown" and \
            spec.get("after_calibration_met") is not False:
        parts.append("after calibration: the promise is not shown by the simulated robots")
    if spec.get("after_calibration_met") is False:
        after = fig.get("after_calibration_p95_mm")
        got = "" if after is None else f"P95 {after:.4g} mm "
        limit = spec.get("after_calibration_mm")
        parts.append(f"after calibration {got}against "
                     + ("its spec" if limit is None else f"{limit:g} mm"))
    return "spec not met: " + ("; ".join(parts) or "see the figures")


def junit_xml(result: dict) -> str:
    """The batch as JUnit XML (one test case per design), for CI dashboards."""
    cases = []
    for e in result["designs"]:
        name = quoteattr(e["name"] or e["file"])
        body = ""
        if e["status"] in ("not_met", "regression"):
            what = spec_missed_text(e) if e["status"] == "not_met" else \
                "regression: " + "; ".join(f"{r['figure']} {r['baseline']:.4g} → {r['now']:.4g}"
                                           for r in e["regressions"])
            body = f'<failure message={quoteattr(what)}>{escape(json.dumps(e["figures"]))}</failure>'
        elif e["status"] in ("invalid", "error"):
            body = f'<error message={quoteattr(e["status"])}>{escape(e["message"])}</error>'
        cases.append(f'  <testcase classname="tolerance.check" name={name} '
                     f'file={quoteattr(e["file"])} time="{e["seconds"]}">{body}</testcase>')
    s = result["summary"]
    fails = s["not_met"] + s["regression"]
    errors = s["invalid"] + s["error"]
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<testsuite name="tolerance check" '
            f'tests="{len(cases)}" failures="{fails}" errors="{errors}">\n'
            + "\n".join(cases) + "\n</testsuite>\n")

