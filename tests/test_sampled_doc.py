"""docs/SAMPLED.md is current: its tables, verdicts and figures are what its embedded numbers
say, and (slow) those numbers are what the sampled-data study measures now."""

from __future__ import annotations

import re

import pytest

from fadi_mj.studies import sampled_study as S
from fadi_mj.studies.report import close_enough
from tests.conftest import ROOT

DOC = ROOT / "docs" / "SAMPLED.md"


@pytest.fixture(scope="module")
def committed():
    return S.read_numbers(DOC)


def test_every_generated_block_is_its_numbers(committed):
    text = DOC.read_text()
    S.check_document(DOC)
    D = S._doc()
    figures = re.findall(r"\]\((figures/sampled_\w+\.png)\)", D.text(text, "figures"))
    assert figures == [f"figures/sampled_{c.name}.png" for c in S.CASES]
    assert D.fill(text, S.blocks(committed, figures)) == text
    for rel in figures:
        assert (DOC.parent / rel).stat().st_size > 10_000  # a drawn figure, not a stub


def test_the_document_covers_the_whole_study(committed):
    want = {(t["labels"]["case"], t["labels"]["axis"], repr(float(t["labels"]["value"])),
             t["labels"]["controller"]) for t in S.tasks()}
    got = {(r["case"], r["axis"], repr(float(r["value"])), r["controller"])
           for r in committed["rows"]}
    assert got == want


def test_the_observers_amplify_the_encoders_error_as_measured(committed):
    # the amplification block's numbers (the slow test reruns them): open loop, z^1_0 follows
    # the encoder's reading, whose error from the floor has an RMS of q/sqrt(3) = 2 eps (its
    # mean -q/2 included; eps is q/sqrt(12)), so its gain lies in [1, 2] where the observer
    # filters a little; every higher order amplifies it (a gain above the order before's)
    amp = committed["amplification"]
    assert amp is not None and len(amp["counts"]) == len(S.COUNTS)
    for v in amp["counts"].values():
        assert 1.0 <= v["gains"][0] <= 2.0 + 1e-9
        assert all(b > a for a, b in zip(v["gains"], v["gains"][1:], strict=False))
        assert v["levant"] == pytest.approx((amp["L"] / v["eps"]) ** (1 / amp["states"]))


@pytest.mark.slow  # the whole study: about 8 minutes on 2 cores with cold caches
def test_the_committed_numbers_are_what_the_study_measures(committed):
    # Deterministic runs (the current sensor's noise is seeded): round-off only, 1e-6 relative
    # for another libm. If this fails, run `fadi-mj sampled`, read the verdicts, commit.
    fresh = S.numbers(S.run_study())
    diffs = close_enough(fresh["rows"], committed["rows"], rel=1e-6)
    diffs += close_enough(fresh["amplification"], committed["amplification"], rel=1e-6)
    assert not diffs, "docs/SAMPLED.md is stale: " + "; ".join(diffs[:5])


@pytest.mark.parametrize("args,words", [
    (["--docs", "{tmp}"], "--docs: {tmp}: Is a directory"),
    (["--docs", "{tmp}/empty.md"], "--docs: {tmp}/empty.md must hold <!-- sampled:measured -->"),
    (["--jobs", "0"], "--jobs must be >= 1, got 0"),
    (["--horizon", "0"], "--horizon: must be > 0 s, got 0"),
    (["--scheduler", "tcp://x:1"], "--scheduler needs --engine dask"),
])
def test_bad_sampled_study_input_is_one_line(capsys, tmp_path, args, words):
    from fadi_mj import cli

    (tmp_path / "empty.md").write_text("no blocks\n")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    assert cli.main(["sampled", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words.replace("{tmp}", str(tmp_path)) in err, err
    assert (tmp_path / "empty.md").read_text() == "no blocks\n"


def test_a_missing_document_is_made_new(tmp_path):
    # an installed package's `fadi-mj report` in a folder without docs/: the study's
    # document is made from a skeleton holding every block, then filled
    doc = tmp_path / "docs" / "SAMPLED.md"
    S.check_document(doc)  # no error: it will be made
    n = S.read_numbers(DOC)
    D = S._doc()
    text = D.fill(D.read(doc, S.TITLE), S.blocks(n, []))
    D.check(text, doc)
    assert text.startswith(f"# {S.TITLE}")
    doc.parent.mkdir()
    doc.write_text(text)
    assert S.read_numbers(doc) == n  # the numbers round-trip through the new document
