"""The ``fadi-mj`` command line: run, compare, sweep, list, validate and show scenarios.

Exit codes: 0 success; 2 bad input (scenario, option or file) or results that cannot be
written (disk full); 3 the run diverged (partial
results written); 4 the run raised an error (partial results and the traceback written);
130 interrupted by SIGINT, 143 by SIGTERM (partial results written); 1 internal error.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from .keys import shortcuts
from .progress import Progress, SweepProgress
from .signals import STOP, exit_status, held_until_written, interrupting

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_DIVERGED, EXIT_FAILED = 0, 1, 2, 3, 4
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143  # 128 + SIGINT, 128 + SIGTERM
EXIT_PIPE = 141  # 128 + SIGPIPE: stdout's reader went away (fadi-mj ... | head)
DEFAULT_SCENARIO = "arm_as_printed"

EPILOG = """exit codes:
  0    success
  1    internal error (a bug: please report it)
  2    bad input: scenario file, key, value or option (one line names the key); or
       a result file that cannot be written (disk full, I/O error): nothing is left
  3    the run diverged: partial results up to the divergence are written
  4    the run raised an error (e.g. in a user's system function): partial results are
       written, the traceback is in DIR/summary.json
  130  interrupted by Ctrl-C (SIGINT): partial results are written; a second Ctrl-C aborts
       at once, without them
  141  standard output was closed by its reader (e.g. | head): stopped quietly
  143  terminated by SIGTERM: partial results are written
  (a signal while the files are written is held until they are complete: 130/143 with
  every step and status ok)
"""


class InputError(Exception):
    """Bad input from the user; printed as one line, exit code 2."""


TRUST_HELP = ("allow a scenario whose system is Python code (system.kind = "
              "\"module:function\") to run it; without it such a scenario is refused (a "
              "scenario file is data that may come from anyone)")


def _trust(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trust-code", action="store_true", help=TRUST_HELP)


class _Parser(argparse.ArgumentParser):
    """argparse's parser, except that what it prints (``--help``, ``--version``, usage) must
    land: argparse swallows an OSError of that write, so ``--version > /dev/full`` would exit
    0 with nothing written; here the error reaches :func:`main` (one line, exit 2)."""

    def _print_message(self, message: str, file: Any = None) -> None:
        if message:
            out = file or sys.stderr
            out.write(message)
            out.flush()


def _tune_choices(name: str) -> tuple[str, ...]:
    """The choices of a tune option, from fadi_mj.studies.tune (which imports no Optuna)."""
    from .studies import tune as T

    return tuple(getattr(T, name))


def _parser() -> argparse.ArgumentParser:
    from ._version import __version__

    p = _Parser(
        prog="fadi-mj",
        description="FTDO-based approximate dynamic inversion (Yang & Pei 2020) on MuJoCo "
                    "physics and on the analytic model.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"fadi-mj {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    r = sub.add_parser("run", help="run one scenario and write its results",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run one scenario. Writes DIR/trajectory.npz and "
                                   "DIR/summary.json and prints a summary table.")
    r.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                   help=f"built-in name or TOML file (default: {DEFAULT_SCENARIO})")
    r.add_argument("--controller", metavar="KIND",
                   help="override controller.kind: fadi, abb, the baselines ladrc, pid and "
                        "sta (docs/BASELINES.md), or a registered kind; a FADI scenario's own "
                        "controller keys stay FADI's")
    r.add_argument("--plant", choices=("analytic", "mujoco"), help="override plant.kind")
    r.add_argument("--inversion", choices=("measured", "virtual"),
                   help="override controller.reading (what fills fh_i's last slot in Q_i)")
    r.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. --set controller.eps=0.02 (repeatable)")
    r.add_argument("--out", type=Path, help="output folder (default: a new "
                                            "runs/<scenario>/<YYYYmmdd-HHMMSS>, and "
                                            "runs/<scenario>/latest points at it)")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the result files of an existing --out folder (and an "
                        "existing --save file)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--no-record", action="store_true",
                   help="do not write DIR/recording.rrd (written by default)")
    r.add_argument("--video", action="store_true",
                   help="also film the MuJoCo scene offscreen into the recording and "
                        "DIR/video.mp4 (sets output.video; output.video_fps, video_size and "
                        "video_cameras tune it; needs pip install \"fadi-mj[video]\" and EGL "
                        "or OSMesa)")
    _viewer(r, save=True)
    _trust(r)

    ls = sub.add_parser("list", help="list the built-in scenarios and sweeps")
    ls.add_argument("--json", action="store_true",
                    help='print JSON: {"scenarios": {name: description}, "sweeps": {...}}')

    v = sub.add_parser("validate", help="check scenario files without running them")
    v.add_argument("files", nargs="+", help="built-in names or TOML files")
    _trust(v)

    s = sub.add_parser("show", help="print the fully resolved scenario (defaults filled in) "
                                    "and the constants the models use")
    s.add_argument("scenario", help="built-in name or TOML file")
    s.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    _trust(s)

    c = sub.add_parser("compare", help="run plant x controller combinations and compare them",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run every combination of --plants and --controllers on one "
                                   "scenario; write DIR/comparison.json and one overlaid "
                                   "DIR/recording.rrd (run/<plant>/<controller>/...).")
    c.add_argument("scenario", help="built-in name or TOML file")
    c.add_argument("--plants", default="",
                   help="comma list (default: every plant the system runs on, e.g. "
                        "mujoco,analytic for the arm)")
    c.add_argument("--controllers", default="fadi,abb",
                   help="comma list of fadi, abb, ladrc, pid, sta (default: %(default)s)")
    c.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value (repeatable)")
    c.add_argument("--out", type=Path, help="output folder (default: a new "
                                            "runs/<scenario>-compare/<YYYYmmdd-HHMMSS>; "
                                            "latest beside it)")
    c.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    c.add_argument("--no-record", action="store_true", help="do not write the recording")
    _viewer(c)
    _trust(c)

    b = sub.add_parser("bench", help="time the closed loops against MuJoCo's bare mj_step",
                       description="Measure, in one process, the wall time per step of bare "
                                   "mj_step on the arm, the MuJoCo and analytic closed loops "
                                   "(compiled kernel and Python reference), and the MuJoCo "
                                   "loop with its recording written (whole 20 s runs); print "
                                   "each with its ratio to mj_step. Also the default 'fadi-mj "
                                   "run --no-record' as a process, caches warm (numba's and "
                                   "Python's bytecode), beside a one-step run of it and a bare "
                                   "numpy + mujoco + numba process. Medians over --repeats.")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--steps", type=int, default=20_000, help="steps per timed run "
                   "(default: %(default)s)")
    b.add_argument("--repeats", type=int, default=3, help="repeats (default: %(default)s)")
    b.add_argument("--no-progress", action="store_true",
                   help="no progress bar (on stderr, per case, when it is a terminal)")

    bm = sub.add_parser(
        "benchmark", help="every controller (FADI, ABB, LADRC, PID, super-twisting) on every "
                          "shipped scenario family, both plants, with a Monte Carlo column",
        description="Run FADI, ABB and the baselines (docs/BASELINES.md: LADRC, PID, PID "
                    "with a drive's current cascade on the arms, super-twisting) on ex. 1 "
                    "(with and "
                    "without noise), the arm (as printed, Dawson's set, payload mismatch) and "
                    "the two-link arm (tracking, a saturating reference), on the analytic and "
                    "MuJoCo plants where both apply, each at its shipped or rule gains; plus "
                    "--samples Monte Carlo draws of the payload mass and the disturbances' "
                    "amplitude (x U[0.5, 1.5], the same draws for every controller) on each "
                    "family's first plant. Writes DIR/benchmark.json, benchmark.csv, figures "
                    "(with the [plots] extra) and benchmark.rrd; parallel on the sweep "
                    "engines.")
    bm.add_argument("--out", type=Path, help="output folder (default: a new "
                                             "runs/benchmark/<YYYYmmdd-HHMMSS>)")
    bm.add_argument("--overwrite", action="store_true",
                    help="replace the files of an existing --out folder")
    bm.add_argument("--samples", type=int, default=3,
                    help="Monte Carlo samples per family and controller (default: "
                         "%(default)s; 0: the shipped scenarios only)")
    bm.add_argument("--seed", type=int, default=0, help="the draws' seed (default: 0)")
    bm.add_argument("--controllers", help="comma-separated subset of fadi,abb,ladrc,pid,"
                                          "pid_cascade,sta")
    bm.add_argument("--families", help="comma-separated subset of the families (ex1, "
                                       "ex1_noise, arm, arm_dawson, arm_mismatch, "
                                       "two_link_saturating, two_link)")
    bm.add_argument("--horizon", type=float, help="every run's horizon [s] (a short check)")
    bm.add_argument("--jobs", type=int, help="worker processes (default: every core)")
    bm.add_argument("--engine", choices=("local", "dask"), default="local",
                    help="where the runs go (default: %(default)s)")
    bm.add_argument("--scheduler", help="dask: a running scheduler's address")
    bm.add_argument("--no-figures", action="store_true", help="no figures")
    bm.add_argument("--no-record", action="store_true", help="no benchmark.rrd")
    bm.add_argument("--no-progress", action="store_true", help="no progress bar")
    bm.add_argument("--docs", type=Path, metavar="FILE",
                    help="also rewrite the generated blocks of FILE (docs/BASELINES.md: the "
                         "tables, the verdicts, the embedded numbers) and copy the figures "
                         "into its figures/; the whole benchmark only (no --families, "
                         "--controllers or --horizon)")

    rp = sub.add_parser("report", help="run the paper's cases and write the reproduction report",
                        description="Run the paper's cases (examples 1 and 2, FADI and ABB, with "
                                    "and without noise, both constant sets) and write a Markdown "
                                    "report with a claim / measurement / verdict table for "
                                    "Section V and figures (PNG, SVG or PDF) mirroring the "
                                    "paper's figures 1-16, and a multi-input section on the "
                                    "two-link arm with figures 17-18 (needs matplotlib: pip "
                                    "install -e '.[plots]').")
    rp.add_argument("--out", type=Path, default=Path("docs/REPRODUCTION.md"),
                    help="report file (default: %(default)s); figures go to its figures/")
    rp.add_argument("--no-figures", action="store_true", help="tables only, no matplotlib")
    rp.add_argument("--format", choices=("png", "svg", "pdf"), default="png",
                    help="figure format (default: %(default)s)")
    rp.add_argument("--dpi", type=int, default=300,
                    help="resolution of PNG figures in dots per inch (default: %(default)s, "
                         "print quality at a 3.5 in column; SVG and PDF are vector, with "
                         "TrueType fonts)")
    rp.add_argument("--no-progress", action="store_true", help="no progress bar")
    rp.add_argument("--sampled", type=Path, default=Path("docs/SAMPLED.md"), metavar="FILE",
                    help="also run the sampled-data study (fadi-mj sampled) into FILE "
                         "(default: %(default)s)")
    rp.add_argument("--no-sampled", action="store_true",
                    help="the paper's report only, not the sampled-data study")
    rp.add_argument("--tuning", type=Path, metavar="FILE",
                    help="then also the tuning study (fadi-mj tuning, its studies in "
                         "runs/tuning) into FILE, e.g. docs/TUNING.md (about 35 minutes on 2 "
                         "cores; needs pip install \"fadi-mj[tune]\")")

    sa = sub.add_parser(
        "sampled", help="the sampled-data study: FADI, ABB and the baselines at a drive's "
                        "rate, sensors and delay (docs/SAMPLED.md)",
        description="Run FADI (explicit and implicit fast states), ABB, LADRC, PID and "
                    "super-twisting on the one-link arm (MuJoCo, plant.dt = 5e-5 s) and on "
                    "ex. 1, one effect at a time from the exact loop: control rates 20 kHz "
                    "to 1 kHz; an encoder of 2^16 to 2^10 counts/rev with the velocity "
                    "estimate; a current sensor's noise; a delay of 0-2 samples. Then "
                    "measure FADI's observer noise amplification and rewrite the generated "
                    "blocks of --docs (tables, verdicts, figures, numbers); parallel on the "
                    "sweep engines. Needs matplotlib for the figures.")
    _study_arguments(sa, "docs/SAMPLED.md")

    ar = sub.add_parser(
        "arms", help="the serial-arm study: the PUMA 560 under FADI, ABB and the baselines, "
                     "MuJoCo against the analytic twin (docs/ARMS.md)",
        description="Run the PUMA 560's scenarios (puma_track, puma_payload_mismatch, "
                    "puma_saturating) on MuJoCo under FADI with the coupled and the "
                    "decentralized nominal model, ABB, LADRC, PID and super-twisting at "
                    "their rules' gains, then each scenario under coupled FADI on MuJoCo and "
                    "on the analytic twin, and rewrite the generated blocks of --docs "
                    "(verdicts, tables, figure, numbers); parallel on the sweep engines. "
                    "Every loop of six joints compiles once (about 1-2 minutes each, cached "
                    "after). Needs matplotlib for the figure.")
    _study_arguments(ar, "docs/ARMS.md")

    tu = sub.add_parser(
        "tune", help="tune a controller's gains with Optuna: a stored study that resumes, "
                     "best.toml, a held-out check (docs/TUNING.md)",
        description="Search the controller's gains (its declared space: each gain around "
                    "the scenario's value, mostly a decade either side on a log scale, with "
                    "its constraints; FADI's eps as its ratio to eps1) for the lowest score, "
                    "Optuna's TPE sampler by default. "
                    "The study is stored in DIR/study.db (or --storage): the same command "
                    "again goes on from its stored trials, also after Ctrl-C, SIGTERM or a "
                    "kill (the trials in flight then run again). Writes DIR/best.toml (a "
                    "complete scenario: fadi-mj run DIR/best.toml), DIR/trials.csv (and "
                    "trials.parquet with pandas and pyarrow), DIR/tune.json, the figures "
                    "(history, importances, best run against the default; with "
                    "matplotlib) and DIR/recording.rrd (the best run against the default). "
                    "Needs pip install \"fadi-mj[tune]\".")
    tu.add_argument("scenario", help="built-in name or TOML file")
    tu.add_argument("--controller", metavar="KIND",
                    help="the controller.kind to tune (default: the scenario's): fadi, abb, "
                         "ladrc, pid, sta")
    tu.add_argument("--trials", type=int, default=50,
                    help="the budget: complete trials in the study, the scenario's own gains "
                         "the first (default: %(default)s)")
    tu.add_argument("--out", type=Path,
                    help="output folder, and the study's (default: runs/tune/<scenario>-"
                         "<controller>)")
    tu.add_argument("--sampler", choices=_tune_choices("SAMPLERS"), default="tpe",
                    help="Optuna's TPE (multivariate, seeded) or CMA-ES (default: "
                         "%(default)s)")
    tu.add_argument("--storage", metavar="URL",
                    help="a database shared by several tune processes, e.g. "
                         "sqlite:////data/study.db or postgresql://host/db (default: "
                         "sqlite:///DIR/study.db)")
    tu.add_argument("--space", action="append", default=[], metavar="KEY=LO:HI[:log]",
                    help="set one gain's range, its name as tune.json's space has it, e.g. "
                         "controller.k[0]=0.5:5:log (:lin for a linear scale; default the "
                         "gain's own; repeatable)")
    tu.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scenario value; a gain set here is fixed (repeatable)")
    tu.add_argument("--objective", default="rms", choices=_tune_choices("OBJECTIVES"),
                    help="the metric minimized: RMS error over [2 s, end], |e| at 1, 2, 5 s "
                         "or the end, the settling time [s] or the control energy "
                         "(default: %(default)s)")
    tu.add_argument("--robust", choices=("none", "mean", "worst"), default="none",
                    help="score the nominal run alone, or the mean or the worst over it and "
                         "--samples Monte Carlo draws of payload mass and disturbance "
                         "amplitude (default: %(default)s)")
    tu.add_argument("--samples", type=int, default=4,
                    help="Monte Carlo draws of a robust score (default: %(default)s)")
    tu.add_argument("--holdout", type=int, default=4,
                    help="draws the study never sees, on which the best and the default "
                         "gains are scored again (default: %(default)s; 0: none)")
    tu.add_argument("--seed", type=int, default=0,
                    help="the sampler's and the draws' seed (default: %(default)s)")
    tu.add_argument("--max-saturation", type=float, default=1.0, metavar="F",
                    help="add 100 per unit of the saturated fraction of the run above F "
                         "(default: %(default)s, none)")
    tu.add_argument("--chattering-weight", type=float, default=0.0, metavar="W",
                    help="add W x the chattering (total variation of the input per second, "
                         "V/s on the arms; W in the objective's unit per unit of it) to the "
                         "score (default: %(default)s)")
    tu.add_argument("--jobs", type=int, help="worker processes (default: every core; 1: "
                                             "in this process)")
    tu.add_argument("--batch", type=int, default=4,
                    help="trials asked and told together: a seeded study's trials depend on "
                         "its seed and batch, not on --jobs or the order runs finish "
                         "(default: %(default)s)")
    tu.add_argument("--engine", choices=("local", "dask"), default="local",
                    help="where the runs go (default: %(default)s)")
    tu.add_argument("--scheduler", help="dask: a running scheduler's address")
    tu.add_argument("--no-figures", action="store_true", help="no figures")
    tu.add_argument("--no-record", action="store_true", help="no recording.rrd")
    tu.add_argument("--no-progress", action="store_true", help="no progress bar")

    tg = sub.add_parser(
        "tuning", help="the tuning study: every controller tuned with the same budget on the "
                       "arm and on ex. 1, scored on held-out draws (docs/TUNING.md)",
        description="Tune FADI, ABB, LADRC, PID and super-twisting on the one-link arm "
                    "(MuJoCo, printed constants) and on ex. 1, each with the same budget "
                    "(100 trials in batches of 4), seed, objective (RMS error, the mean over "
                    "the nominal run and 2 Monte Carlo draws of payload mass and disturbance "
                    "amplitude), then score the default and the tuned gains on 4 draws no "
                    "study saw, and rewrite the generated blocks of --docs. Each study is "
                    "stored under --out: a stopped study goes on from its trials. Needs pip "
                    "install \"fadi-mj[tune,plots]\".")
    tg.add_argument("--docs", type=Path, default=Path("docs/TUNING.md"), metavar="FILE",
                    help="the document to rewrite (default: %(default)s)")
    tg.add_argument("--out", type=Path, default=Path("runs/tuning"),
                    help="the studies' folder (default: %(default)s; with --trials N "
                         "runs/tuning-N-trials)")
    tg.add_argument("--trials", type=int,
                    help="trials per study (a short check: prints, writes no document)")
    _engine_arguments(tg)

    sw = sub.add_parser(
        "sweep", help="run a grid or Monte Carlo sweep of a scenario in parallel processes "
                      "or on a Dask cluster",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run one scenario at many points in parallel worker processes (or as "
                    "tasks on a Dask cluster, --engine dask) and write "
                    "DIR/sweep.csv (and sweep.parquet where pyarrow is installed), "
                    "DIR/sweep.json, DIR/sweep.png (with matplotlib: pip install "
                    "\"fadi-mj[plots]\"; without it a warning says so) and DIR/sweep.rrd. "
                    "Grid axes are crossed; random axes are drawn --samples times from one "
                    "seeded generator and crossed with every grid point. A point that is "
                    "invalid, diverges or raises is a row with that status; an ok row's "
                    "tracking is 'held' if its rms_error (RMS of y - y_r over [2 s, end], in "
                    "the output's unit) is at most output.tracking_tolerance (default 0.1; "
                    "--set output.tracking_tolerance=TOL), else 'lost'. A point whose "
                    "worker is lost (killed, e.g. by the out-of-memory killer) is run again "
                    "on another, and is a failed row if that keeps happening.",
        epilog="examples:\n"
               "  fadi-mj sweep arm_as_printed --grid controller.eps=0.01,0.03,0.1 \\\n"
               "      --grid plant.constants.M0=0.2:0.8:7\n"
               "  fadi-mj sweep arm_dawson --range plant.constants.M0=0.2:1 --samples 50 "
               "--seed 1\n"
               "  fadi-mj sweep antiwindup            # a shipped sweep file (sweeps/)\n"
               "  fadi-mj sweep antiwindup --engine dask --scheduler tcp://host:8786\n\n"
               "KEY is any scenario key (fadi-mj keys), key[i] for one entry of a list "
               "(controller.k[0]),\nor 'scenario' for a grid over scenarios.\n\n"
               "exit codes: 0 the sweep ran (whatever each point's status); 2 bad input (a "
               "scheduler\nthat cannot be reached, or has no workers); 4 the Dask scheduler "
               "was lost mid-sweep;\n130 interrupted (SIGINT), 143 terminated (SIGTERM): in "
               "4, 130 and 143 the rows finished so\nfar are written.")
    sw.add_argument("target", help="scenario (built-in name or TOML) or sweep file (TOML with "
                                   "a [sweep] table, or the name of one in sweeps/)")
    sw.add_argument("--grid", action="append", default=[], metavar="KEY=VALUES",
                    help="grid axis: KEY=v1,v2,... or KEY=lo:hi:n (n values, ends included) "
                         "or KEY=lo:hi:n:log (repeatable; axes are crossed)")
    sw.add_argument("--range", dest="ranges", action="append", default=[], metavar="KEY=LO:HI",
                    help="random axis: uniform in [LO, HI] (integers for an integer key such as "
                         "noise.seed), KEY=LO:HI:log log-uniform (repeatable; needs --samples)")
    sw.add_argument("--samples", type=int, help="random draws over the --range axes")
    sw.add_argument("--seed", type=int, help="seed of the draws (default 0; same seed, same "
                                             "draws)")
    sw.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="fixed override for every point (repeatable)")
    sw.add_argument("--jobs", type=int, help="worker processes (default: every core this "
                                             "process may use); with --engine dask, those "
                                             "of the cluster started for the sweep")
    sw.add_argument("--engine", choices=("local", "dask"), default="local",
                    help="local: worker processes on this machine (default); dask: one task "
                         "per point on a dask.distributed cluster (pip install "
                         "\"fadi-mj[dask]\"): the scheduler at --scheduler, else at "
                         "$DASK_SCHEDULER_ADDRESS, else a local cluster of --jobs processes "
                         "started for the sweep and closed after it")
    sw.add_argument("--scheduler", metavar="ADDRESS",
                    help="--engine dask: address of a running Dask scheduler, e.g. "
                         "tcp://host:8786 (each worker needs fadi-mj installed); it must "
                         "answer within 10 s")
    sw.add_argument("--workers-timeout", type=float, metavar="SECONDS",
                    help="--scheduler: seconds the scheduler has to get its first worker "
                         "before the sweep gives up, exit 2 (default 60)")
    sw.add_argument("--keep-trajectories", action="store_true",
                    help="also write each point's trajectory.npz and summary.json to "
                         "DIR/points/<point>/ (written by the worker that ran it: on a "
                         "cluster DIR must be on a filesystem every worker shares)")
    sw.add_argument("--metric", help="comma list of metrics for the summary table and figure: "
                                     "rms_error, max_abs_error, abs_error_end, max_abs_u, "
                                     "max_abs_u_applied, saturated_fraction, t_end, "
                                     "wall_time_s (default: the sweep file's, or rms_error)")
    sw.add_argument("--out", type=Path, help="output folder (default: a new "
                                             "runs/<name>-sweep/<YYYYmmdd-HHMMSS>; latest "
                                             "beside it)")
    sw.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.add_argument("--no-record", action="store_true", help="do not write DIR/sweep.rrd")
    sw.add_argument("--timing", action="store_true",
                    help="also run the sweep on 1 worker first and report the parallel "
                         "speed-up (doubles the time); with --engine dask, on the local "
                         "engine with --jobs workers first, and report both wall times and "
                         "the overhead per point")
    _trust(sw)

    kp = sub.add_parser("keys", help="print the table of scenario keys (Markdown)")
    kp.add_argument("--update", type=Path, metavar="FILE",
                    help="rewrite the table between <!-- keys:start/end --> in FILE instead")
    return p


def _load(name: str, sets: list[str], trust: bool = False):
    from .scenario import ScenarioError, load

    try:
        return load(name, sets, trust_code=trust)
    except ScenarioError as exc:
        raise InputError(str(exc)) from None


_Progress = Progress  # the package's one bar (fadi_mj/progress.py)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return ", ".join(_fmt(e) for e in v)
    return str(v)


def print_summary(summary: dict[str, Any], unit_u: Any, unit_y: str) -> None:
    """The summary table printed at the end of a run (a multi-input run's errors are over
    every output, with each output's own below)."""
    if isinstance(unit_u, (list, tuple)):
        unit_u = "/".join(dict.fromkeys(unit_u))
    rows = [
        ("status", summary["status"], ""),
        ("bounded", summary["bounded"], ""),
        ("rms error over [2 s, end]", summary["rms_error"], unit_y),
    ]
    for k, v in summary["abs_error_at"].items():
        rows.append((f"|e| at t = {k}{'' if k == 'end' else ' s'}", v, unit_y))
    rows += [
        ("max |u| (raw)", summary["max_abs_u"], unit_u),
        ("max |u| applied", summary["max_abs_u_applied"], unit_u),
        ("saturated fraction", summary["saturated_fraction"], ""),
        ("observer rms error (t >= 1 s)", summary["observer_rms_error"], "per channel"),
        ("steps", summary["steps"], ""),
        ("wall time", summary["wall_time_s"], "s"),
    ]
    setup = summary.get("setup_time_s")
    if setup is not None:
        rows.append(("of it, compiling or loading the loop", setup, "s"))
    per = summary.get("per_output")
    if per:
        rows[3:3] = [("rms error per output", per["rms_error"], unit_y),
                     ("max |e| per output", per["max_abs_error"], unit_y)]
        rows.append(("saturated fraction per input", per["saturated_fraction"], ""))
    if summary["steps"]:
        stepping = summary["wall_time_s"] - (setup or 0.0)  # compile time is not stepping
        rows.append(("wall time per step", 1e6 * stepping / summary["steps"], "us"))
    w = max(len(r[0]) for r in rows)
    for name, val, unit in rows:
        print(f"  {name:<{w}}  {_fmt(val):>14} {unit}")


_HELD: list[Any] = []  # the output folders' locks this process holds (released by main)


def _output_folder(out: Path, overwrite: bool) -> Path:
    """``out`` if it may be written: absent, empty, or ``--overwrite`` given; locked for this
    run until :func:`main` returns (another run on it at once is refused, exit 2)."""
    from .runner import FolderLock, output_folder

    try:
        if out.exists() and not out.is_dir():
            raise InputError(f"--out {out}: exists and is not a folder")
        lock = FolderLock(out, flag="--out ").acquire()
    except BlockingIOError as exc:  # another run holds it
        raise InputError(str(exc)) from None
    except OSError as exc:  # under a file, a dangling link, too long, no permission
        raise InputError(f"--out {out}: cannot create or lock the folder: "
                         f"{exc.strerror or exc}") from None
    _HELD.append(lock)
    try:
        output_folder(out, overwrite, flag="--out ")
    except (FileExistsError, NotADirectoryError) as exc:
        raise InputError(str(exc)) from None
    if lock.clean():  # the folder is taken: only now its leftovers go
        _warn(f"removed {lock.removed} temporary file(s) left in {out} by an earlier run that "
              f"was killed")
    return out


def _folder_name(name: str) -> str:
    from .runner import folder_name

    return folder_name(name)


def _run_folder(out: Path | None, base: str, overwrite: bool) -> Path:
    """``--out`` (checked and locked, :func:`_output_folder`), or without it a new folder
    ``runs/<base>/<YYYYmmdd-HHMMSS>`` with ``runs/<base>/latest`` pointing at it: a run
    without ``--out`` never fails on, nor replaces, an earlier run's files."""
    if out is not None:
        return _output_folder(out, overwrite)
    from .runner import fresh_folder, point_latest

    parent = Path("runs") / base
    try:
        fresh = fresh_folder(parent)
    except OSError as exc:
        raise InputError(f"{parent}: cannot create a run folder there: "
                         f"{exc.strerror or exc}") from None
    fresh = _output_folder(fresh, False)
    lock = _HELD[-1]
    lock.created = True  # removed on release if nothing was written (a refused run)
    lock.on_release = point_latest  # latest names a folder that holds results
    return fresh


def _viewer(p: argparse.ArgumentParser, save: bool = False) -> None:
    """The live-viewer flags, after Rerun's ``script_add_args`` where they map."""
    from .live import DEFAULT_URL

    g = p.add_argument_group(
        "Rerun viewer (live streaming never blocks the run or its end)",
        "No --serve (a web server in this process would keep it from exiting): serve the\n"
        "finished file with rerun --serve-web DIR/recording.rrd, or start rerun --serve-web\n"
        "first and use --connect.")
    g.add_argument("--headless", action="store_true",
                   help="no viewer (the default; accepted as in Rerun's scripts)")
    g.add_argument("--spawn", action="store_true",
                   help="also stream the recording to a newly spawned Rerun viewer")
    g.add_argument("--connect", metavar="URL", nargs="?", const=DEFAULT_URL,
                   help=f"also stream the recording to a running viewer (default URL "
                        f"{DEFAULT_URL}); an absent viewer costs a warning")
    g.add_argument("--url", metavar="URL", help="the viewer's URL for --connect (as Rerun's "
                                                "--url)")
    if save:
        g.add_argument("--save", metavar="PATH", type=Path,
                       help="write the recording to PATH instead of DIR/recording.rrd (an "
                            "existing PATH only with --overwrite)")


def _live(args: argparse.Namespace) -> tuple[bool, str | None]:
    """(spawn, URL to connect to) of the viewer flags, the URL checked (bad input: exit 2)."""
    from .live import DEFAULT_URL, parse_url

    if args.headless and (args.spawn or args.connect or args.url):
        raise InputError("--headless: cannot be combined with --spawn, --connect or --url")
    url = args.url or args.connect
    if args.url and args.connect not in (None, DEFAULT_URL, args.url):
        raise InputError(f"--url {args.url} and --connect {args.connect}: give one URL")
    if url is not None:
        try:
            parse_url(url)
        except ValueError as exc:
            raise InputError(f"--{'url' if args.url else 'connect'}: {exc}") from None
    return bool(args.spawn), url


def _notice(text: str) -> None:
    print(f"fadi-mj: {text}", file=sys.stderr, flush=True)


def _warn(text: str) -> None:
    print(f"fadi-mj: warning: {text}", file=sys.stderr, flush=True)


def _check_save(save: Path, args: argparse.Namespace, source: str) -> None:
    """Refuse a ``--save`` that would destroy what it should not: an existing file without
    ``--overwrite``, a folder, the scenario file being run, or another of the run's own
    result files."""
    from .runner import RESULT_FILES

    if args.no_record:
        raise InputError("--save: cannot be combined with --no-record")
    if save.is_dir():
        raise InputError(f"--save {save}: is a folder, not a file")
    target = save.resolve()
    if source and Path(source).is_file() and Path(source).resolve() == target:
        raise InputError(f"--save {save}: is the scenario file being run")
    if (args.out is not None and target.parent == Path(args.out).resolve()
            and save.name in RESULT_FILES and save.name != "recording.rrd"):
        raise InputError(f"--save {save}: is the run's own {save.name}")
    if save.exists() and not args.overwrite:
        raise InputError(f"--save {save}: exists (use --overwrite to replace it)")


def _controller_words(sc: Any) -> str:
    """``fadi (measured)`` for ADI, the kind alone for another controller."""
    reading = getattr(sc.controller, "reading", None)
    return f"{sc.controller.kind} ({reading})" if reading else sc.controller.kind


def cmd_run(args: argparse.Namespace) -> int:
    sets = [*args.sets, *(f"{k}={v}" for k, v in shortcuts(args.controller, args.plant,
                                                                args.inversion).items())]
    spawn, url = _live(args)
    if args.video:
        if args.no_record:
            raise InputError("--video: the video goes into the recording: drop --no-record")
        sets.append("output.video=true")
    sc = _load(args.scenario, sets, args.trust_code)
    if sc.output.video:  # before the plant imports mujoco, which reads MUJOCO_GL once
        from .runner import video_problem

        problem = video_problem()
        if problem:
            raise InputError(problem)
    if args.save is not None:
        _check_save(args.save, args, sc.source)
    out = _run_folder(args.out, _folder_name(sc.name), args.overwrite)
    from .runner import run_to_files

    print(f"fadi-mj run: {sc.name} | plant {sc.plant.kind} | controller "
          f"{_controller_words(sc)} | horizon {sc.horizon:g} s, "
          f"dt {sc.dt:g} s", flush=True)
    from .simulation import OutputError

    prog = _Progress(not args.no_progress)
    try:
        with interrupting() as signals:
            out_info = run_to_files(sc, out, record=not args.no_record, spawn=spawn,
                                    connect=url, progress=prog, warn=_warn,
                                    recording_path=args.save, notify=_notice)
    except OutputError as exc:  # disk full, I/O error: no result set is left half-made
        raise InputError(f"cannot write {exc.path}: {exc.reason} (errno "
                         f"{errno.errorcode.get(exc.errno, exc.errno)}); no results written, "
                         f"temporaries removed") from None
    except ValueError as exc:  # the plant could not be built (model file, options)
        raise InputError(str(exc)) from None
    except KeyboardInterrupt:  # before the loop was set up: nothing was written
        prog.close()
        print(f"fadi-mj: interrupted ({STOP.last}) before the run started; nothing "
              f"written", file=sys.stderr)
        return exit_status()
    finally:
        prog.close()
    meta, summary = out_info["meta"], out_info["summary"]
    print_summary(summary, sc.nominal.system.input_unit, sc.nominal.system.state_units[0])
    print(f"  results: {out}/trajectory.npz, {out}/summary.json")
    info = out_info["recording"]
    if info:
        rrd = args.save or out / "recording.rrd"
        print(f"  recording: {rrd} ({info['bytes'] / 1e6:.1f} MB, written in "
              f"{info['write_time_s']:.2f} s); view with: rerun {rrd}")
        if "video" in info:
            v = info["video"]
            print(f"  video: {', '.join(v['files'])} ({v['frames']} frames at "
                  f"{v['fps']:.4g} fps, rendered and encoded in {v['render_time_s']:.1f} s)")
    status = meta["status"]
    if status == "diverged":
        print(f"fadi-mj: diverged: {meta['message']}", file=sys.stderr)
        return EXIT_DIVERGED
    if status == "failed":
        print(f"fadi-mj: {meta['message']} (traceback in {out}/summary.json); partial results "
              f"written", file=sys.stderr)
        return EXIT_FAILED
    if status == "interrupted":
        print(f"fadi-mj: {meta['message']} ({STOP.last}); partial results written",
              file=sys.stderr)
        return exit_status()
    late = signals.received
    if late is not None:  # it came once every step was computed: held till written
        print(f"fadi-mj: {late} arrived while the results were written; they were "
              f"finished first (every step written, status ok)", file=sys.stderr)
        return exit_status(late)
    return EXIT_OK


def _unit(unit: str) -> str:
    """`` rad`` after a number; nothing for a dimensionless one (``1``, ``-``)."""
    return "" if unit in ("", "1", "-") else f" {unit}"


def _said(received: str, what: str) -> int:
    """Say that signal ``received`` came while ``what`` was written (and waited for them:
    :class:`fadi_mj.signals.held_until_written`); the exit status."""
    print(f"fadi-mj: {received} arrived while {what} were written; they were finished "
          f"first", file=sys.stderr)
    return exit_status(received)


def cmd_list(args: argparse.Namespace) -> int:
    from .scenario import ScenarioError, builtin_names, load_raw

    items = []
    for name in builtin_names():
        try:
            desc = load_raw(name).get("description", "")
        except ScenarioError as exc:
            desc = f"(invalid: {exc})"
        items.append((name, desc))
    from .studies.sweep import SweepError, load_sweep, sweep_dir

    sweeps = []
    for path in sorted(sweep_dir().glob("*.toml")):
        try:
            sw = load_sweep(str(path))
            desc = sw.description if sw is not None else "(not a sweep file)"
        except SweepError as exc:
            desc = f"(invalid: {exc})"
        sweeps.append((path.stem, desc))
    if args.json:
        print(json.dumps({"scenarios": dict(items), "sweeps": dict(sweeps)}, indent=2))
        return EXIT_OK
    w = max((len(n) for n, _ in items + sweeps), default=0)
    for name, desc in items:
        print(f"{name:<{w}}  {desc}")
    if sweeps:
        print("\nsweeps (fadi-mj sweep NAME):")
        for name, desc in sweeps:
            print(f"{name:<{w}}  {desc}")
    return EXIT_OK


def cmd_validate(args: argparse.Namespace) -> int:
    from .scenario import ScenarioError, load

    bad = 0
    for f in args.files:
        try:
            sc = load(f, trust_code=args.trust_code)
            print(f"ok: {f} ({sc.name}: n = {sc.n}, {sc.controller.kind} on "
                  f"{sc.plant.kind}, {sc.horizon:g} s at dt = {sc.dt:g} s)")
        except ScenarioError as exc:
            print(f"fadi-mj: {exc}", file=sys.stderr)
            bad += 1
    return EXIT_INPUT if bad else EXIT_OK


def _with_unit(name: str, value: Any, unit: str | None) -> str:
    """``"J = 0.171159 [kg m^2]"``: a constant for ``show``, ``[-]`` when dimensionless, no
    brackets for one without a declared unit (a user's constant)."""
    text = f"{value:.6g}" if isinstance(value, float) else f"{value}"
    return f"{name} = {text}" + (f" [{unit}]" if unit else "")


def cmd_show(args: argparse.Namespace) -> int:
    sc = _load(args.scenario, args.sets, args.trust_code)
    sys.stdout.write(sc.toml())
    for side, model in (("the controller's model", sc.nominal), ("the true plant", sc.true)):
        text = ", ".join(_with_unit(k, v, model.units.get(k)) for k, v in model.used.items())
        sys.stdout.write(f"# constants used by {side}: {text}\n")
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    if args.steps < 100 or args.repeats < 1:
        raise InputError("--steps must be >= 100 and --repeats >= 1")
    from .studies.bench import format_table, run_bench

    bar = Progress(not args.no_progress, "bench ", unit="cases", delay=0.0)
    try:
        r = run_bench(args.steps, args.repeats, python_steps=max(100, args.steps // 10),
                      progress=lambda label, k, n: bar(k, n, f" ({label})"))
    finally:
        bar.close()
    print(json.dumps(r, indent=2) if args.json else format_table(r))
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    if not args.no_figures:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise InputError("report: the figures need matplotlib (pip install -e '.[plots]'), "
                             "or use --no-figures") from None
    if args.dpi < 10 or args.dpi > 2000:
        raise InputError(f"--dpi: expected 10..2000, got {args.dpi}")
    if not args.no_sampled:
        if args.no_figures:
            raise InputError("report: the sampled-data study draws figures; add --no-sampled "
                             "with --no-figures")
        _sampled_checks(args.sampled, None, "local", None)
    if args.tuning is not None:
        from .studies import tune as T
        from .studies import tuning_study as S

        if args.no_figures:
            raise InputError("report: the tuning study draws a figure; --tuning needs the "
                             "figures")
        try:
            T.require()
        except T.TuneError as exc:
            raise InputError(str(exc)) from None
        _check_docs(S._doc().check, args.tuning)
    from .studies.report import claims, write_report

    bar = Progress(not args.no_progress, unit="runs", delay=0.0)
    try:
        with interrupting():
            numbers = write_report(args.out, with_figures=not args.no_figures, fmt=args.format,
                                   dpi=args.dpi, progress=lambda label, k, n: bar(
                                       k, n, f" ({label})"))
    except KeyboardInterrupt:
        bar.close()
        print(f"fadi-mj: report interrupted ({STOP.last}); {args.out} not written",
              file=sys.stderr)
        return exit_status()
    bar.close()
    for claim, measured, verdict in claims(numbers):
        print(f"- {claim}\n    measured: {measured}\n    verdict: {verdict}")
    print(f"written: {args.out}" + ("" if args.no_figures else
                                     f" and {args.out.parent / 'figures'}/fig01-18."
                                     f"{args.format}"))
    if not args.no_sampled:
        code = _sampled_run(args.sampled, None, "local", None, not args.no_progress)
        if code != EXIT_OK or args.tuning is None:
            return code
    if args.tuning is None:
        return EXIT_OK
    return _tuning_run(args.tuning, Path("runs/tuning"), None, None, "local", None,
                       not args.no_progress)


def _check_docs(check: Any, doc: Path) -> None:
    """A document with generated blocks (``check(text, path)`` raises DocError where they
    are missing) or none yet (it is made new), and matplotlib there for its figures: else
    one line, exit 2."""
    from .studies.docblocks import DocError

    try:
        if doc.exists():
            check(doc.read_text(), doc)
    except OSError as exc:
        raise InputError(f"--docs: {doc}: {exc.strerror or exc}") from None
    except DocError as exc:
        raise InputError(str(exc)) from None
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise InputError("--docs: the figures need matplotlib (pip install -e "
                         "'.[plots]')") from None


def _sampled_checks(docs: Path | None, jobs: int | None, engine: str,
                    scheduler: str | None) -> None:
    """The sampled study's arguments, checked before anything runs."""
    from .studies.sampled_study import _doc

    _study_checks(_doc().check, docs, jobs, engine, scheduler)


def _study_checks(check: Any, docs: Path | None, jobs: int | None, engine: str,
                  scheduler: str | None) -> None:
    """A study's arguments (its document's blocks by ``check``), checked before anything
    runs."""
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    if scheduler is not None and engine != "dask":
        raise InputError("--scheduler needs --engine dask")
    if docs is not None:
        _check_docs(check, docs)


def _study_options(args: argparse.Namespace, check: Any) -> Path | None:
    """The document a study's command writes (None for a short ``--horizon`` check), its
    options checked (:func:`_study_checks`, Dask there where asked for)."""
    if args.horizon is not None and not args.horizon > 0:
        raise InputError(f"--horizon: must be > 0 s, got {args.horizon:g}")
    docs = None if args.horizon is not None else args.docs
    _study_checks(check, docs, args.jobs, args.engine, args.scheduler)
    if args.engine == "dask":
        from .studies.sweep import SweepError
        from .studies.sweep.dask import require

        try:
            require()
        except SweepError as exc:
            raise InputError(str(exc)) from None
    return docs


def _sampled_run(docs: Path | None, jobs: int | None, engine: str, scheduler: str | None,
                 progress: bool, horizon: float | None = None) -> int:
    from .studies import sampled_study as S

    n = len(S.tasks(horizon=horizon))
    print(f"fadi-mj sampled: {n} runs" + (f" -> {docs}" if docs else ""), flush=True)
    prog = SweepProgress(progress, "")
    try:
        with interrupting():
            res = S.run_study(jobs, engine, scheduler, prog, horizon)
    finally:
        prog.close()
    if res["interrupted"]:
        print(f"fadi-mj sampled: interrupted; {docs or 'nothing'} not rewritten",
              file=sys.stderr)
        return exit_status()
    return _study_written(S, res, docs)


def _study_written(S: Any, res: dict[str, Any], docs: Path | None) -> int:
    """A study's verdicts printed, and its document (``S.write_docs``) written where asked."""
    for q, m, v in S.claims(S.numbers(res)):
        print(f"- {q}\n    measured: {m}\n    verdict: {v}")
    if docs is not None:
        written = S.write_docs(docs, res)
        print(f"written: {written[0]} and {len(written) - 1} figure(s) in "
              f"{written[0].parent / 'figures'} ({res['wall_time_s']:.0f} s)")
    return EXIT_OK


def cmd_sampled(args: argparse.Namespace) -> int:
    from .studies.sampled_study import _doc

    docs = _study_options(args, _doc().check)
    return _sampled_run(docs, args.jobs, args.engine, args.scheduler, not args.no_progress,
                        args.horizon)


def _study_arguments(p: argparse.ArgumentParser, doc: str) -> None:
    """The options every study that rewrites a document takes (``sampled``, ``arms``)."""
    p.add_argument("--docs", type=Path, default=Path(doc), metavar="FILE",
                   help="the document to rewrite (default: %(default)s)")
    p.add_argument("--horizon", type=float,
                   help="every run's horizon [s] (a short check: prints, writes nothing)")
    _engine_arguments(p)


def _engine_arguments(p: argparse.ArgumentParser) -> None:
    """Where a study's runs go: ``--jobs``, ``--engine``, ``--scheduler``, and
    ``--no-progress``."""
    p.add_argument("--jobs", type=int, help="worker processes (default: every core)")
    p.add_argument("--engine", choices=("local", "dask"), default="local",
                   help="where the runs go (default: %(default)s)")
    p.add_argument("--scheduler", help="dask: a running scheduler's address")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def cmd_arms(args: argparse.Namespace) -> int:
    from .studies import arms_study as S

    docs = _study_options(args, S.D.check)
    n = len(S.tasks(horizon=args.horizon))
    print(f"fadi-mj arms: {n} runs, then {len(S.SCENARIOS)} scenarios on both plants"
          + (f" -> {docs}" if docs else ""), flush=True)
    prog = SweepProgress(not args.no_progress, "")
    try:
        with interrupting():
            res = S.run_study(args.jobs, args.engine, args.scheduler, prog, args.horizon)
    finally:
        prog.close()
    if res["interrupted"]:
        print(f"fadi-mj arms: interrupted; {docs or 'nothing'} not rewritten", file=sys.stderr)
        return exit_status()
    return _study_written(S, res, docs)


def _tuned(prog: Progress, call: Any, stopped: str) -> Any:
    """``call()`` with its bar closed after; a TuneError is bad input; an interrupt prints
    ``stopped`` (``{}``: the signal) and gives None (the studies keep their trials)."""
    from .studies import tune as T

    try:
        return call()
    except T.TuneError as exc:
        raise InputError(str(exc)) from None
    except KeyboardInterrupt:
        prog.close()
        print(stopped.format(STOP.last), file=sys.stderr)
        return None
    finally:
        prog.close()


def cmd_tune(args: argparse.Namespace) -> int:
    from .scenario import ScenarioError
    from .studies import tune as T

    obj = T.Objective(args.objective, args.robust, args.samples, args.seed,
                      args.max_saturation, args.chattering_weight)
    try:
        T.require()
        st = T.setup(args.scenario, args.controller, args.sets, args.space, obj, args.sampler)
    except (T.TuneError, ScenarioError) as exc:
        raise InputError(str(exc)) from None
    out = args.out or Path("runs") / "tune" / (f"{Path(args.scenario).stem}-"
                                              f"{st.sc.spec.controller.kind}")
    prog = Progress(not args.no_progress, "tune ", unit="trials", delay=0.0)

    def warn(msg: str) -> None:
        print(msg, file=sys.stderr)

    res = _tuned(prog, lambda: T.tune(
        args.scenario, args.controller, args.trials, out, sampler=args.sampler,
        storage=args.storage, space=args.space, sets=args.sets, objective=obj,
        holdout=args.holdout, jobs=args.jobs, engine=args.engine, batch=args.batch,
        scheduler=args.scheduler, progress=prog, figures=not args.no_figures,
        record=not args.no_record, warn=warn, notify=lambda line: print(line, flush=True)),
        "fadi-mj tune: interrupted ({}); the study keeps its trials: the same command goes "
        "on from them")
    if res is None:
        return exit_status()
    print(T.table(res, st))
    print(f"written: {', '.join(str(p) for p in res.files.values())}")
    return EXIT_OK


def _tuning_run(docs: Path | None, out: Path, trials: int | None, jobs: int | None,
                engine: str, scheduler: str | None, progress: bool) -> int:
    from .studies import tune as T
    from .studies import tuning_study as S

    if trials is not None and trials < 1:
        raise InputError(f"--trials: must be >= 1, got {trials}")
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    if scheduler is not None and engine != "dask":
        raise InputError("--scheduler needs --engine dask")
    try:
        T.require()
    except T.TuneError as exc:
        raise InputError(str(exc)) from None
    if docs is not None:
        _check_docs(S._doc().check, docs)
    n = trials or S.TRIALS
    if trials is not None and out == Path("runs/tuning"):  # a short check: its own studies
        out = Path(f"runs/tuning-{n}-trials")
    print(f"fadi-mj tuning: {len(S.CASES) * len(S.CONTROLLERS)} studies of {n} trials in "
          f"{out}" + (f" -> {docs}" if docs else ""), flush=True)
    prog = Progress(progress, "tuning ", unit="trials", delay=0.0)
    res = _tuned(prog, lambda: S.run_study(out, n, jobs, engine, scheduler, prog),
                 f"fadi-mj tuning: interrupted ({{}}); the studies in {out} keep their trials, "
                 f"{docs or 'nothing'} not rewritten")
    if res is None:
        return exit_status()
    return _study_written(S, res, docs)


def cmd_tuning(args: argparse.Namespace) -> int:
    docs = None if args.trials is not None else args.docs
    return _tuning_run(docs, args.out, args.trials, args.jobs, args.engine, args.scheduler,
                       not args.no_progress)


def cmd_keys(args: argparse.Namespace) -> int:
    from .scenario import schema_table

    if args.update is None:
        print(schema_table())
        return EXIT_OK
    try:
        text = args.update.read_text()
        head, rest = text.split("<!-- keys:start -->\n", 1)
        _, tail = rest.split("\n<!-- keys:end -->", 1)
    except (OSError, ValueError):
        raise InputError(f"--update {args.update}: no readable file with keys:start/end "
                         f"markers") from None
    from .outputs import atomic_write

    new = f"{head}<!-- keys:start -->\n{schema_table()}\n<!-- keys:end -->{tail}"
    try:  # whole or not at all: a full disk leaves the file as it was (N15)
        atomic_write(args.update, lambda fh: fh.write(new), mode="w")
    except OSError as exc:
        raise InputError(f"--update {args.update}: cannot write it: {exc.strerror or exc}; "
                         f"the file is unchanged") from None
    print(f"updated the key table in {args.update}")
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    from .studies.compare import compare, differences

    base = _load(args.scenario, args.sets, args.trust_code)
    spawn, url = _live(args)
    plants = ([p.strip() for p in args.plants.split(",") if p.strip()]
              if args.plants else None)
    ctrls = [c.strip() for c in args.controllers.split(",") if c.strip()]
    for flag, vals in (("--plants", plants), ("--controllers", ctrls)):
        if vals is not None and not vals:
            raise InputError(f"{flag}: empty")
    out = _run_folder(args.out, f"{_folder_name(base.name)}-compare", args.overwrite)
    try:
        cmp = compare(base, plants, ctrls, said=print)
    except ValueError as exc:
        raise InputError(f"--{exc}" if str(exc).startswith(("plants", "controllers"))
                         else str(exc)) from None
    result = cmp.to_json()
    out.mkdir(parents=True, exist_ok=True)
    from .outputs import atomic_write

    text = json.dumps(result, indent=2) + "\n"
    held = held_until_written()
    with held:
        atomic_write(out / "comparison.json", lambda fh: fh.write(text), mode="w")
        if args.no_record:
            (out / "recording.rrd").unlink(missing_ok=True)  # an older comparison's
        else:
            from .recording import write_recording
            from .runner import scene_of

            write_recording(cmp.runs, out / "recording.rrd", base.toml(),
                            diffs=differences(cmp), rate=base.output.record_rate, spawn=spawn,
                            connect=url, warn=_warn, name=f"{base.name} compare "
                            f"{time.strftime('%Y-%m-%d %H:%M:%S')}", scene=scene_of(base))
    keys = list(cmp.runs)
    w = max(len(k) for k in keys)
    system = base.nominal.system
    y_unit = system.state_units[0]
    u_unit = (system.input_unit if isinstance(system.input_unit, str)
              else ",".join(dict.fromkeys(system.input_unit)))
    print(f"  {'run':<{w}}  {'status':>9} {'rms error':>12} {'max|u| raw':>12} "
          f"{'saturated':>10}")
    print(f"  {'':<{w}}  {'':>9} {f'[{y_unit}]':>12} {f'[{u_unit}]':>12} "
          f"{'[fraction]':>10}")
    for k, s in cmp.summaries.items():
        print(f"  {k:<{w}}  {s['status']:>9} {_fmt(s['rms_error']):>12} "
              f"{_fmt(s['max_abs_u']):>12} {_fmt(s['saturated_fraction']):>10}")
    for pair, d in cmp.pairs.items():
        first = next(iter(d))
        du = max(v["max"] for k, v in d.items() if k == "u" or k.startswith("u_"))
        print(f"  {pair}: max |d {first}| = {d[first]['max']:.3g}"
              f"{_unit(system.state_units[0])}, max |d u| = {du:.3g}{_unit(u_unit)}"
              + ("" if "u" in d else " (over the inputs)"))
    if cmp.analysis.get("summary"):
        print(f"  {cmp.analysis['summary']}")
    print(f"  written: {out}/comparison.json" + ("" if args.no_record else
                                                  f", {out}/recording.rrd"))
    if held.received:
        return _said(held.received, "the comparison's files")
    return EXIT_OK


def _sweep_from_args(args: argparse.Namespace):
    from .studies.sweep import Sweep, SweepError, load_sweep, parse_grid, parse_range

    try:
        sweep = load_sweep(args.target)
        if sweep is None:
            from .scenario import ScenarioError, load_raw

            try:
                load_raw(args.target)
            except ScenarioError as exc:
                raise InputError(f"{exc}; nor is it a sweep file") from None
            sweep = Sweep(args.target, name=Path(args.target).stem)
        sweep.grid += [parse_grid(g) for g in args.grid]
        sweep.ranges += [parse_range(r) for r in args.ranges]
        if args.samples is not None:
            sweep.samples = args.samples
        if args.seed is not None:
            sweep.seed = args.seed
        sweep.sets += args.sets
        if args.metric:
            sweep.metrics = [m.strip() for m in args.metric.split(",")]
        sweep.trust_code = args.trust_code
        sweep.check()
    except SweepError as exc:
        raise InputError(str(exc)) from None
    return sweep


def cmd_sweep(args: argparse.Namespace) -> int:
    from .studies.sweep import (
        SweepError,
        clear_points,
        default_jobs,
        run_sweep,
        summary_lines,
        write_sweep_files,
    )

    sweep = _sweep_from_args(args)
    jobs = args.jobs if args.jobs is not None else default_jobs()
    if jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    dask = args.engine == "dask"
    address = None
    if dask:
        from .studies.sweep.dask import require, scheduler_address

        try:
            require()
            address = scheduler_address(args.scheduler)
        except SweepError as exc:
            raise InputError(str(exc)) from None
    elif args.scheduler is not None:
        raise InputError("--scheduler needs --engine dask")
    if args.workers_timeout is not None:
        if address is None:  # only a scheduler of its own has to wait for workers
            raise InputError("--workers-timeout needs a scheduler (--engine dask --scheduler "
                             "ADDRESS, or $DASK_SCHEDULER_ADDRESS)")
        if not args.workers_timeout > 0:
            raise InputError(f"--workers-timeout must be > 0 s, got {args.workers_timeout:g}")
    if args.timing and jobs < 2 and not dask:
        raise InputError("--timing compares 1 worker with --jobs J: needs J >= 2 (this "
                         "machine gives " + str(default_jobs()) + " cores)")
    name = sweep.name or Path(sweep.scenario).stem
    out = _run_folder(args.out, f"{_folder_name(name)}-sweep", args.overwrite)
    keep = out if args.keep_trajectories else None
    clear_points(out)
    n_pts = len(sweep.points())
    shape = " x ".join(str(len(a.values)) for a in sweep.grid) or "1"
    draws = f" x {sweep.samples} draws, seed {sweep.seed}" if sweep.ranges else ""
    where = (f"dask scheduler {address}" if address else f"dask, {jobs} local workers"
             if dask else f"{min(jobs, n_pts)} workers")  # no more workers than points
    timing: dict[str, Any] = {}
    try:
        print(f"fadi-mj sweep: {name} | {n_pts} points ({shape} grid{draws}) | {where}",
              flush=True)
        if args.timing:  # the baseline: 1 worker, or the local engine for --engine dask
            base_jobs = jobs if dask else 1
            label = f"local, {jobs} workers: " if dask else "1 worker: "
            prog = SweepProgress(not args.no_progress, label)
            try:
                with interrupting():
                    base = run_sweep(sweep, base_jobs, prog, keep_trajectories=keep)
            finally:
                prog.close()
            if base.interrupted:
                print(f"fadi-mj: interrupted during the {label[:-2]} timing run",
                      file=sys.stderr)
                return exit_status()
        prog = SweepProgress(not args.no_progress, "dask: " if args.timing and dask else "")
        try:
            with interrupting():
                res = run_sweep(sweep, jobs, prog, engine=args.engine, scheduler=address,
                                keep_trajectories=keep, workers_timeout=args.workers_timeout)
        finally:
            prog.close()
    except SweepError as exc:
        raise InputError(str(exc)) from None
    except KeyboardInterrupt:  # between the header and the engine: no point has run
        from .studies.sweep import SweepResult, columns

        res = SweepResult([], columns([], sweep.keys()), jobs, 0.0, True, args.engine, [])
        timing = {}
        args.timing = False
    if args.timing and dask:
        timing.update({
            "engine": "dask", f"wall_local_{jobs}_workers_s": base.wall_time_s,
            "wall_dask_s": res.wall_time_s, "dask_workers": res.jobs,
            "dask_over_local": res.wall_time_s / base.wall_time_s,
            "overhead_per_point_s": (res.wall_time_s - base.wall_time_s) / max(n_pts, 1),
            "rows_identical": _same_rows(base.rows, res.rows),
        })
    elif args.timing:
        timing.update({
            "wall_1_worker_s": base.wall_time_s,
            f"wall_{jobs}_workers_s": res.wall_time_s, "jobs": jobs,
            "speedup": base.wall_time_s / res.wall_time_s,
            "efficiency": base.wall_time_s / res.wall_time_s / jobs,
            "rows_identical": _same_rows(base.rows, res.rows),
        })
    held = held_until_written()
    with held:
        files = write_sweep_files(res, sweep, out, name, address, keep, timing, n_pts,
                                  record=not args.no_record, warn=_warn)
    for line in summary_lines(res, sweep):
        print(f"  {line}")
    counts = res.counts_text() or "none finished"
    print(f"  {len(res.rows)}/{n_pts} points ({counts}) in {res.wall_time_s:.1f} s on "
          f"{res.jobs} {'dask ' if dask else ''}workers")
    if timing and dask:
        print(f"  timing: local engine {jobs} workers {base.wall_time_s:.2f} s, dask "
              f"{res.jobs} workers {res.wall_time_s:.2f} s: {timing['dask_over_local']:.3f}x "
              f"({1e3 * timing['overhead_per_point_s']:+.1f} ms per point); rows identical: "
              f"{'yes' if timing['rows_identical'] else 'NO'}")
    elif timing:
        print(f"  timing: 1 worker {timing['wall_1_worker_s']:.2f} s, {jobs} workers "
              f"{res.wall_time_s:.2f} s: speed-up {timing['speedup']:.2f}x (efficiency "
              f"{100 * timing['efficiency']:.0f} %); rows identical: "
              f"{'yes' if timing['rows_identical'] else 'NO'}")
    print("  written: " + ", ".join(str(f) for f in files))
    for ev in res.lost[:10]:
        print(f"fadi-mj: worker {ev['worker']} was lost ({ev['cause']}) while running point "
              f"{ev['point']}: " + ("run again on another worker" if ev["rerun"] else
                                     "a failed row"), file=sys.stderr)
    if len(res.lost) > 10:
        print(f"fadi-mj: ... and {len(res.lost) - 10} more lost workers (sweep.json, "
              f"lost_workers)", file=sys.stderr)
    if res.interrupted:
        print(f"fadi-mj: interrupted ({STOP.last}): {len(res.rows)} of {n_pts} points "
              f"written", file=sys.stderr)
        return exit_status()
    if held.received:
        return _said(held.received, "the sweep's files")
    if res.stopped:
        print(f"fadi-mj: {res.stopped}: the {len(res.rows)} rows finished are written",
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _same_rows(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> bool:
    """Rows equal but for the wall times (which differ from run to run) and tracebacks."""
    def strip(r: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in r.items() if k not in ("wall_time_s", "traceback")}

    return [strip(r) for r in a] == [strip(r) for r in b]


#: Failures of the environment (disk, device, permissions), not of the program: an OSError
#: with one of these is one line and exit 2 instead of a traceback.
_ENVIRONMENT_ERRORS = {errno.ENOSPC, errno.EIO, errno.EDQUOT, errno.EROFS, errno.EACCES,
                       errno.EPERM, errno.EFBIG}


def _drop_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's last flush of what is left in its
    buffer (to a closed pipe or a full device) does not fail again at exit."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # no real stdout (a test's capture)
        pass


class _StdoutError(OSError):
    """Standard output could not be written (closed pipe, full device)."""


class _GuardedStdout:
    """sys.stdout while a command runs: its write errors become :class:`_StdoutError`, so
    they are told apart from those of the result files."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise _StdoutError(exc.errno, exc.strerror) from None

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            raise _StdoutError(exc.errno, exc.strerror) from None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _handled_interrupt() -> None:
    """Tell CPython that no KeyboardInterrupt went unhandled.

    CPython 3.11 marks a KeyboardInterrupt raised inside code run by ``exec`` of a string (as
    ``dataclasses`` does while a module is imported) as unhandled even when the program
    catches it, and then ends the process by SIGINT (exit status -2) instead of the code
    :func:`main` returns. The interrupts are handled here, so the mark is cleared.
    """
    try:
        import ctypes

        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except (AttributeError, ValueError, OSError):  # another interpreter or version: no mark
        pass


def cmd_benchmark(args: argparse.Namespace) -> int:
    from .studies import benchmark as B

    fams = B.FAMILIES
    if args.families:
        names = [f.strip() for f in args.families.split(",") if f.strip()]
        known = {f.name: f for f in B.FAMILIES}
        bad = [n for n in names if n not in known]
        if bad or not names:
            raise InputError(f"--families: {', '.join(bad) or 'empty'}: choose from "
                             f"{', '.join(known)}")
        fams = tuple(known[n] for n in names)
    ctrls = B.CONTROLLERS
    if args.controllers:
        ctrls = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
        bad = [c for c in ctrls if c not in B.CONTROLLERS]
        if bad or not ctrls:
            raise InputError(f"--controllers: {', '.join(bad) or 'empty'}: choose from "
                             f"{', '.join(B.CONTROLLERS)}")
    if args.samples < 0:
        raise InputError(f"--samples: must be >= 0, got {args.samples}")
    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {args.jobs}")
    if args.horizon is not None and not args.horizon > 0:
        raise InputError(f"--horizon: must be > 0 s, got {args.horizon:g}")
    if args.scheduler is not None and args.engine != "dask":
        raise InputError("--scheduler needs --engine dask")
    if args.engine == "dask":
        from .studies.sweep import SweepError
        from .studies.sweep.dask import require

        try:
            require()
        except SweepError as exc:
            raise InputError(str(exc)) from None
    if args.docs is not None:
        from .studies.benchmark_doc import check_document

        partial = [f for f, v in (("--families", args.families), ("--controllers",
                                  args.controllers), ("--horizon", args.horizon)) if v]
        if partial:
            raise InputError(f"--docs: the document holds the whole benchmark; drop "
                             f"{', '.join(partial)}")
        if args.no_figures:
            raise InputError("--docs: the document shows the figures; drop --no-figures")
        _check_docs(check_document, args.docs)
    out = _run_folder(args.out, "benchmark", args.overwrite)
    n = len(B.tasks(fams, ctrls, args.samples, args.seed, args.horizon))
    print(f"fadi-mj benchmark: {len(fams)} families x {len(ctrls)} controllers, "
          f"{args.samples} Monte Carlo samples: {n} runs -> {out}", flush=True)
    prog = SweepProgress(not args.no_progress, "")
    try:
        with interrupting():
            res = B.run_benchmark(out, args.samples, args.seed, args.jobs, args.engine,
                                  args.scheduler, fams, ctrls, args.horizon, progress=prog,
                                  figures=not args.no_figures, record=not args.no_record)
    finally:
        prog.close()
    print(f"  {'family':<20} {'plant':<8} {'controller':<10} {'RMS error':>11} "
          f"{'MC worst':>11} {'saturated':>9}")
    for line in res["table"]:
        rms = line.get("rms_error")
        worst = line.get("mc_worst_rms")
        print(f"  {line['family']:<20} {line['plant']:<8} {line['controller']:<10} "
              f"{line['status'] if line.get('status') != 'ok' else _num(rms):>11} "
              f"{_num(worst):>11} {_num(line.get('saturated_fraction')):>9}")
    print(f"  written in {res['wall_time_s']:.0f} s: " + ", ".join(
        Path(f).name for f in res["files"]))
    if res["interrupted"]:
        if args.docs is not None:
            print(f"fadi-mj benchmark: interrupted; {args.docs} not rewritten", file=sys.stderr)
        return exit_status()
    if args.docs is not None:
        from .studies.benchmark_doc import claims, numbers, write_docs

        written = write_docs(args.docs, res)
        for q, m, v in claims(numbers(res)):
            print(f"- {q}\n    measured: {m}\n    verdict: {v}")
        print(f"written: {written[0]} and {len(written) - 1} figures in "
              f"{written[0].parent / 'figures'}")
    return EXIT_OK


def _num(v: Any) -> str:
    """A table cell: a number in 3 digits, ``-`` for none."""
    if v is None:
        return "-"
    return "inf" if v == float("inf") else f"{v:.3g}"


COMMANDS = {"bench": cmd_bench, "benchmark": cmd_benchmark, "compare": cmd_compare,
            "report": cmd_report, "sampled": cmd_sampled, "run": cmd_run, "sweep": cmd_sweep,
            "tune": cmd_tune, "tuning": cmd_tuning, "arms": cmd_arms,
            "list": cmd_list,
            "validate": cmd_validate, "show": cmd_show, "keys": cmd_keys}


def _attach_set_values(argv: list[str]) -> list[str]:
    """``--set V`` as ``--set=V``: argparse takes a separate value that starts with ``-``
    (``--set -1e5``, a missing ``KEY=``) for an option and stops with its usage, where
    the value's own check gives the one-line error every other bad ``--set`` gets."""
    out: list[str] = []
    it = iter(argv)
    for a in it:
        if a == "--":  # everything after it is positional
            out += [a, *it]
            break
        nxt = next(it, None) if a == "--set" else None
        out.append(a if nxt is None else f"--set={nxt}")
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fadi-mj``; returns the exit code."""
    parser = _parser()
    try:
        args = parser.parse_args(_attach_set_values(sys.argv[1:] if argv is None else argv))
    except OSError as err:  # --help or --version to a closed or full stdout (_Parser)
        _drop_stdout()
        if err.errno == errno.EPIPE:
            return EXIT_PIPE
        print(f"fadi-mj: cannot write to standard output: {err.strerror}", file=sys.stderr)
        return EXIT_INPUT
    if args.command is None:
        parser.print_help()
        return EXIT_INPUT
    STOP.last = "SIGINT"
    stdout = sys.stdout
    sys.stdout = _GuardedStdout(stdout)
    try:
        try:
            # SIGTERM too, from the start: a signal before a run's own handling (loading
            # the scenario, compiled code) is an interrupt (130/143), not a death by signal
            with interrupting():
                code = COMMANDS[args.command](args)
                sys.stdout.flush()  # a full or closed stdout fails here, not at exit
                return code
        finally:
            while _HELD:
                _HELD.pop().release()
            _handled_interrupt()
            sys.stdout = stdout
    except InputError as exc:
        print(f"fadi-mj: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"fadi-mj: interrupted ({STOP.last}); nothing written", file=sys.stderr)
        return exit_status()
    except _StdoutError as exc:
        _drop_stdout()
        if exc.errno == errno.EPIPE:  # closed by its reader (| head): stop quietly, as cat
            return EXIT_PIPE
        print(f"fadi-mj: cannot write to standard output: {exc.strerror}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
        if exc.errno not in _ENVIRONMENT_ERRORS:
            raise
        print(f"fadi-mj: cannot write {exc.filename or 'the results'}: "
              f"{exc.strerror or exc}", file=sys.stderr)
        return EXIT_INPUT
    except Exception:  # a bug: say so, with the traceback a report needs
        import traceback

        traceback.print_exc()
        print("fadi-mj: internal error (a bug; please report it with the traceback above)",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
