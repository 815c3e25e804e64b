"""``fadi-mj tune`` with Optuna (the [tune] extra): a stored study that goes on after a stop,
best.toml that scores as its trial did, the held-out check, and bad input refused before the
study is touched (docs/TUNING.md)."""

from __future__ import annotations

import hashlib
import json

import pytest

pytestmark = pytest.mark.extras
optuna = pytest.importorskip("optuna", reason='the tune extra is not installed: pip install '
                                              '"fadi-mj[tune]"')

from fadi_mj import cli  # noqa: E402
from fadi_mj.studies import tune as T  # noqa: E402
from fadi_mj.studies.sweep import run_point  # noqa: E402

ARM = "arm_as_printed"
#: 3 s of the arm on the analytic plant: a run of 0.1 s, scored over [2 s, 3 s]
SETS = ["horizon=3.0", 'plant.kind="analytic"']


def _tune(out, trials, **kw):
    kw.setdefault("sets", SETS)
    kw.setdefault("jobs", 1)
    kw.setdefault("holdout", 0)
    return T.tune(ARM, None, trials, out, figures=False, record=False, **kw)


def _trials(out):
    st = optuna.load_study(study_name=f"{ARM}:fadi", storage=f"sqlite:///{out}/study.db")
    return st.get_trials(deepcopy=False)


def test_a_tune_goes_on_from_its_stored_trials_and_best_toml_scores_as_its_trial(tmp_path):
    out = tmp_path / "t"
    first = _tune(out, 3, batch=2)
    assert first.trials == 3 and first.default_score == first.summary["default"]["score"]
    before = [(t.number, t.params, t.value) for t in _trials(out)]
    # trial 0 is the scenario's own gains (the paper's)
    assert before[0][1] == T.setup(ARM, None, SETS).space.defaults()
    again = _tune(out, 5, batch=2)
    after = [(t.number, t.params, t.value) for t in _trials(out)]
    assert again.trials == 5 and after[:3] == before  # the stored trials stay as they were
    # best.toml is a complete scenario that scores as the best trial's nominal run, bit for
    # bit
    assert cli.main(["run", str(out / "best.toml"), "--out", str(tmp_path / "b"),
                     "--no-record", "--no-progress"]) in (0, 3)
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    best = [t for t in _trials(out) if t.number == again.summary["best"]["number"]][0]
    assert s["rms_error"] == best.user_attrs["rms_error"]
    row = run_point({"scenario": str(out / "best.toml"), "sets": [], "point": 0, "sample": 0,
                     "values": {}})
    assert T.Objective().run_score(row, 3.0) == again.best_nominal_score


def test_an_interrupted_tune_runs_its_unfinished_trials_again(tmp_path, monkeypatch):
    from fadi_mj.studies import sweep

    calls = {"n": 0}
    real = sweep.run_point

    def stop_at_the_fourth(task):
        calls["n"] += 1
        if calls["n"] == 4:  # inside the second batch: trials 2 and 3 are in flight
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(sweep, "run_point", stop_at_the_fourth)
    with pytest.raises(KeyboardInterrupt):
        _tune(tmp_path, 6, batch=2)
    TS = optuna.trial.TrialState
    states = [t.state for t in _trials(tmp_path)]
    assert states[:2] == [TS.COMPLETE, TS.COMPLETE] and states[2:4] == [TS.FAIL, TS.FAIL]
    assert states[4:] == [TS.WAITING, TS.WAITING]  # their gains, queued again
    monkeypatch.setattr(sweep, "run_point", real)
    res = _tune(tmp_path, 6, batch=2)
    trials = _trials(tmp_path)
    retried = {t.user_attrs.get("retry_of"): t for t in trials if "retry_of" in t.user_attrs}
    assert res.trials == 6 and sorted(retried) == [2, 3]
    for n, t in retried.items():
        assert t.state == TS.COMPLETE and t.params == trials[n].params


def test_the_trials_depend_on_the_seed_and_batch_not_on_the_workers(tmp_path):
    one = _tune(tmp_path / "a", 4, jobs=1, batch=2)
    two = _tune(tmp_path / "b", 4, jobs=2, batch=2)
    assert one.summary["history"] == two.summary["history"]


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("args,words", [
    (["--trials", "0"], "--trials: must be >= 1, got 0"),
    (["--space", "controller.nope=1:2"], "--space controller.nope: not a gain of this "
                                         "controller's space"),
    (["--space", "controller.eps=0.1:0.01"], "--space controller.eps: LO must be < HI"),
    (["--space", "controller.eps=-1:1:log"], "a log scale needs LO > 0"),
    (["--storage", "nosuchdb://x"], "--storage nosuchdb://x: cannot be opened"),
    (["--storage", "sqlite:////no/such/folder/s.db"], "--storage sqlite:////no/such/folder/"
                                                      "s.db: cannot be opened"),
    (["--robust", "mean"], "its study 'arm_as_printed:fadi' was made for robust = 'none', "
                           "not 'mean': use another --out or --storage"),
    (["--sampler", "cmaes"], "was made for sampler = 'tpe', not 'cmaes'"),
    (["--seed", "-1"], "--seed: must be within 0 .. 2^32 - 1, got -1"),
    (["--set", "horizon=1.0"], "--objective rms: needs a horizon of at least 2 s"),
    (["--controller", "ladrc"], "not 'arm_as_printed:ladrc': use another --out"),
    (["--controller", "ladrc", "--storage", "{db}"], "--out {out}: holds the results of the "
                                                     "study 'arm_as_printed:fadi', not "
                                                     "'arm_as_printed:ladrc'"),
    (["--engine", "dask", "--scheduler", "tcp://127.0.0.1:9"], "tcp://127.0.0.1:9"),
])
def test_bad_input_is_one_line_and_leaves_the_study_as_it_was(tmp_path, capsys, args, words):
    out = tmp_path / "t"
    _tune(out, 1)
    db = out / "study.db"
    before = _digest(db)
    args = [a.replace("{db}", f"sqlite:///{db}") for a in args]
    code = cli.main(["tune", ARM, "--out", str(out), "--no-progress", "--jobs", "1",
                     *[a for s in SETS for a in ("--set", s)], *args,
                     *(["--trials", "2"] if "--trials" not in args else [])])
    err = capsys.readouterr().err
    words = words.replace("{out}", str(out))
    assert code == 2 and err.count("\n") == 1 and words in err, err
    assert _digest(db) == before


def test_a_folder_holds_one_study(tmp_path):
    # a stopped FADI tune (its study.db, no tune.json yet): LADRC's is refused there
    _tune(tmp_path, 1)
    (tmp_path / "tune.json").unlink()
    before = _digest(tmp_path / "study.db")
    with pytest.raises(T.TuneError, match=f"--out {tmp_path}: its study.db holds the study "
                                          f"'arm_as_printed:fadi', not 'arm_as_printed:ladrc'"):
        T.tune(ARM, "ladrc", 1, tmp_path, sets=SETS, jobs=1, holdout=0, figures=False,
               record=False)
    assert _digest(tmp_path / "study.db") == before


def test_tunes_of_two_controllers_share_one_storage_each_in_its_own_folder(tmp_path):
    db = f"sqlite:///{tmp_path}/shared.db"
    _tune(tmp_path / "fadi", 2, storage=db)
    res = T.tune(ARM, "ladrc", 2, tmp_path / "ladrc", storage=db, sets=SETS, jobs=1,
                 holdout=0, figures=False, record=False)
    names = {s.study_name for s in optuna.get_all_study_summaries(db)}
    assert names == {f"{ARM}:fadi", f"{ARM}:ladrc"} and res.trials == 2


def test_the_runs_go_to_a_dask_cluster_too(tmp_path):
    pytest.importorskip("distributed", reason='pip install "fadi-mj[dask]"')
    a = _tune(tmp_path / "a", 2, batch=2)
    b = _tune(tmp_path / "b", 2, batch=2, engine="dask", jobs=1)
    assert a.summary["history"] == b.summary["history"]


def test_the_folders_own_study_takes_over_every_running_trial(tmp_path):
    # a trial left running by a tune in this folder, whatever its owner says (another host's
    # name after a container restart, a pid used again): the folder is locked, so it is a
    # stopped tune's, run again
    from optuna.distributions import FloatDistribution

    _tune(tmp_path, 1)
    study = optuna.load_study(study_name=f"{ARM}:fadi", storage=f"sqlite:///{tmp_path}/study.db")
    space = T.setup(ARM, None, SETS).space
    trial = study.ask({d.name: FloatDistribution(d.lo, d.hi, log=d.log) for d in space.dims})
    trial.set_user_attr("owner", "a-host-that-is-gone:1")
    _tune(tmp_path, 3)
    TS = optuna.trial.TrialState
    trials = _trials(tmp_path)
    assert trials[trial.number].state == TS.FAIL
    again = [t for t in trials if t.user_attrs.get("retry_of") == trial.number]
    assert len(again) == 1 and again[0].state == TS.COMPLETE
    assert again[0].params == trials[trial.number].params
