"""The package ships its data, and pyproject.toml lists every package."""

from __future__ import annotations

import tomllib

from fadi_mj import data
from fadi_mj.scenario import builtin_names
from fadi_mj.studies.sweep import sweep_dir
from tests.conftest import ROOT


def test_pyproject_lists_every_package():
    # Packages are listed by hand (the data folders are mapped into the wheel), so a new
    # subpackage must be added there or a wheel would lack it.
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for p in (ROOT / "fadi_mj").rglob("__init__.py")}
    assert found <= listed, found - listed
    for kind in data.KINDS:
        assert cfg["package-dir"][f"fadi_mj._data.{kind}"] == kind


def test_the_data_is_found_in_a_checkout():
    # In an installed wheel the same calls find fadi_mj/_data/... (.ci/run checks a wheel in a
    # fresh venv, away from the checkout).
    assert data.folder("models") == ROOT / "models"
    assert "arm_as_printed" in builtin_names() and "numerical" in builtin_names()
    assert (sweep_dir() / "antiwindup.toml").is_file()
    assert data.model("one_link_arm.xml").is_file()
