"""The OpenGL backend of offscreen rendering (``--video``), chosen before ``mujoco`` is imported.

``mujoco`` reads ``MUJOCO_GL`` once, at import. A headless run wants EGL (a GPU's or Mesa's),
else OSMesa (software); each is tried in a child process, so that a backend that fails to
start costs this process nothing, and the first that renders is set for this process. Where
``mujoco`` is already imported (a notebook), the backend it chose is tried as it is.

This module does not import ``mujoco`` itself.
"""

from __future__ import annotations

import os
import subprocess
import sys

#: The backends tried, in order, where ``MUJOCO_GL`` is not set.
BACKENDS = ("egl", "osmesa")
#: A real frame rendered offscreen: a GL context alone starts on a backend (GLFW without a
#: display) that then fails at the first frame.
_PROBE = "from fadi_mj.plants.gl import render_once\nrender_once()\n"
_chosen: str | None = None


def _works(backend: str | None) -> str:
    """'' where a GL context of ``backend`` (None: as the environment says) starts in a child
    process, else the last line it printed."""
    env = dict(os.environ)
    if backend is not None:
        env["MUJOCO_GL"] = backend
        if backend == "egl":
            env.setdefault("PYOPENGL_PLATFORM", "egl")
        elif backend == "osmesa":
            env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    try:
        p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                           text=True, timeout=60)
    except subprocess.TimeoutExpired:
        return "timed out"
    if p.returncode == 0:
        return ""
    lines = [ln for ln in (p.stderr or p.stdout).strip().splitlines() if ln.strip()]
    return lines[-1] if lines else f"exit {p.returncode}"


def renderer_problem() -> str:
    """'' where offscreen rendering works in this process (choosing and setting its backend
    when ``mujoco`` is not imported yet), else one line saying why not."""
    global _chosen
    if _chosen is not None:
        return ""
    want = os.environ.get("MUJOCO_GL", "").strip().lower()
    if "mujoco" in sys.modules:
        try:
            render_once()
        except Exception as exc:  # noqa: BLE001 - any failure means: no renderer here
            return (f"--video: offscreen rendering failed with MUJOCO_GL={want or 'unset'} "
                    f"({type(exc).__name__}: {exc}); set MUJOCO_GL=egl or osmesa before "
                    f"mujoco is imported")
        _chosen = want or "default"
        return ""
    tried = [want] if want else list(BACKENDS)
    why = []
    for backend in tried:
        problem = _works(backend)
        if not problem:
            os.environ["MUJOCO_GL"] = backend
            if backend in ("egl", "osmesa"):
                os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            _chosen = backend
            return ""
        why.append(f"{backend}: {problem}")
    return ("--video: no offscreen renderer is available (" + "; ".join(why) + "); install "
            "EGL (libegl1 and a GPU driver or Mesa) or OSMesa (libosmesa6)")


def fresh_process_problem() -> str:
    """'' where a new process (a ``fadi-mj run``) can render offscreen, else why not: the
    backends :func:`renderer_problem` would try, each in a child process, whatever this
    process has imported."""
    want = os.environ.get("MUJOCO_GL", "").strip().lower()
    why = []
    for backend in ([want] if want else list(BACKENDS)):
        problem = _works(backend)
        if not problem:
            return ""
        why.append(f"{backend}: {problem}")
    return "no offscreen renderer (" + "; ".join(why) + ")"


def render_once() -> None:
    """Render one frame of an empty model offscreen in this process (raises where it cannot,
    GLFW's warnings included)."""
    import warnings

    import mujoco

    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = mujoco.Renderer(model, 16, 16)
        try:
            r.update_scene(mujoco.MjData(model))
            r.render()
        finally:
            r.close()


def encoder_problem() -> str:
    """'' where an H.264 encoder is installed (PyAV with libx264), else one line saying what to
    install."""
    try:
        import av
    except ImportError:
        return "--video: writing video needs PyAV: pip install \"fadi-mj[video]\""
    if "libx264" not in av.codecs_available:
        return "--video: this PyAV has no libx264 encoder: pip install --force-reinstall av"
    return ""
