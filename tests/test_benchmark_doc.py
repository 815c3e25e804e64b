"""docs/BASELINES.md is current: its tables, verdicts and figures are what its embedded numbers
say, and (slow) those numbers are what the benchmark measures now."""

from __future__ import annotations

import re

import pytest

import fadi_mj
from fadi_mj.studies import benchmark as B
from fadi_mj.studies import benchmark_doc as D
from fadi_mj.studies.report import close_enough
from tests.conftest import ROOT

DOC = ROOT / "docs" / "BASELINES.md"


@pytest.fixture(scope="module")
def committed():
    return D.read_numbers(DOC)


def test_every_generated_block_is_its_numbers(committed):
    # the tables, the verdicts and the data block, rendered again from the embedded numbers,
    # are the document's: nobody edited a generated number by hand
    text = DOC.read_text()
    D.check_document(text, DOC)
    figures = re.findall(r"\]\((figures/benchmark_\w+\.png)\)", D.block_text(text, "figures"))
    assert D.fill(text, D.blocks(committed, figures)) == text
    # one figure per family and the bar chart, each a drawn figure, not a stub
    assert figures == [f"figures/benchmark_{f.name}.png" for f in B.FAMILIES] + [
        "figures/benchmark_rms.png"]
    for rel in figures:
        assert (DOC.parent / rel).stat().st_size > 10_000


def test_the_document_covers_the_whole_benchmark(committed):
    # a line per family, plant and controller that applies (the cascade on chains of three)
    want = {(t["labels"]["family"], t["labels"]["plant"], t["labels"]["controller"])
            for t in B.tasks(samples=0)}
    assert {(x["family"], x["plant"], x["controller"]) for x in committed["table"]} == want
    assert committed["meta"]["samples"] == 3 and committed["meta"]["seed"] == 0  # the defaults


def test_the_verdicts_follow_the_numbers(committed):
    # the verdicts are computed, not written: make LADRC the best on the printed arm and the
    # first verdict turns
    import copy

    n = copy.deepcopy(committed)
    for line in n["table"]:
        if (line["family"], line["plant"], line["controller"]) == ("arm", "mujoco", "ladrc"):
            line["rms_error"] = 1e-6
    first = D.claims(n)[0]
    assert first[2] == "no: LADRC tracks best", first


@pytest.mark.parametrize("args,words", [
    (["--families", "arm"], "--docs: the document holds the whole benchmark; drop --families"),
    (["--no-figures"], "--docs: the document shows the figures; drop --no-figures"),
])
def test_docs_of_a_partial_benchmark_are_refused(capsys, tmp_path, args, words):
    from fadi_mj import cli

    doc = tmp_path / "B.md"
    doc.write_text(DOC.read_text())
    assert cli.main(["benchmark", "--docs", str(doc), *args, "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "b").exists() and doc.read_text() == DOC.read_text()


def test_a_document_without_its_blocks_is_refused_before_any_run(capsys, tmp_path):
    from fadi_mj import cli

    doc = tmp_path / "B.md"
    doc.write_text("# no blocks\n")
    assert cli.main(["benchmark", "--docs", str(doc), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "must hold <!-- benchmark:measured -->" in err, err
    assert not (tmp_path / "b").exists() and doc.read_text() == "# no blocks\n"
    with pytest.raises(ValueError, match="the document holds the whole benchmark"):
        fadi_mj.benchmark(tmp_path / "c", docs=doc, families=["ex1"])


@pytest.mark.slow  # the whole benchmark: about 10 minutes on 2 cores with cold caches
def test_the_committed_numbers_are_what_the_benchmark_measures(committed, tmp_path):
    # Every run is deterministic: the numbers agree to round-off; 1e-6 relative leaves room
    # for a libm that rounds differently. If this fails, run
    # `fadi-mj benchmark --docs docs/BASELINES.md`, read the verdicts and the prose, commit.
    meta = committed["meta"]
    res = fadi_mj.benchmark(tmp_path, samples=meta["samples"], seed=meta["seed"],
                            figures=False, record=False)
    fresh = D.numbers(res)
    diffs = close_enough(fresh["table"], committed["table"], rel=1e-6)
    diffs += close_enough(fresh["meta"], committed["meta"], rel=0)
    assert not diffs, "docs/BASELINES.md is stale: " + "; ".join(diffs[:5])
