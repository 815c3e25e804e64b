"""Scenario files: TOML in (tomllib) and out (tomli-w), ``extends``, and overrides.

A file is read only if it is a regular file of at most :data:`MAX_BYTES`; ``extends`` chains
are followed at most :data:`MAX_EXTENDS` deep. Overrides come as ``KEY=VALUE`` text (the
command line's ``--set``: the value is TOML, a bare word a string) or as a mapping of dotted
keys to Python values (the Python API); ``key[i]`` sets one entry of a list.
"""

from __future__ import annotations

import copy
import os
import re
import stat
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import tomli_w

from .. import data
from .schema import ScenarioError, did_you_mean

#: Largest scenario or sweep file read [bytes].
MAX_BYTES = 1 << 20
#: Longest ``extends`` chain.
MAX_EXTENDS = 32


def scenario_dir() -> Path:
    """The folder of the shipped scenarios (the built-in names)."""
    return data.folder("scenarios")


def builtin_names() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))


def resolve_path(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    """The file of a built-in name or a path (``.toml``); a relative path in a file that
    ``extends`` (``relative_to``: its folder) is relative to that file's folder, never to
    the current directory (one file meant one scenario only where it was run from)."""
    s = str(name_or_path)
    p = Path(s)
    if relative_to is not None and not p.is_absolute() and (
            p.suffix == ".toml" or "/" in s or os.sep in s or (relative_to / p).exists()):
        return relative_to / p
    if p.suffix == ".toml" or "/" in s or os.sep in s or p.exists():
        return p
    cand = scenario_dir() / f"{s}.toml"
    if cand.exists():
        return cand
    raise ScenarioError(
        f"scenario {s!r}: no such built-in scenario or file"
        f"{did_you_mean(s, builtin_names())} (built-ins: {', '.join(builtin_names())})")


def is_path(name: str) -> bool:
    """True where a scenario's name is a file's path (a ``.toml`` file or a path with a
    folder), not a built-in name."""
    return Path(name).suffix == ".toml" or "/" in name or os.sep in name


def in_folder(name: str, folder: Path) -> str:
    """A scenario name or path as written in a file (or on the command line) of ``folder``:
    a relative path made absolute against that folder; names and absolute paths unchanged
    (so a worker of a sweep, in a folder of its own, opens the file meant)."""
    if is_path(name) and not Path(name).is_absolute():
        return str(folder / name)
    return name


def _paths_of_file(raw: dict[str, Any], folder: Path) -> None:
    """A file's own relative paths (``plant.model``, ``plant.motors``, ``system.model``) made
    absolute against its folder, so that a file another one extends keeps meaning its own
    neighbours."""
    from .. import data

    for section, key in (("plant", "model"), ("plant", "motors"), ("system", "model")):
        table = raw.get(section)
        if isinstance(table, dict) and isinstance(table.get(key), str) and table[key]:
            v = table[key]
            shipped = Path(v).name == v and not (folder / v).exists() \
                and data.model(v).is_file()  # a shipped model's bare name stays a name
            if not Path(v).is_absolute() and not shipped:
                table[key] = str(folder / v)


def read_text(path: Path, what: str = "scenario file") -> str:
    """The UTF-8 text of a regular file of at most :data:`MAX_BYTES`; every failure a
    :class:`ScenarioError` of one line.

    The file is opened without blocking and checked on the open descriptor, so a FIFO or a
    device put in its place after a check can neither hang the program nor feed it forever.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise ScenarioError(f"{path}: is a directory, not a {what}")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ScenarioError(f"{path}: not a regular file (a pipe or a device), not a "
                                f"{what}")
        if st.st_size > MAX_BYTES:
            raise ScenarioError(f"{path}: {st.st_size:,} bytes, more than a {what} may hold "
                                f"({MAX_BYTES:,})")
        with os.fdopen(fd, "rb") as fh:
            fd = -1  # closed by fh
            raw = fh.read(MAX_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(raw) > MAX_BYTES:
        raise ScenarioError(f"{path}: more than a {what} may hold ({MAX_BYTES:,} bytes)")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start})") from None


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """TOML text as a table; a syntax error is one line with its line and column."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: TOML syntax error: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{where}: TOML nested too deeply") from None


def read_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file; every failure is a :class:`ScenarioError` with a one-line message."""
    return parse_toml(read_text(path), str(path))


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _other_system(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` as a file that names another system sees it: the parent's ``[system]`` and
    the keys its system added to ``[plant]`` do not carry over (they belong to that system);
    the general plant keys (kind, dt, constants) do."""
    new = over.get("system", {}).get("kind") if isinstance(over.get("system"), dict) else None
    old = base.get("system", {}).get("kind") if isinstance(base.get("system"), dict) else None
    if new is None or new == old:
        return base
    from ..keys import declared
    from .schema import PlantSection

    general = {f.name for f in declared(PlantSection)}
    out = {k: v for k, v in base.items() if k != "system"}
    if isinstance(base.get("plant"), dict):
        out["plant"] = {k: v for k, v in base["plant"].items() if k in general}
    return out


def load_raw(name_or_path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The file's table merged over its ``extends`` chain (no defaults, no checks)."""
    if len(_chain) >= MAX_EXTENDS:
        raise ScenarioError(f"extends: more than {MAX_EXTENDS} files deep (at "
                            f"{_chain[-1].name})")
    path = resolve_path(name_or_path, _chain[-1].parent if _chain else None).resolve()
    if path in _chain:
        raise ScenarioError(f"extends: cycle through {path.name}")
    raw = read_toml(path)
    _paths_of_file(raw, path.parent)
    own_name = raw.get("name", path.stem)
    parent = raw.get("extends", "")
    if parent:
        if not isinstance(parent, str):
            raise ScenarioError(f"extends: expected a string, got {type(parent).__name__}")
        base = load_raw(parent, _chain + (path,))
        raw = _merge(_other_controller(_other_system(base, raw), raw), raw)
    raw.pop("extends", None)
    raw["name"] = own_name
    return raw


_INDEXED = re.compile(r"^([A-Za-z_][A-Za-z0-9_.]*)((?:\[\d+\])+)$")
#: Names users reach for that are not keys, and the keys they mean.
HINTS = {
    "payload.mass": "the payload's mass is plant.constants.M0 (the true plant only) or "
                    "system.constants.M0 (model and plant) [kg]",
    "payload.radius": "the payload's radius is plant.constants.R0 or system.constants.R0 [m]",
}


def text_value(text: str) -> Any:
    """A ``--set`` value: TOML (``0.02``, ``[1, 2]``, ``"a b"``), else the text itself."""
    t = text.strip()
    try:
        return tomllib.loads(f"v = {t}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return t


def split_set(item: str, flag: str = "--set") -> tuple[str, Any]:
    """``KEY=VALUE`` as (key, value); one line naming the item otherwise."""
    if "=" not in item:
        raise ScenarioError(f"{flag} {item!r}: expected KEY=VALUE")
    path, _, text = item.partition("=")
    if "\n" in text or "\r" in text:
        raise ScenarioError(f"{flag} {path.strip()}: the value holds a line break; give one "
                            f"value per --set")
    return path.strip(), text_value(text)


def _get(raw: dict[str, Any], path: str) -> Any:
    node: Any = raw
    for p in path.split("."):
        if not isinstance(node, dict) or p not in node:
            return None
        node = node[p]
    return node


def apply_overrides(raw: dict[str, Any], overrides: Mapping[str, Any] | Sequence[str],
                    flag: str = "--set", defaults: Mapping[str, Any] | None = None
                    ) -> dict[str, Any]:
    """``raw`` with ``overrides`` applied: ``KEY=VALUE`` strings or a mapping of dotted keys
    to values. ``key[i]`` (and ``key[i][j]``) sets one entry of a list; ``defaults`` gives
    a key's default where ``raw`` does not set it (so one entry of a defaulted list can be
    set). ``extends`` cannot be overridden (it is read before any override)."""
    items = (list(overrides.items()) if isinstance(overrides, Mapping)
             else [split_set(s, flag) for s in overrides])
    out = copy.deepcopy(raw)
    for path, value in items:
        if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
            value = value.tolist()  # an array or numpy scalar: its plain Python value
        if not isinstance(path, str) or not path:
            raise ScenarioError(f"{flag} {path!r}: expected a dotted key")
        if path == "extends":
            raise ScenarioError(f"{flag} extends: cannot be overridden (it names the file "
                                f"read first); write a file that extends the other")
        if path in HINTS:
            raise ScenarioError(f"{flag} {path}: unknown key; {HINTS[path]}")
        m = _INDEXED.match(path)
        if m:
            path = m.group(1)
            idx = [int(i) for i in re.findall(r"\d+", m.group(2))]
            whole = _get(out, path)
            if whole is None and defaults is not None:
                whole = copy.deepcopy(defaults.get(path))
            whole = _listify(whole)
            if not isinstance(whole, list):
                raise ScenarioError(f"{flag} {m.group(0)}: {path} is not a list")
            node = whole
            for depth, i in enumerate(idx):
                if not isinstance(node, list) or i >= len(node):
                    size = len(node) if isinstance(node, list) else 0
                    raise ScenarioError(f"{flag} {m.group(0)}: index {i} out of range (the "
                                        f"list at depth {depth} has {size} entries)")
                if depth == len(idx) - 1:
                    node[i] = value
                else:
                    node = node[i]
            value = whole
        elif not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*", path):
            raise ScenarioError(f"{flag} {path!r}: not a key (dotted names, e.g. "
                                f"controller.eps)")
        node = out
        parts = path.split(".")
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ScenarioError(f"{flag} {path}: {p} is not a table")
            node = nxt
        node[parts[-1]] = _plain(value)
    given = {path for path, _ in items}
    if "controller.kind" in given:
        out = switch_controller(raw, out, given)
    return out


#: The controller kinds whose ``[controller]`` keys are one section (the ADI controller's).
_ADI = ("fadi", "abb")


def _adopted(old_kind: str, old_table: dict[str, Any], new_kind: Any) -> dict[str, Any] | None:
    """The ``[controller]`` keys a kind switched to starts with (its rule's ``adopt`` of the
    old kind's keys), or None where nothing switches: the same kind, ADI's fadi and abb
    (which share their keys), or a kind not registered (``module:NAME``, unknown: check()
    says what it is)."""
    if not isinstance(new_kind, str) or new_kind == old_kind or (
            old_kind in _ADI and new_kind in _ADI):
        return None
    if new_kind in _ADI:
        return {}
    from .. import controllers

    kind = controllers.registered(new_kind)
    if kind is None:
        return None
    adopt = getattr(kind, "adopt", None)
    keys = {k: v for k, v in old_table.items() if k != "kind"}
    return dict(adopt(keys)) if adopt is not None and old_kind in _ADI else {}


def _kind_of(table: Any) -> str:
    return table.get("kind", "fadi") if isinstance(table, dict) else "fadi"


def _other_controller(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` as a file that names another kind of controller sees it: the parent's
    ``[controller]`` keys and ``[observer]`` stay the parent's kind's (a baseline's file that
    extends a FADI scenario does not inherit FADI's gains); the new kind's rule adopts what
    it derives from them (omega_c from FADI's k_i)."""
    new = over.get("controller", {}).get("kind") if isinstance(over.get("controller"),
                                                               dict) else None
    start = _adopted(_kind_of(base.get("controller")), base.get("controller") or {}, new)
    if start is None:
        return base
    out = {k: v for k, v in base.items() if k not in ("controller", "observer")}
    out["controller"] = start
    return out


def switch_controller(raw: dict[str, Any], out: dict[str, Any], given: set[str]
                      ) -> dict[str, Any]:
    """``out`` where an override moved ``controller.kind`` to another family (ADI's fadi and
    abb share their keys): the file's ``[controller]`` keys the new kind does not declare,
    and the file's ``[observer]`` (FADI's FTDOs), stay the old kind's and are dropped, so
    that ``--controller ladrc`` runs a scenario written for FADI; keys given in the
    overrides are kept (and checked). A registered kind's ``adopt(old)`` (its written rule of
    gains, docs/BASELINES.md) fills the keys it derives from the old kind's, unless given."""
    ctrl = out.get("controller", {})
    new = ctrl.get("kind") if isinstance(ctrl, dict) else None  # else: check() says so
    start = _adopted(_kind_of(raw.get("controller")), raw.get("controller") or {}, new)
    if start is None:
        return out
    keep = {k: v for k, v in ctrl.items() if f"controller.{k}" in given}
    out = dict(out)
    out["controller"] = {**start, **keep, "kind": new}
    if "observer" in out and not any(g.startswith("observer.") for g in given):
        out.pop("observer")
    return out


def _listify(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_listify(e) for e in v]
    if isinstance(v, list):
        return [_listify(e) for e in v]
    return v


def _plain(v: Any) -> Any:
    """A Python value as TOML holds it (tuples as lists, numpy scalars as numbers)."""
    if isinstance(v, (list, tuple)):
        return [_plain(e) for e in v]
    if isinstance(v, dict):
        return {str(k): _plain(e) for k, e in v.items()}
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):  # numpy scalars
        return v.item()
    return v


def to_toml(table: Mapping[str, Any]) -> str:
    """A scenario table as TOML: top-level tables as ``[sections]``, deeper ones inline,
    every key and literal written by tomli-w (quoted keys, escaped strings), so it loads back
    to the same whatever its strings and keys."""
    lines: list[str] = []
    tables = []
    for k, v in _plain(dict(table)).items():
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{_key(k)} = {toml_value(v)}")
    for k, v in tables:
        lines += ["", f"[{_key(k)}]"]
        lines += [f"{_key(kk)} = {toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else toml_value(k)


_BARE = re.compile(r"[A-Za-z0-9_-]+")


def toml_value(v: Any) -> str:
    """One value as TOML text on one line (what ``--set KEY=...`` takes; tables inline)."""
    v = _plain(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_value(e)}" for k, e in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(e) for e in v) + "]"
    return tomli_w.dumps({"v": v}).split("=", 1)[1].strip()
