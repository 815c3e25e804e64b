"""docs/TUNING.md is current: its tables and verdicts are what its embedded numbers say, the
study covers every case and controller with the same budget, and (with the [tune] extra) one
of its studies run again gives its numbers bit for bit."""

from __future__ import annotations

import re

import pytest

from fadi_mj.studies import tune as T
from fadi_mj.studies import tuning_study as S
from tests.conftest import ROOT

DOC = ROOT / "docs" / "TUNING.md"


@pytest.fixture(scope="module")
def committed():
    return S.read_numbers(DOC)


def test_every_generated_block_is_its_numbers(committed):
    text = DOC.read_text()
    S.check_document(DOC)
    D = S._doc()
    figures = re.findall(r"\]\((figures/tuning_\w+\.png)\)", D.text(text, "figures"))
    assert figures == ["figures/tuning_history.png"]
    assert D.fill(text, S.blocks(committed, figures)) == text
    assert (DOC.parent / figures[0]).stat().st_size > 10_000  # a drawn figure, not a stub


def test_every_controller_got_the_same_budget_and_draws(committed):
    st = committed["settings"]
    assert (st["trials"], st["samples"], st["holdout"], st["seed"], st["batch"]) == (
        S.TRIALS, S.SAMPLES, S.HOLDOUT, S.SEED, S.BATCH)
    assert [tuple(d) for d in st["draws"]] == S.OBJECTIVE.draws()
    assert [tuple(d) for d in st["holdout_draws"]] == S.OBJECTIVE.holdout(S.HOLDOUT)
    got = {(r["case"], r["controller"]) for r in committed["rows"]}
    assert got == {(c.name, k) for c in S.CASES for k in S.CONTROLLERS}
    for r in committed["rows"]:
        # the budget spent: every study has its trials, the scenario's own gains the first
        assert r["trials"] == S.TRIALS and len(r["history"]) == S.TRIALS
        assert r["default"]["number"] == 0 and r["history"][0][0] == 0
        assert r["best"]["score"] == min(v for _, v in r["history"])
        assert len(r["holdout"]["best"]["scores"]) == S.HOLDOUT


@pytest.mark.extras
@pytest.mark.slow  # one study of 100 trials: about 2 minutes on 2 cores
def test_a_study_run_again_gives_its_numbers(tmp_path, committed):
    # the trials of a seeded study depend on its seed and batch only (not on the workers),
    # and every run is deterministic: ex. 1's ABB study again, bit for bit
    pytest.importorskip("optuna", reason='pip install "fadi-mj[tune]"')
    fresh = S.run_study(tmp_path, cases=[c for c in S.CASES if c.name == "ex1"],
                        controllers=["abb"])
    row = [r for r in committed["rows"] if (r["case"], r["controller"]) == ("ex1", "abb")][0]
    again = S.numbers(fresh)["rows"][0]
    assert again["history"] == row["history"] and again["holdout"] == row["holdout"]
    assert again["best"] == row["best"]


@pytest.mark.extras
@pytest.mark.parametrize("args,words", [
    (["--docs", "{tmp}/empty.md"], "--docs: {tmp}/empty.md must hold <!-- tuning:measured -->"),
    (["--jobs", "0"], "--jobs must be >= 1, got 0"),
    (["--trials", "0"], "--trials: must be >= 1, got 0"),
    (["--scheduler", "tcp://x:1"], "--scheduler needs --engine dask"),
])
def test_bad_tuning_study_input_is_one_line(capsys, tmp_path, args, words):
    pytest.importorskip("optuna", reason='pip install "fadi-mj[tune]"')
    from fadi_mj import cli

    (tmp_path / "empty.md").write_text("no blocks\n")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    assert cli.main(["tuning", "--out", str(tmp_path / "runs"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words.replace("{tmp}", str(tmp_path)) in err, err
    assert (tmp_path / "empty.md").read_text() == "no blocks\n"
    assert not (tmp_path / "runs").exists()


def test_the_verdicts_follow_the_numbers(committed):
    # the claims are computed: where both gains track on every held-out draw (scores below
    # the lost arm's penalty, plain RMS errors), FADI's gain is the ratio of the two
    # held-out means; else the verdict counts the draws each loses
    for case in S.CASES:
        r = [r for r in committed["rows"] if (r["case"], r["controller"]) == (case.name,
                                                                              "fadi")][0]
        hd, hb = r["holdout"]["default"]["scores"], r["holdout"]["best"]["scores"]
        (q, m, v), = [c for c in S.claims(committed) if c[0].startswith(case.title)
                      and "bought FADI" in c[0]]
        lost_d = sum(x >= T.PENALTY_LOST for x in hd)
        lost_b = sum(x >= T.PENALTY_LOST for x in hb)
        if lost_d == lost_b == 0:
            assert v == f"{(sum(hd) / len(hd)) / (sum(hb) / len(hb)):.3g}x lower mean RMS error"
        else:
            assert f"on {lost_d} of {len(hd)} held-out draws, the tuned gains on {lost_b}" in v
    assert T.PENALTY_LOST == committed["settings"]["penalties"]["lost"]


@pytest.mark.extras
def test_a_new_document_and_its_figures_folder_are_made(tmp_path, committed):
    # an installed package's run in a folder without docs/: the document from a skeleton of
    # its blocks, the figure in a new figures/ beside it, the blocks those of the numbers
    pytest.importorskip("matplotlib", reason='pip install "fadi-mj[plots]"')
    run = committed["run"]
    result = {"rows": committed["rows"], "settings": committed["settings"],
              "wall_time_s": run["wall_time_s"], "jobs": run["jobs"], "engine": run["engine"]}
    doc = tmp_path / "docs" / "TUNING.md"
    written = S.write_docs(doc, result)
    assert written == [doc, tmp_path / "docs" / "figures" / "tuning_history.png"]
    assert written[1].stat().st_size > 10_000
    assert S.read_numbers(doc)["rows"] == committed["rows"]
