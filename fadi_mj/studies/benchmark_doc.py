"""The generated parts of ``docs/BASELINES.md`` (``fadi-mj benchmark --docs``): the benchmark's
table, its robustness columns, a question / measurement / verdict table computed from them,
its figures, and the numbers themselves, embedded as JSON so that a test can rerun the
benchmark and check that the committed document is current.

The document's prose (the laws, the rules, why each controller does what it does) is written
by hand between the generated blocks, each of which is delimited by
``<!-- benchmark:NAME -->`` and ``<!-- /benchmark:NAME -->``; only those are rewritten.
"""

from __future__ import annotations

import datetime
import json
import math
import platform
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import docblocks
from .benchmark import CONTROLLERS, FAMILIES, Family
from .docblocks import Blocks

#: The generated blocks, in the order the document holds them.
BLOCKS = ("measured", "table", "robustness", "claims", "figures", "data")
#: How the table names each controller.
NAMES = {"fadi": "FADI", "abb": "ABB", "ladrc": "LADRC", "pid": "PID",
         "pid_cascade": "PID (cascade)", "sta": "super-twisting"}
#: A controller keeps its tracking over the Monte Carlo draws where none diverges and the
#: worst draw's RMS is within this factor of the shipped run's.
HOLDS = 1.5
#: The unit of each family's output (the tracked y).
UNITS = {"ex1": "", "ex1_noise": ""}


#: The document's generated blocks (:mod:`fadi_mj.studies.docblocks`).
DOC = Blocks("benchmark", BLOCKS)
#: The title of a new document (where there is none yet).
TITLE = "The benchmark: FADI, ABB and the baselines"
DocError = docblocks.DocError
check_document, fill, block_text, read_numbers = DOC.check, DOC.fill, DOC.text, \
    DOC.read_numbers


def numbers(result: dict[str, Any]) -> dict[str, Any]:
    """What the document is generated from: the table, the Monte Carlo's meta (deterministic:
    a rerun gives the same) and how this run went (``run``: wall time, machine; not
    checked)."""
    from .benchmark import _json_safe

    data = json.loads(Path(result["files"][0]).read_text())
    meta = data["meta"]
    keep = ("samples", "seed", "factors", "draws", "horizon")
    return _json_safe({
        "meta": {k: meta[k] for k in keep},
        "run": {"wall_time_s": meta["wall_time_s"], "jobs": meta["jobs"],
                "engine": meta["engine"], "date": datetime.date.today().isoformat(),
                "machine": _machine()},
        "table": data["table"]})


def _machine() -> str:
    import os

    import numpy

    parts = [f"{os.cpu_count()} cores", f"CPython {platform.python_version()}",
             f"numpy {numpy.__version__}"]
    for mod in ("numba", "mujoco"):
        try:
            parts.append(f"{mod} {__import__(mod).__version__}")
        except ImportError:
            pass
    return ", ".join(parts)


def study_numbers(result: dict[str, Any], *keys: str) -> dict[str, Any]:
    """What a study's document is generated from: ``result``'s ``keys``, and ``run`` (how
    this run went: wall time, workers, engine, date, machine; not checked), JSON-safe."""
    import datetime

    from .benchmark import _json_safe

    return _json_safe({**{k: result[k] for k in keys},
                       "run": {"wall_time_s": result["wall_time_s"], "jobs": result["jobs"],
                               "engine": result["engine"],
                               "date": datetime.date.today().isoformat(),
                               "machine": _machine()}})


class _Table:
    """The table's lines by (family, plant, controller)."""

    def __init__(self, lines: Sequence[dict[str, Any]]) -> None:
        self.lines = {(x["family"], x["plant"], x["controller"]): x for x in lines}

    def get(self, fam: str, plant: str, ctrl: str, key: str = "rms_error") -> Any:
        line = self.lines.get((fam, plant, ctrl))
        if line is None:
            return None
        if key in ("rms_error", "saturated_fraction", "chattering") and line["status"] != "ok":
            return math.inf
        v = line.get(key)
        return _number(v)

    def ran(self, fam: str, plant: str, ctrl: str) -> bool:
        return (fam, plant, ctrl) in self.lines


def _number(v: Any) -> Any:
    if v in ("inf", "-inf", "nan"):
        return float(v)
    return v


def _f(v: Any, unit: str = "") -> str:
    """3 significant digits with the unit; inf: diverges; None: not run."""
    if v is None:
        return "-"
    if not math.isfinite(v):
        return "diverges"
    text = f"{v:.3g}"
    return f"{text} {unit}".strip()


def _pct(v: Any) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.0f} %"


def _fam(name: str) -> Family:
    return next(f for f in FAMILIES if f.name == name)


def _unit(fam: str) -> str:
    return UNITS.get(fam, "rad")


def _ctrls(T: _Table, fam: str, plant: str) -> list[str]:
    return [c for c in CONTROLLERS if T.ran(fam, plant, c)]


def _ratio(a: float, b: float) -> str:
    return f"{b / a:.3g}x"


# --------------------------------------------------------------------------- the tables


def table_block(n: dict[str, Any]) -> str:
    """RMS of y - y_r over [2 s, end] (the worst output) per family, plant and controller."""
    T = _Table(n["table"])
    head = "| scenario (plant) | " + " | ".join(NAMES[c] for c in CONTROLLERS) + " |"
    lines = [head, "|---|" + "---|" * len(CONTROLLERS)]
    for fam in FAMILIES:
        for plant in fam.plants:
            if not any(T.ran(fam.name, plant, c) for c in CONTROLLERS):
                continue
            cells = [_f(T.get(fam.name, plant, c), _unit(fam.name)) for c in CONTROLLERS]
            lines.append(f"| {fam.scenario} ({plant}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def robustness_block(n: dict[str, Any]) -> str:
    """Per family, on its first plant: the worst RMS over the draws and how many diverged."""
    T = _Table(n["table"])
    meta = n["meta"]
    lo, hi = meta["factors"]
    draws = ", ".join(f"({m:.2f}, {d:.2f})" for m, d in meta["draws"])
    lines = [f"{meta['samples']} draws (seed {meta['seed']}) of (payload mass, disturbance "
             f"amplitude) factors, each U[{lo:g}, {hi:g}]: {draws}. Each cell: the worst RMS "
             "over the draws (the spread, the standard deviation of their RMS, in brackets) or "
             "how many diverged.", "",
             "| scenario (plant) | " + " | ".join(NAMES[c] for c in CONTROLLERS) + " |",
             "|---|" + "---|" * len(CONTROLLERS)]
    for fam in FAMILIES:
        plant = fam.plants[0]
        cells = []
        for c in CONTROLLERS:
            line = T.lines.get((fam.name, plant, c))
            if line is None:
                cells.append("-")
            elif line["mc_diverged"]:
                cells.append(f"{line['mc_diverged']} of {line['mc_samples']} diverge")
            else:
                spread = _number(line["mc_spread_rms"])
                cells.append(_f(_number(line["mc_worst_rms"]), _unit(fam.name)) +
                             (f" ({spread:.2g})" if spread is not None else ""))
        lines.append(f"| {fam.scenario} ({plant}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# --------------------------------------------------------------------------- the claims


def _rms_list(T: _Table, fam: str, plant: str) -> str:
    u = _unit(fam)
    return ", ".join(f"{NAMES[c]} {_f(T.get(fam, plant, c), u)}" for c in _ctrls(T, fam, plant))


def _best(T: _Table, fam: str, plant: str, among: Sequence[str]) -> str:
    return min(among, key=lambda c: T.get(fam, plant, c))


BASELINES = ("ladrc", "pid", "pid_cascade", "sta")


def claims(n: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(question, what the benchmark measured, verdict) rows, each computed from the table."""
    T = _Table(n["table"])
    out = []

    # 1. the arm as printed: the model known, the input mostly within its limits
    fam, plant = "arm", "mujoco"
    f = T.get(fam, plant, "fadi")
    base = [c for c in BASELINES if T.ran(fam, plant, c)]
    finite = [c for c in base if math.isfinite(T.get(fam, plant, c))]
    if finite and f < min(T.get(fam, plant, c) for c in finite):
        ratios = sorted(T.get(fam, plant, c) / f for c in finite)
        lost = [NAMES[c] for c in base if c not in finite]
        verdict = (f"yes: its RMS is {ratios[0]:.2g}-{ratios[-1]:.2g}x smaller than each "
                   "baseline's" + (f" ({', '.join(lost)} diverges)" if lost else ""))
    else:
        verdict = f"no: {NAMES[_best(T, fam, plant, ['fadi', *base])]} tracks best"
    out.append(("The arm as printed (MuJoCo), the model known and the input mostly within its "
                "limits (FADI saturated " + _pct(T.get(fam, plant, "fadi", "saturated_fraction"))
                + " of the run): does FADI track better than the baselines at the same "
                "bandwidth?", "RMS: " + _rms_list(T, fam, plant), verdict))

    # 2. heavy saturation: FADI against LADRC
    fam = "arm_dawson"
    f, lad = T.get(fam, plant, "fadi"), T.get(fam, plant, "ladrc")
    better = [NAMES[c] for c in BASELINES if T.ran(fam, plant, c) and T.get(fam, plant, c) < f]
    if lad < f:
        verdict = (f"no: LADRC's RMS is {100 * (1 - lad / f):.0f} % below FADI's; "
                   f"better than FADI: {', '.join(better)}")
    else:
        verdict = f"yes: FADI's RMS is {100 * (1 - f / lad):.0f} % below LADRC's"
    out.append(("Under heavy saturation (Dawson's set, MuJoCo; a perfect tracker needs more "
                "than the 10 V limit): does FADI track better than LADRC?",
                f"RMS: FADI {_f(f, 'rad')} (input saturated "
                f"{_pct(T.get(fam, plant, 'fadi', 'saturated_fraction'))} of the run), LADRC "
                f"{_f(lad, 'rad')} ({_pct(T.get(fam, plant, 'ladrc', 'saturated_fraction'))}); "
                "all: " + _rms_list(T, fam, plant), verdict))

    # 3. the payload twice the model's
    fam = "arm_mismatch"
    ctrls = _ctrls(T, fam, plant)
    best = _best(T, fam, plant, ctrls)
    f = T.get(fam, plant, "fadi")
    verdict = f"{NAMES[best]} tracks best" + (
        "" if best == "fadi" else "; FADI diverges" if not math.isfinite(f) else
        f"; FADI's RMS is {_ratio(T.get(fam, plant, best), f)} its")
    out.append(("A payload twice the model's (MuJoCo): which controller tracks best when "
                "the model is wrong?", "RMS: " + _rms_list(T, fam, plant), verdict))

    # 4. noise sensitivity on ex. 1
    parts, grows, lost = [], [], []
    for c in _ctrls(T, "ex1", "analytic"):
        a, b = T.get("ex1", "analytic", c), T.get("ex1_noise", "analytic", c)
        if not (math.isfinite(a) and math.isfinite(b)):
            lost.append(NAMES[c] + (" (with and without noise)" if not (
                math.isfinite(a) or math.isfinite(b)) else
                " (with noise)" if math.isfinite(a) else " (without noise)"))
            continue
        ca = T.get("ex1", "analytic", c, "chattering")
        cb = T.get("ex1_noise", "analytic", c, "chattering")
        parts.append(f"{NAMES[c]}: RMS {_f(a)} -> {_f(b)}, chattering {_f(ca)} -> {_f(cb)} /s")
        grows.append(f"{NAMES[c]}'s chattering x {cb / ca:.3g} and RMS x {b / a:.3g}")
    verdict = "; ".join(grows) + (f"; diverge: {', '.join(lost)}" if lost else "")
    out.append(("Measurement noise on ex. 1: what does it cost each controller (chattering: "
                "the total variation of the applied input per second)?",
                "; ".join(parts), verdict))

    # 5. the drive's cascade (each family's first plant)
    parts, helps, costs = [], [], []
    for fam in ("arm", "arm_dawson", "arm_mismatch", "two_link"):
        plant = _fam(fam).plants[0]
        if not T.ran(fam, plant, "pid_cascade"):
            continue
        a, b = T.get(fam, plant, "pid"), T.get(fam, plant, "pid_cascade")
        parts.append(f"{_fam(fam).scenario} {_f(a, 'rad')} -> {_f(b, 'rad')}")
        (helps if b < a else costs).append(_fam(fam).scenario)
    out.append(("Does the drive's cascade (an inner current PI) help the PID (MuJoCo)?",
                "RMS, PID -> PID with the cascade: " + "; ".join(parts),
                (f"helps on {', '.join(helps)}" if helps else "helps nowhere") +
                (f"; costs on {', '.join(costs)}" if costs else "")))

    # 6. the two-link arm
    for fam, what in (("two_link", "tracking"), ("two_link_saturating",
                                                 "a saturating reference")):
        plant = _fam(fam).plants[0]
        ctrls = _ctrls(T, fam, plant)
        best = _best(T, fam, plant, ctrls)
        f = T.get(fam, plant, "fadi")
        lost = [NAMES[c] for c in ctrls if not math.isfinite(T.get(fam, plant, c))]
        verdict = f"{NAMES[best]} tracks best" + (
            f", FADI's RMS {_ratio(T.get(fam, plant, best), f)} its" if best != "fadi" and
            math.isfinite(f) else "") + (f"; diverge: {', '.join(lost)}" if lost else "")
        out.append((f"The two-link arm, {what} (MuJoCo, decentralized baselines, coupled "
                    "FADI and ABB): which controller tracks best?",
                    "worst joint's RMS: " + _rms_list(T, fam, plant), verdict))

    # 7. robustness over the draws: every draw bounded, the worst within HOLDS x the shipped
    holds: dict[str, list[str]] = {c: [] for c in CONTROLLERS}
    ran: dict[str, int] = {c: 0 for c in CONTROLLERS}
    for fam in FAMILIES:
        for c in CONTROLLERS:
            line = T.lines.get((fam.name, fam.plants[0], c))
            if line is None or not line["mc_samples"]:
                continue
            ran[c] += 1
            worst, shipped = _number(line["mc_worst_rms"]), T.get(fam.name, fam.plants[0], c)
            if (not line["mc_diverged"] and worst is not None and math.isfinite(shipped)
                    and worst <= HOLDS * shipped):
                holds[c].append(fam.name)
    meta = n["meta"]
    best = max(len(v) for v in holds.values())
    out.append((f"Robustness: on how many families does each controller keep its tracking over "
                f"the {meta['samples']} draws of payload mass and disturbance amplitude (x U"
                f"[{meta['factors'][0]:g}, {meta['factors'][1]:g}], the same draws for all): "
                f"no draw diverges and the worst draw's RMS is within {HOLDS:g}x the shipped "
                "run's?",
                "; ".join(f"{NAMES[c]} {len(holds[c])} of {ran[c]}" +
                          (f" ({', '.join(holds[c])})" if holds[c] and len(holds[c]) < ran[c]
                           else "") for c in CONTROLLERS if ran[c]),
                "most: " + ", ".join(NAMES[c] for c in CONTROLLERS if ran[c] and
                                     len(holds[c]) == best)))

    # 8. do the two plants agree?
    same, differ = [], []
    for fam in FAMILIES:
        if len(fam.plants) < 2:
            continue
        orders = []
        for plant in fam.plants:
            ctrls = _ctrls(T, fam.name, plant)
            orders.append([c for c in sorted(ctrls, key=lambda c: T.get(fam.name, plant, c))])
        (same if orders[0] == orders[1] else differ).append(fam.scenario)
    out.append(("Do the MuJoCo and analytic plants rank the controllers alike (by RMS)?",
                f"the same order in {len(same)} of {len(same) + len(differ)} families" +
                (f"; another in {', '.join(differ)}" if differ else ""),
                "yes" if not differ else "not everywhere: the ranking is the plant's too"))
    return out


def claims_block(n: dict[str, Any]) -> str:
    lines = ["| question | what the benchmark measures | verdict |", "|---|---|---|"]
    lines += [f"| {q} | {m} | {v} |" for q, m, v in claims(n)]
    return "\n".join(lines)


def measured_block(n: dict[str, Any]) -> str:
    run, meta = n["run"], n["meta"]
    wall = run["wall_time_s"]
    return (f"Measured on {run['date']} ({run['machine']}): `fadi-mj benchmark --docs` with "
            f"{meta['samples']} Monte Carlo draws, seed {meta['seed']}, "
            f"{run['jobs']} {run['engine']} workers: its runs took "
            f"{int(wall // 60)}:{wall % 60:04.1f} (caches as they were). A test reruns the "
            "benchmark and fails when the numbers below are stale.")


def figures_block(figures: Sequence[str]) -> str:
    out = []
    for rel in figures:
        stem = Path(rel).stem
        fam = stem.removeprefix("benchmark_")
        title = ("the RMS errors, every family's first plant" if fam == "rms" else
                 f"{_fam(fam).description}: every controller's error and input")
        out += [f"![{title}]({rel})", ""]
    return "\n".join(out).rstrip()


def data_block(n: dict[str, Any]) -> str:
    return DOC.data(n)


def blocks(n: dict[str, Any], figures: Sequence[str]) -> dict[str, str]:
    """Every block's Markdown."""
    return {"measured": measured_block(n), "table": table_block(n),
            "robustness": robustness_block(n), "claims": claims_block(n),
            "figures": figures_block(figures), "data": data_block(n)}


def write_docs(doc: Path, result: dict[str, Any]) -> list[Path]:
    """Fill ``doc``'s blocks from a benchmark's ``result`` (:func:`run_benchmark`'s) and copy
    its figures into ``doc``'s folder's ``figures/``; returns the files written."""
    doc = Path(doc)
    text = DOC.read(doc, TITLE)
    check_document(text, doc)
    figs = [Path(f) for f in result["files"] if Path(f).suffix == ".png"]
    dest = doc.parent / "figures"
    dest.mkdir(parents=True, exist_ok=True)
    rel = []
    for f in figs:
        shutil.copyfile(f, dest / f.name)
        rel.append(f"figures/{f.name}")
    n = numbers(result)
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(fill(text, blocks(n, rel)))
    return [doc, *(dest / f.name for f in figs)]
