"""The README's synopsis ("Running") is true to the parser (``fadi-mj COMMAND --help``): every
subcommand, every option, the choices of each, and nothing the parser lacks."""

from __future__ import annotations

import argparse
import re

from fadi_mj.cli import _parser
from tests.conftest import ROOT


def _synopsis() -> dict[str, str]:
    """The synopsis block under "## Running": command -> its text, comments stripped
    (``""`` for the top-level ``fadi-mj --version``)."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## Running\n", 1)[1].lstrip("\n").split("\n\n", 1)[0]
    entries: dict[str, str] = {}
    cmd = None
    for line in block.splitlines():
        assert line.startswith("    "), f"not part of the indented synopsis: {line!r}"
        body = line.split("#", 1)[0].strip()
        m = re.match(r"fadi-mj (\S+)", body)
        if m:
            cmd = "" if m.group(1).startswith("-") else m.group(1)
            assert cmd not in entries, f"fadi-mj {cmd} twice in the synopsis"
            entries[cmd] = body
        elif body:
            assert cmd is not None
            entries[cmd] += " " + body
    return entries


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _options(p: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {o: a for a in p._actions for o in a.option_strings
            if o.startswith("--") and o != "--help"}


def test_the_synopsis_lists_every_subcommand():
    parser = _parser()
    assert set(_synopsis()) == {"", *_subparsers(parser)}


def test_the_synopsis_lists_every_option_of_each_subcommand_and_no_other():
    parser = _parser()
    synopsis = _synopsis()
    for name, sp in [("", parser), *_subparsers(parser).items()]:
        text = synopsis[name]
        documented = set(re.findall(r"--[a-z][a-z-]*", text))
        options = _options(sp)
        where = f"fadi-mj {name}".strip()
        assert set(options) - documented == set(), f"{where}: options missing in the README"
        assert documented - set(options) == set(), f"{where}: options the parser lacks"
        for opt, action in options.items():
            if action.choices:  # the choices as --help has them
                assert f"{opt} {'|'.join(action.choices)}" in text, f"{where} {opt}"
            if action.nargs == "?":  # an optional value: [--connect [URL]]
                assert f"[{opt} [{action.metavar}]]" in text, f"{where} {opt}"
            elif action.nargs == 0 and name:  # a flag takes no value
                assert re.search(rf"\[{opt}\]", text), f"{where} {opt}"
