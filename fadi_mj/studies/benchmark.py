"""``fadi-mj benchmark``: every controller on every shipped scenario family, on both plants
where they apply, with a robustness column over a seeded Monte Carlo (docs/BASELINES.md).

The runs are the points of a sweep, run on its engines (local worker processes, or Dask):
one row per (family, plant, controller, sample), sample 0 the scenario as shipped and samples
1..K its Monte Carlo draws of the plant's payload mass and of the disturbances' amplitude,
the same draws for every controller (common random numbers) on the family's first plant.
Every controller runs at its gains as shipped: FADI and ABB the paper's, the baselines their
written rules (``--controller``'s switch, docs/BASELINES.md).
"""

from __future__ import annotations

import csv
import json
import math
import random
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: The controllers compared, in table order: a kind, or a variant of one (its overrides in
#: :data:`VARIANTS`).
CONTROLLERS = ("fadi", "abb", "ladrc", "pid", "pid_cascade", "sta")
#: The variants: name -> (the kind, its overrides, the chain length every chain must have;
#: a family whose system has other chains does not run it).
VARIANTS = {"pid_cascade": ("pid", ("controller.cascade=true",), 3)}
#: Every run's ``output.expressions``: the scenario's functions compiled apart from the loop,
#: so that the families of one system, plant and controller share one compiled loop (27
#: loops where inlined expressions make 66; the numbers are the same bits either way).
EXPRESSIONS = "apart"
#: The shipped runs' trajectory.npz rate [Hz] (their figures and the recording; the table's
#: metrics are computed from every step): 1/20 of the arms' steps, 1/100 of ex. 1's.
TRAJECTORY_RATE = 500.0
#: The metrics of a row (run_point's) that the table reports, with units: "y" is the output's
#: unit, "u" the input's.
METRICS = {"rms_error": "y", "abs_error_1": "y", "abs_error_2": "y", "abs_error_5": "y",
           "settling_time": "s", "max_abs_u": "u", "max_abs_u_applied": "u",
           "saturated_fraction": "1", "control_energy": "u^2 s", "chattering": "u/s"}
#: Monte Carlo factors on the payload mass and the disturbances' amplitude: U[lo, hi].
FACTORS = (0.5, 1.5)


@dataclass(frozen=True)
class Family:
    """One scenario family: its shipped scenario, the plants it runs on (the first carries the
    Monte Carlo), and the plant constant that is its payload mass (None: none)."""

    name: str
    scenario: str
    plants: tuple[str, ...]
    payload: str | None
    description: str


FAMILIES = (
    Family("ex1", "numerical", ("analytic",), None, "ex. 1 (eqs. 46-47)"),
    Family("ex1_noise", "numerical_noise", ("analytic",), None, "ex. 1 with measurement noise"),
    Family("arm", "arm_as_printed", ("mujoco", "analytic"), "M0", "the arm as printed"),
    Family("arm_dawson", "arm_dawson", ("mujoco", "analytic"), "M0", "the arm, Dawson's set"),
    Family("arm_mismatch", "arm_payload_mismatch", ("mujoco", "analytic"), "M0",
           "the arm, payload 2x the model's"),
    Family("two_link_saturating", "two_link_saturating", ("mujoco", "analytic"), "mp",
           "two-link arm, a saturating reference"),
    Family("two_link", "two_link_track", ("mujoco", "analytic"), "mp", "two-link arm"),
)


def _draws(samples: int, seed: int) -> list[tuple[float, float]]:
    """(mass factor, disturbance factor) per Monte Carlo sample: the same for every family
    and controller (common random numbers)."""
    rng = random.Random(seed)
    return [(rng.uniform(*FACTORS), rng.uniform(*FACTORS)) for _ in range(samples)]


def tasks(families: Sequence[Family] = FAMILIES, controllers: Sequence[str] = CONTROLLERS,
          samples: int = 3, seed: int = 0, horizon: float | None = None,
          kernel: str | None = None) -> list[dict[str, Any]]:
    """The sweep tasks (:func:`fadi_mj.studies.sweep.run_point`'s argument) of a benchmark;
    ``horizon`` [s] and ``kernel`` override every scenario's."""
    from ..scenario import load, toml_value

    out = []
    draws = _draws(samples, seed)
    for fam in families:
        sc = load(fam.scenario)
        dists = list(sc.spec.disturbance.d)
        mass = getattr(sc.true.params, fam.payload) if fam.payload else None
        chains = set(sc.nominal.system.chain_lengths)
        for pi, plant in enumerate(fam.plants):
            for ctrl in controllers:
                kind, extra, length = VARIANTS.get(ctrl, (ctrl, (), None))
                if length is not None and chains != {length}:
                    continue
                for k in range(samples + 1 if pi == 0 else 1):
                    sets = [f"plant.kind={toml_value(plant)}",
                            f"output.expressions={toml_value(EXPRESSIONS)}",
                            f"output.trajectory_rate={TRAJECTORY_RATE!r}"]
                    if kind != "fadi":
                        sets.append(f"controller.kind={toml_value(kind)}")
                    sets += extra
                    if horizon is not None:
                        sets.append(f"horizon={horizon!r}")
                    if kernel is not None:
                        sets.append(f"output.kernel={toml_value(kernel)}")
                    # what the row is, beside the run's overrides (``values`` would be
                    # applied as overrides by run_point)
                    labels: dict[str, Any] = {"family": fam.name, "plant": plant,
                                              "controller": ctrl}
                    # the shipped run too scales its disturbances, by 1.0 (bit for bit the
                    # same): one expression shape, so one loop per controller and plant
                    fm, fd = draws[k - 1] if k else (1.0, 1.0)
                    if k and mass is not None:
                        sets.append(f"plant.constants.{fam.payload}={mass * fm!r}")
                    sets.append("disturbance.d=" + toml_value([f"{fd!r}*({d})" for d in dists]))
                    labels.update(mass_factor=fm if mass is not None else None,
                                  disturbance_factor=fd)
                    out.append({"scenario": fam.scenario, "sets": sets, "point": len(out),
                                "sample": k, "values": {}, "labels": labels,
                                "domain_modules": [], "trust_code": False,
                                "loop": (sc.system.kind, plant, kind)})
    return out


def run_labelled(todo: Sequence[dict[str, Any]], keep: Sequence[str], jobs: int | None,
                 engine: str, scheduler: str | None,
                 progress: Callable[[int, int, dict[str, Any]], None] | None
                 ) -> tuple[list[dict[str, Any]], Any]:
    """A study's sweep tasks run on an engine (local workers, or Dask) in
    :func:`compile_order`: (rows, the engine's run), each row its task's ``labels``, its
    point and the ``keep`` fields of :func:`fadi_mj.studies.sweep.run_point`'s row, in the
    tasks' order."""
    from .sweep import default_jobs
    from .sweep.local import run_local
    from .sweep.result import EngineRun

    run = EngineRun([], 0)
    order = compile_order(todo)
    if engine == "dask":
        from .sweep.dask import run_dask

        run_dask(order, jobs, scheduler, progress, into=run)
    else:
        run_local(order, jobs or default_jobs(), progress, into=run)
    labels = {t["point"]: t["labels"] for t in todo}
    rows = sorted(({**labels[r["point"]], "point": r["point"],
                    **{k: r.get(k) for k in keep}} for r in run.rows),
                  key=lambda r: r["point"])
    return rows, run


def compile_order(todo: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The tasks in the order they are given to the workers: the first task of every loop
    (system, plant, controller kind: what compiles one) before any second, so that the
    workers compile different loops side by side rather than one loop twice, and the runs
    that load a compiled loop come after it; the loops that take longest to compile first
    (the largest systems', and FADI's and ABB's before the baselines': measured cold, the
    two-link arm's FADI loop takes about 2 minutes, ex. 1's baselines under 30 s), so that
    no long compile starts last."""
    buckets: dict[Any, list[dict[str, Any]]] = {}
    for t in todo:
        buckets.setdefault(t["loop"], []).append(t)
    size = {f.scenario: n for f, n in _states().items()}
    order = sorted(buckets, key=lambda key: (-size.get(buckets[key][0]["scenario"], 0),
                                             key[2] not in ("fadi", "abb")))
    rounds = max((len(b) for b in buckets.values()), default=0)
    return [buckets[key][i] for i in range(rounds) for key in order if i < len(buckets[key])]


def _states() -> dict[Family, int]:
    """Each family's number of states (what its loops' compile time grows with)."""
    from ..scenario import load

    return {f: load(f.scenario).nominal.system.n for f in FAMILIES}


def _strip(row: dict[str, Any]) -> dict[str, Any]:
    """A row without the keys the task put in for the engines."""
    return {k: v for k, v in row.items() if k not in ("traceback",)}


def table(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One line per (family, plant, controller): the shipped scenario's metrics, and over its
    Monte Carlo samples the worst RMS error (inf where a sample diverged), the spread (the
    standard deviation of the samples' RMS) and how many diverged."""
    lines: dict[tuple[str, str, str], dict[str, Any]] = {}
    for r in rows:
        key = (r["family"], r["plant"], r["controller"])
        line = lines.setdefault(key, {"family": key[0], "plant": key[1], "controller": key[2],
                                      "mc": []})
        if r["sample"] == 0:
            line["status"] = r["status"]
            for m in METRICS:
                line[m] = r.get(m)
            line["message"] = r.get("message", "")
        else:
            line["mc"].append(r.get("rms_error") if r["status"] == "ok" else math.inf)
    out = []
    for line in lines.values():
        mc = line.pop("mc")
        ok = [v for v in mc if v is not None and math.isfinite(v)]
        line["mc_samples"] = len(mc)
        line["mc_diverged"] = len(mc) - len(ok)
        line["mc_worst_rms"] = (max(mc) if mc and all(v is not None for v in mc) else None)
        line["mc_spread_rms"] = float(np.std(ok)) if len(ok) > 1 else None
        out.append(line)
    order = {f.name: i for i, f in enumerate(FAMILIES)}
    out.sort(key=lambda r: (order.get(r["family"], 99), r["plant"],
                            CONTROLLERS.index(r["controller"])
                            if r["controller"] in CONTROLLERS else 99))
    return out


def _json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
    if isinstance(v, dict):
        return {k: _json_safe(e) for k, e in v.items()}
    if isinstance(v, list):
        return [_json_safe(e) for e in v]
    return v


def run_benchmark(out: Path, samples: int = 3, seed: int = 0, jobs: int | None = None,
                  engine: str = "local", scheduler: str | None = None,
                  families: Sequence[Family] = FAMILIES,
                  controllers: Sequence[str] = CONTROLLERS, horizon: float | None = None,
                  kernel: str | None = None,
                  progress: Callable[[int, int, dict[str, Any]], None] | None = None,
                  figures: bool = True, record: bool = True) -> dict[str, Any]:
    """Run the benchmark and write ``benchmark.json``, ``benchmark.csv``, the figures
    (``benchmark_<family>.png`` and ``benchmark_rms.png``, with the ``[plots]`` extra) and
    ``benchmark.rrd`` (the shipped scenarios' runs side by side) into ``out``.

    Parameters
    ----------
    out : Path
        The folder.
    samples : int
        Monte Carlo samples per family and controller (0: the shipped scenarios only).
    seed : int
        The draws' seed.
    jobs, engine, scheduler
        As ``fadi-mj sweep``'s: worker processes, ``local`` or ``dask``, a Dask scheduler.
    families, controllers
        What to run (default: all).
    horizon : float, optional
        Every run's horizon [s] instead of its scenario's (a short check).
    kernel : str, optional
        Every run's ``output.kernel`` (``python``: nothing compiled).
    progress : callable, optional
        ``progress(done, total, row)`` as each run finishes.
    figures, record : bool
        Draw the figures (needs matplotlib), write the recording.

    Returns
    -------
    dict
        ``table`` (:func:`table`), ``rows``, ``wall_time_s``, ``files``.
    """
    from .sweep import default_jobs
    from .sweep.local import run_local
    from .sweep.result import EngineRun

    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f"--controllers: {c!r} is not one of {', '.join(CONTROLLERS)}")
    if samples < 0:
        raise ValueError(f"--samples: must be >= 0, got {samples}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # the shipped runs' folders are this benchmark's own: an earlier one's must not be read
    shutil.rmtree(out / "runs", ignore_errors=True)
    todo = tasks(families, controllers, samples, seed, horizon, kernel)
    for t in todo:  # the shipped scenarios' trajectories, for the figures and the recording
        if t["sample"] == 0:
            t["out"] = str((out / "runs" / str(t["point"])).resolve())
    t0 = time.perf_counter()
    run = EngineRun([], 0)
    if engine == "dask":
        from .sweep.dask import run_dask

        run_dask(compile_order(todo), jobs, scheduler, progress, into=run)
    else:
        run_local(compile_order(todo), jobs or default_jobs(), progress, into=run)
    wall = time.perf_counter() - t0
    labels = {t["point"]: t["labels"] for t in todo}
    rows = sorted(({**labels[r["point"]], **_strip(r)} for r in run.rows),
                  key=lambda r: r["point"])
    tab = table(rows)
    files = [out / "benchmark.json", out / "benchmark.csv"]
    meta = {"samples": samples, "seed": seed, "factors": FACTORS, "engine": engine,
            "jobs": run.jobs, "wall_time_s": wall, "horizon": horizon,
            "draws": _draws(samples, seed)}
    files[0].write_text(json.dumps(_json_safe({"meta": meta, "table": tab, "rows": rows}),
                                   indent=1) + "\n")
    with files[1].open("w", newline="") as fh:
        cols = ["family", "plant", "controller", "status", *METRICS, "mc_samples",
                "mc_diverged", "mc_worst_rms", "mc_spread_rms"]
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for line in tab:
            w.writerow(line)
    runs = _nominal_runs(out, rows)
    if figures:
        files += _figures(out, tab, runs)
    if record and runs:
        from ..recording import write_benchmark_recording

        files.append(write_benchmark_recording(out / "benchmark.rrd", runs))
    return {"table": tab, "rows": rows, "wall_time_s": wall, "files": [str(f) for f in files],
            "interrupted": run.interrupted}


def _nominal_runs(out: Path, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The shipped scenarios' results, ``family/plant/controller`` -> SimulationResult."""
    from ..api import load_result

    runs = {}
    for r in rows:
        folder = out / "runs" / str(r["point"])
        if r["sample"] == 0 and (folder / "trajectory.npz").exists():
            runs[f"{r['family']}/{r['plant']}/{r['controller']}"] = load_result(folder)
    return runs


def _figures(out: Path, tab: Sequence[dict[str, Any]], runs: dict[str, Any]) -> list[Path]:
    """Per family, the output error and the applied input of every controller overlaid (its
    first plant), and a bar chart of the RMS errors (two-column figures); without matplotlib,
    none and one line saying what to install."""
    from .. import plotting as P

    try:
        plt = P.pyplot("benchmark's figures")
    except ImportError as exc:
        print(f"fadi-mj benchmark: no figures: {exc}")
        return []
    paths = []
    for fam in FAMILIES:
        keys = [k for k in runs if k.split("/")[:2] == [fam.name, fam.plants[0]]]
        if not keys:
            continue
        fig, axes = P.subplots(2, 1, preset="two-column", height=3.6, sharex=True)
        with P.style("two-column"):
            for j, k in enumerate(keys):
                r = runs[k]
                e = np.max(np.abs(r.x[:, r.output_columns] - r.y_ref), axis=1)
                style = {"color": f"C{j}", "linestyle": P.LINESTYLES[j % len(P.LINESTYLES)]}
                axes[0, 0].semilogy(r.time, np.maximum(e, 1e-12), label=k.split("/")[2],
                                    **style)
                axes[1, 0].plot(r.time, r.u_applied[:, 0], **style)
            r0 = runs[keys[0]]
            unit = r0.units()
            axes[0, 0].set_ylabel(f"worst |y - y_r| [{unit['x'][r0.output_columns[0]]}]")
            axes[1, 0].set_ylabel(f"applied {r0.input_labels[0]} [{unit['u'][0]}]")
            axes[1, 0].set_xlabel("$t$ [s]")
            axes[0, 0].set_title(f"{fam.description} ({fam.plants[0]} plant)")
            for a in axes[:, 0]:
                a.grid(True, alpha=0.3)
            P.place_legend(axes[0, 0], ncols=len(keys))
        paths.append(P.save(fig, out / f"benchmark_{fam.name}.png", preset="two-column"))
        plt.close(fig)
    fams = [f for f in FAMILIES if any(line["family"] == f.name for line in tab)]
    fig, axes = P.subplots(1, 1, preset="two-column", height=3.0)
    ax = axes[0, 0]
    with P.style("two-column"):
        width = 0.8 / len(CONTROLLERS)
        for j, c in enumerate(CONTROLLERS):
            vals = []
            for f in fams:
                line = next((x for x in tab if x["family"] == f.name and
                             x["plant"] == f.plants[0] and x["controller"] == c), None)
                v = line.get("rms_error") if line and line.get("status") == "ok" else None
                vals.append(np.nan if v is None else v)
            ax.bar(np.arange(len(fams)) + (j - (len(CONTROLLERS) - 1) / 2) * width, vals,
                   width, label=c)
        ax.set_yscale("log")
        ax.set_xticks(np.arange(len(fams)), [f.name for f in fams])
        ax.set_ylabel("RMS error, [2 s, end] (no bar: diverged)")
        P.place_legend(ax, ncols=len(CONTROLLERS))
    paths.append(P.save(fig, out / "benchmark_rms.png", preset="two-column"))
    plt.close(fig)
    return paths
