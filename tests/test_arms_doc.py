"""docs/ARMS.md is current: its tables, verdicts and figure are what its embedded numbers say,
and (slow) those numbers are what the serial-arm study measures now."""

from __future__ import annotations

import re

import pytest

from fadi_mj.studies import arms_study as S
from fadi_mj.studies.report import close_enough
from tests.conftest import ROOT

DOC = ROOT / "docs" / "ARMS.md"


@pytest.fixture(scope="module")
def committed():
    return S.D.read_numbers(DOC)


def test_every_generated_block_is_its_numbers(committed):
    text = DOC.read_text()
    S.D.check(text, DOC)
    figures = re.findall(r"\]\((figures/arms_\w+\.png)\)", S.D.text(text, "figures"))
    assert figures == ["figures/arms_rms.png"]
    assert S.D.fill(text, S.render(committed, figures)) == text
    assert (DOC.parent / figures[0]).stat().st_size > 10_000  # a drawn figure, not a stub


def test_the_document_covers_the_whole_study(committed):
    want = {(t["labels"]["scenario"], t["labels"]["controller"]) for t in S.tasks()}
    assert {(r["scenario"], r["controller"]) for r in committed["rows"]} == want
    assert set(committed["twin"]) == set(S.SCENARIOS)
    assert committed["horizon"] is None  # the scenarios' own horizons


def test_the_twin_is_mujoco_in_closed_loop_too(committed):
    # Open loop, the plants agree to round-off over 2 s (tests/test_serial_arm.py, the
    # issue's 1e-6 rad check). Closed loop, the observers' high gains amplify that round-off:
    # round-off still at 10 ms, then growing (on the payload run, measured in two versions
    # whose models differed by round-off only: 4e-14 and 1e-12 rad at 0.1 s, 2.9e-6 and
    # 8.6e-6 rad at 4 s), so the bound is the amplification's order, 1e-4 rad, and each
    # plant's RMS error the other's to 1e-5 relative.
    for name, t in committed["twin"].items():
        assert t["status"] == {"mujoco": "ok", "analytic": "ok"}, name
        assert t["growth"]["0.01"] < 1e-15 and t["max_dq"] < 1e-4, name
        assert list(t["growth"].values()) == sorted(t["growth"].values()), name
        assert t["rms"]["mujoco"] == pytest.approx(t["rms"]["analytic"], rel=1e-5), name


@pytest.mark.slow  # the whole study: 6 loops of 18 states compile (about 6 minutes cold)
def test_the_committed_numbers_are_what_the_study_measures(committed):
    # Deterministic runs: round-off only, 1e-6 relative for another libm. If this fails, run
    # `fadi-mj arms`, read the verdicts, commit.
    fresh = S.numbers(S.run_study())
    diffs = close_enough(fresh["rows"], committed["rows"], rel=1e-6)
    # the twin's angle differences are round-off themselves: below the bound, not equal
    diffs += close_enough({k: t["rms"] for k, t in fresh["twin"].items()},
                          {k: t["rms"] for k, t in committed["twin"].items()}, rel=1e-6)
    assert not diffs, diffs[:10]
    assert all(t["max_dq"] < 1e-4 for t in fresh["twin"].values())


@pytest.mark.parametrize("args,words", [
    (["--jobs", "0"], "--jobs must be >= 1, got 0"),
    (["--horizon", "-1"], "--horizon: must be > 0 s, got -1"),
    (["--scheduler", "tcp://h:1"], "--scheduler needs --engine dask"),
])
def test_bad_arms_input_is_one_line_before_any_run(args, words, capsys, tmp_path):
    from fadi_mj import cli

    assert cli.main(["arms", *args, "--docs", str(tmp_path / "A.md")]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and err.count("\n") == 0
    assert not (tmp_path / "A.md").exists()


def test_a_document_without_the_blocks_is_refused(capsys, tmp_path):
    from fadi_mj import cli

    doc = tmp_path / "A.md"
    doc.write_text("# mine\n")
    assert cli.main(["arms", "--docs", str(doc)]) == 2
    assert "<!-- arms:claims -->" in capsys.readouterr().err
    assert doc.read_text() == "# mine\n"
