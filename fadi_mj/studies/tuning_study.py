"""The tuning study (docs/TUNING.md, generated): every controller tuned with the same budget,
seed policy and objective on the arm (MuJoCo, printed constants, payload Monte Carlo) and on
ex. 1, then its default and its tuned gains scored on Monte Carlo draws no study saw.

Every (case, controller) is one ``fadi-mj tune`` study in its own folder under ``out``: a
study stopped part-way goes on from its stored trials when the study runs again.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import tune as T


@dataclass(frozen=True)
class Case:
    """A scenario and the plant its studies run on."""

    name: str
    scenario: str
    plant: str
    title: str


CASES = (Case("arm", "arm_as_printed", "mujoco", "the arm as printed (MuJoCo)"),
         Case("ex1", "numerical", "analytic", "ex. 1 (eqs. 46-47)"))
CONTROLLERS = ("fadi", "abb", "ladrc", "pid", "sta")
NAMES = {"fadi": "FADI", "abb": "ABB", "ladrc": "LADRC", "pid": "PID", "sta": "super-twisting"}
#: The budget and the policy, the same for every controller: complete trials per study, the
#: objective (RMS error over [2 s, end]), the robust score (the mean over the nominal run and
#: SAMPLES Monte Carlo draws of payload mass and disturbance amplitude, U[0.5, 1.5] each),
#: the held-out draws, the seed and the batch.
TRIALS, SAMPLES, HOLDOUT, SEED, BATCH = 100, 2, 4, 0, T.BATCH
OBJECTIVE = T.Objective("rms", "mean", SAMPLES, SEED)


def run_study(out: Path | str = "runs/tuning", trials: int = TRIALS, jobs: int | None = None,
              engine: str = "local", scheduler: str | None = None,
              progress: Callable[[int, int, str], None] | None = None,
              cases: Sequence[Case] = CASES,
              controllers: Sequence[str] = CONTROLLERS) -> dict[str, Any]:
    """Tune every controller on every case; one row per (case, controller)."""
    t0 = time.perf_counter()
    rows = []
    total = trials * len(cases) * len(controllers)
    for i, (case, ctrl) in enumerate((c, k) for c in cases for k in controllers):
        def prog(done: int, _: int, note: str, base: int = i * trials,
                 what: str = f"{case.name}/{ctrl}") -> None:
            if progress is not None:
                progress(base + done, total, f" {what}{note}")

        res = T.tune(case.scenario, ctrl, trials, Path(out) / f"{case.name}-{ctrl}",
                     sets=[f'plant.kind="{case.plant}"'], objective=OBJECTIVE,
                     holdout=HOLDOUT, jobs=jobs, engine=engine, scheduler=scheduler,
                     batch=BATCH, progress=prog, figures=False, record=False)
        s = res.summary
        rows.append({"case": case.name, "controller": ctrl, "trials": s["trials"],
                     "stored_at_start": s["stored_at_start"],
                     "unit": s["unit"], "space": s["space"], "default": s["default"],
                     "best": s["best"], "holdout": s["holdout"], "history": s["history"]})
    from .sweep import default_jobs

    return {"rows": rows, "wall_time_s": time.perf_counter() - t0,
            "jobs": jobs or default_jobs(), "engine": engine,
            "settings": {"trials": trials, "samples": SAMPLES, "holdout": HOLDOUT,
                         "seed": SEED, "batch": BATCH, "objective": OBJECTIVE.metric,
                         "robust": OBJECTIVE.robust, "draws": OBJECTIVE.draws(),
                         "holdout_draws": OBJECTIVE.holdout(HOLDOUT),
                         "penalties": {"diverged": T.PENALTY_DIVERGED, "lost": T.PENALTY_LOST,
                                       "saturation": T.PENALTY_SATURATION,
                                       "constraint": T.PENALTY_CONSTRAINT}}}


# ---------------------------------------------------------------------------- the document
BLOCKS = ("measured", "claims", "table", "figures", "gains", "data")
TITLE = "Tuning every controller with the same budget"


def _doc() -> Any:
    from .docblocks import Blocks

    return Blocks("tuning", BLOCKS)


def numbers(result: dict[str, Any]) -> dict[str, Any]:
    """What the document is generated from (``run``: how this run went, not checked)."""
    from .benchmark_doc import study_numbers

    return study_numbers(result, "rows", "settings")


def _row(n: dict[str, Any], case: str, ctrl: str) -> dict[str, Any] | None:
    for r in n["rows"]:
        if r["case"] == case and r["controller"] == ctrl:
            return r
    return None


def _f(v: float | None, unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.3g}" + (f" {unit}" if unit and unit != "1" else "")


def _held(scores: Sequence[float]) -> int:
    """How many held-out runs tracked (a score below the lost arm's penalty)."""
    return sum(s < T.PENALTY_LOST for s in scores)


def measured_block(n: dict[str, Any]) -> str:
    run, st = n["run"], n["settings"]
    wall = run["wall_time_s"]
    draws = ", ".join(f"({m:.3f}, {d:.3f})" for m, d in st["draws"][1:])
    held = ", ".join(f"({m:.3f}, {d:.3f})" for m, d in st["holdout_draws"])
    resumed = [f"{r['case']}/{r['controller']}" for r in n["rows"] if r["stored_at_start"]]
    again = (f" Resumed from stored trials: {', '.join(resumed)} (their later trials are "
             "those the resumed study asked)." if resumed else "")
    return (f"Measured on {run['date']} ({run['machine']}): {len(n['rows'])} studies of "
            f"{st['trials']} trials each, batches of {st['batch']}, on {run['jobs']} "
            f"{run['engine']} workers, {int(wall // 60)}:{wall % 60:04.1f} wall time. "
            f"Objective: {st['objective']} (RMS error over [2 s, end]), robust "
            f"{st['robust']} over the nominal run and {st['samples']} draws of (payload "
            f"mass, disturbance amplitude) factors: {draws}; seed {st['seed']}. Held out: "
            f"{held} (on ex. 1, which has no payload, the second factor alone).{again}")


def table_block(n: dict[str, Any]) -> str:
    lines = ["| case | controller | study score: default -> tuned | held out, mean: default "
             "-> tuned | held out, worst: default -> tuned | held-out runs that track: "
             "default, tuned |", "|---|---|---|---|---|---|"]
    for case in CASES:
        for c in CONTROLLERS:
            r = _row(n, case.name, c)
            if r is None:
                continue
            u = r["unit"]
            h = r["holdout"]
            lines.append(
                f"| {case.title} | {NAMES[c]} | {_f(r['default']['score'], u)} -> "
                f"{_f(r['best']['score'], u)} | {_f(h['default']['mean'], u)} -> "
                f"{_f(h['best']['mean'], u)} | {_f(h['default']['worst'], u)} -> "
                f"{_f(h['best']['worst'], u)} | {_held(h['default']['scores'])}/"
                f"{len(h['default']['scores'])}, {_held(h['best']['scores'])}/"
                f"{len(h['best']['scores'])} |")
    return "\n".join(lines)


def gains_block(n: dict[str, Any]) -> str:
    lines = ["| case | controller | gain [unit] | default | tuned | range |",
             "|---|---|---|---|---|---|"]
    for case in CASES:
        for c in CONTROLLERS:
            r = _row(n, case.name, c)
            if r is None:
                continue
            for d in r["space"]:
                unit = "" if d["unit"] in ("-", "1") else f" [{d['unit']}]"
                lines.append(f"| {case.title} | {NAMES[c]} | `{d['key']}`{unit} | "
                             f"{d['default']:.4g} | {r['best']['params'][d['key']]:.4g} | "
                             f"{d['lo']:.3g} .. {d['hi']:.3g}{' (log)' if d['log'] else ''} |")
    return "\n".join(lines)


def _rank(n: dict[str, Any], case: str, which: str) -> list[str]:
    rows = [r for c in CONTROLLERS if (r := _row(n, case, c)) is not None]
    return [NAMES[r["controller"]] for r in sorted(
        rows, key=lambda r: r["holdout"][which]["mean"])]


def bought(default: Sequence[float], tuned: Sequence[float], unit: str) -> str:
    """The verdict on what tuning bought: a ratio of the held-out means where both track on
    every draw (scores without penalties), else how many draws each tracks on."""
    d, t = _held(default), _held(tuned)
    if d == t == len(default):
        md, mt = sum(default) / len(default), sum(tuned) / len(tuned)
        return (f"{md / mt:.3g}x lower mean RMS error" if mt < md else
                "nothing: the paper's gains score as well or better")
    if t > d:
        return (f"the paper's gains lose the output on {len(default) - d} of {len(default)} "
                f"held-out draws, the tuned gains on {len(tuned) - t}")
    return (f"no more tracked draws: {d} -> {t} of {len(default)} (the scores are "
            f"penalized: docs/TUNING.md)")


def claims(n: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(question, what the study measures, verdict), computed from the numbers."""
    out = []
    for case in CASES:
        f = _row(n, case.name, "fadi")
        if f is None:
            continue
        u = f["unit"]
        d, b = f["holdout"]["default"]["mean"], f["holdout"]["best"]["mean"]
        hd, hb = f["holdout"]["default"]["scores"], f["holdout"]["best"]["scores"]
        out.append((f"{case.title}: what tuning bought FADI over the paper's gains, on the "
                    "held-out draws",
                    f"mean score {_f(d, u)} -> {_f(b, u)}; worst "
                    f"{_f(f['holdout']['default']['worst'], u)} -> "
                    f"{_f(f['holdout']['best']['worst'], u)}; runs that track: "
                    f"{_held(hd)}/{len(hd)} -> {_held(hb)}/{len(hb)}",
                    bought(hd, hb, u)))
        before, after = _rank(n, case.name, "default"), _rank(n, case.name, "best")
        out.append((f"{case.title}: does the ranking of the controllers (held-out mean) "
                    "change after tuning?",
                    f"default gains: {' < '.join(before)}; tuned: {' < '.join(after)}",
                    "it stays" if before == after else
                    f"it changes: best {before[0]} -> {after[0]}" if before[0] != after[0]
                    else f"it changes below the top ({after[0]} stays best)"))
        fs, fh = f["best"]["score"], b
        out.append((f"{case.title}: does tuned FADI's score on the study's draws hold on "
                    "draws it never saw?",
                    f"study {_f(fs, u)}, held out {_f(fh, u)}",
                    "it holds (within 2x)" if fh <= 2 * fs else
                    f"it does not: {fh / fs:.3g}x worse held out"))
    return out


def claims_block(n: dict[str, Any]) -> str:
    lines = ["| question | what the study measures | verdict |", "|---|---|---|"]
    lines += [f"| {q} | {m} | {v} |" for q, m, v in claims(n)]
    return "\n".join(lines)


def figures(n: dict[str, Any], folder: Any) -> list[Any]:
    """``tuning_history.png``: the best score so far against the trial, a line per
    controller, a panel per case."""
    from .. import plotting as P

    plt = P.pyplot("the tuning study's figure")
    fig, axes = P.subplots(1, len(CASES), preset="two-column", height=2.4)
    with P.style("two-column"):
        for a, case in zip(axes.flat, CASES, strict=False):
            for j, c in enumerate(CONTROLLERS):
                r = _row(n, case.name, c)
                if r is None:
                    continue
                xs, best, run = [], [], math.inf
                for num, v in r["history"]:
                    run = min(run, v)
                    xs.append(num)
                    best.append(run)
                a.semilogy(xs, best, label=NAMES[c], color=f"C{j}",
                           linestyle=P.LINESTYLES[j % len(P.LINESTYLES)])
            a.set_title(case.title)
            a.set_xlabel("trial")
            a.grid(True, alpha=0.3)
            unit = next((r["unit"] for r in n["rows"] if r["case"] == case.name), "1")
            a.set_ylabel("best score so far" + (f" [{unit}]" if unit != "1" else ""))
        handles, labels = axes.flat[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=len(CONTROLLERS))
    path = P.save(fig, Path(folder) / "tuning_history.png", preset="two-column")
    plt.close(fig)
    return [path]


def figures_block(rel: Sequence[str]) -> str:
    return "\n\n".join(f"![the best score so far against the trial, per controller]({r})"
                       for r in rel)


def blocks(n: dict[str, Any], rel: Sequence[str]) -> dict[str, str]:
    return {"measured": measured_block(n), "claims": claims_block(n),
            "table": table_block(n), "gains": gains_block(n), "figures": figures_block(rel),
            "data": _doc().data(n)}


def write_docs(doc: Any, result: dict[str, Any]) -> list[Any]:
    """Fill ``doc``'s blocks from a study's ``result`` (:func:`run_study`) and draw its
    figure into ``doc``'s folder's ``figures/``; returns the files written."""
    from .docblocks import write_study

    return write_study(_doc(), doc, TITLE, numbers(result), figures, blocks)


def check_document(doc: Any) -> None:
    """Raise DocError unless ``doc`` holds the blocks (a missing one is made new)."""
    _doc().check(_doc().read(doc, TITLE), doc)


def read_numbers(doc: Any) -> dict[str, Any]:
    return _doc().read_numbers(doc)
