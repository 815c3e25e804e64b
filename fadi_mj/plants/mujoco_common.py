"""What every MuJoCo plant shares: integrators, model errors, entry points, warnings.

The MuJoCo plant code (this module and the domains' ``mujoco_plant`` modules) is the only code
of the package that imports ``mujoco``.
"""

from __future__ import annotations

import ctypes
import glob
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
               "rk4": mujoco.mjtIntegrator.mjINT_RK4}


class ModelError(ValueError):  # a ValueError: the CLI reports it as bad input (exit 2)
    """The MJCF model did not load or compile, or lacks an element the plant needs."""


def _mujoco_words(exc: BaseException) -> str:
    """MuJoCo's message on one line (its parser writes the element and line below it)."""
    return "; ".join(ln.strip() for ln in str(exc).splitlines() if ln.strip())


#: Where MuJoCo looks for the file of each asset kind (the ``<compiler>`` attribute that
#: names its folder, relative to the model's own folder; ``assetdir`` for all of them).
_ASSET_DIRS = {"mesh": "meshdir", "skin": "meshdir", "texture": "texturedir",
               "hfield": "assetdir"}


def check_files(path: Any) -> None:
    """Refuse an MJCF file, or a file it names (``<include>``, meshes, skins, textures,
    height fields), that is not a regular file: MuJoCo opens them itself and blocks forever
    on a FIFO (N10). Files that do not exist are left to MuJoCo's own message."""
    import xml.etree.ElementTree as ET

    from ..scenario.files import read_text
    from ..scenario.schema import ScenarioError

    root = Path(path).parent
    seen: set[Path] = set()

    def walk(f: Path) -> None:
        if f in seen:
            return
        seen.add(f)
        try:
            text = read_text(f, "MJCF file")
        except ScenarioError as exc:
            raise ModelError(f"plant.model: {exc}") from None
        try:
            tree = ET.fromstring(text)
        except ET.ParseError:
            return  # MuJoCo's parser says what is wrong
        comp = tree.find(".//compiler")
        dirs = {k: (comp.get(k) or comp.get("assetdir") or "") if comp is not None else ""
                for k in ("meshdir", "texturedir", "assetdir")}
        for el in tree.iter():
            name = el.get("file")
            if not name:
                continue
            if el.tag == "include":
                walk(root / name)
                continue
            target = root / dirs.get(_ASSET_DIRS.get(el.tag, "assetdir"), "") / name
            if target.exists() and not target.is_file():
                raise ModelError(f"plant.model: {path}: <{el.tag} file={name!r}>: {target} "
                                 f"is not a regular file")

    walk(Path(path))


def load_spec(path: Any) -> mujoco.MjSpec:
    """The MjSpec of an MJCF file (its files checked first, :func:`check_files`); MuJoCo's
    parser message as a :class:`ModelError`."""
    check_files(path)
    try:
        return mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo raises ValueError with its parser's message
        raise ModelError(f"plant.model: {path}: {_mujoco_words(exc)}") from None


def find(spec: mujoco.MjSpec, kind: str, name: str, path: Any, needs: str) -> Any:
    """The element ``kind`` (body, joint, geom, actuator, site) named ``name`` of ``spec``;
    a one-line :class:`ModelError` saying what the plant expected where it is missing."""
    el = getattr(spec, kind)(name)
    if el is None:
        raise ModelError(f"plant.model: {path}: no {kind} named {name!r} (the plant needs "
                         f"{needs})")
    return el


def compile_spec(spec: mujoco.MjSpec, path: Any, dt: float, integrator: str) -> mujoco.MjModel:
    """Compile with the given timestep [s] and integrator."""
    try:
        model = spec.compile()
    except Exception as exc:  # a compiler error (bad values)
        raise ModelError(f"plant.model: {path}: {_mujoco_words(exc)}") from None
    model.opt.timestep = dt
    model.opt.integrator = INTEGRATORS[integrator]
    return model


def entry_points() -> tuple[int, int]:
    """Addresses of ``mj_step`` and ``mj_kinematics`` in the libmujoco the bindings loaded,
    for the compiled loop (:mod:`fadi_mj.plants.native`)."""
    global _ENTRY
    if _ENTRY is None:
        libs = glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*"))
        if not libs:
            raise RuntimeError("libmujoco shared library not found beside the mujoco package")
        lib = ctypes.CDLL(libs[0])
        _ENTRY = (ctypes.cast(lib.mj_step, ctypes.c_void_p).value,
                  ctypes.cast(lib.mj_kinematics, ctypes.c_void_p).value)
    return _ENTRY


_ENTRY: tuple[int, int] | None = None


def warnings(data: mujoco.MjData) -> dict[str, int]:
    """MuJoCo's warning counters that are non-zero."""
    out = {}
    for i, w in enumerate(data.warning):
        if w.number:
            out[mujoco.mjtWarning(i).name] = int(w.number)
    return out


#: MuJoCo's warnings after which its state is not the physics' any more: it resets the data
#: (bad qpos, qvel, qacc, ctrl) or cannot factor the mass matrix.
UNSTABLE = ("mjWARN_INERTIA", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC",
            "mjWARN_BADCTRL")


def instability(data: mujoco.MjData) -> str | None:
    """MuJoCo's own words for the first of :data:`UNSTABLE` it has counted (and how often),
    or None: a run whose plant said this has diverged, whatever its states look like."""
    for name in UNSTABLE:
        w = data.warning[int(getattr(mujoco.mjtWarning, name))]
        if w.number:
            text = mujoco.mju_warningText(getattr(mujoco.mjtWarning, name), int(w.lastinfo))
            return f"MuJoCo warned {int(w.number)} time(s): {text}"
    return None


def native_step_time(model: mujoco.MjModel, steps: int) -> float:
    """Wall time [s] of ``steps`` steps of ``model`` by MuJoCo's own C loop
    (:func:`mujoco.rollout.rollout`, one trajectory, controls held at zero, from the ``home``
    keyframe where it has one): the floor under :func:`bare_step_time`'s Python loop."""
    import time

    from mujoco import rollout

    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    control = np.zeros((1, steps, model.nu))
    out = np.zeros((1, steps, state.size))
    t0 = time.perf_counter()
    rollout.rollout(model, data, state[None, :], control, nstep=steps, state=out)
    return time.perf_counter() - t0


def bare_step_time(model: mujoco.MjModel, steps: int) -> float:
    """Wall time [s] of ``steps`` calls of ``mj_step`` on ``model`` from Python (the
    benchmark's reference), started from its ``home`` keyframe where it has one."""
    import time

    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(steps):
        step(model, data)
    return time.perf_counter() - t0
