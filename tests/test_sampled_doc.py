"""docs/SAMPLED.md is current: its tables, verdicts and figures are what its embedded numbers
say, and (slow) those numbers are what the sampled-data study measures now."""

from __future__ import annotations

import math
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
    # what the amplification block says, pinned: each derivative order multiplies the
    # encoder's error by a factor the document measures; its size beside Levant's (L/eps)^(1/3)
    # is reported, not assumed (the numbers are the committed ones; the slow test reruns them)
    amp = committed["amplification"]
    assert amp is not None and amp["counts"]
    for v in amp["counts"].values():
        if v["status"] == "ok":
            assert all(g > 0 and math.isfinite(g) for g in v["gains"])
            assert v["levant"] == pytest.approx((amp["L"] / v["eps"]) ** (1 / 3))


@pytest.mark.slow  # the whole study: about 8 minutes on 2 cores with cold caches
def test_the_committed_numbers_are_what_the_study_measures(committed):
    # Deterministic runs (the current sensor's noise is seeded): round-off only, 1e-6 relative
    # for another libm. If this fails, run `fadi-mj sampled`, read the verdicts, commit.
    fresh = S.numbers(S.run_study())
    diffs = close_enough(fresh["rows"], committed["rows"], rel=1e-6)
    diffs += close_enough(fresh["amplification"], committed["amplification"], rel=1e-6)
    assert not diffs, "docs/SAMPLED.md is stale: " + "; ".join(diffs[:5])
