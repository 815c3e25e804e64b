"""A MuJoCo model's scene as MuJoCo compiled it: visual geoms, world body poses, cameras, video.

The recording (:mod:`fadi_mj.recording`, which does not import ``mujoco``) draws a run's 3D view
from a :class:`Scene`: every visual geom of the compiled model (primitives and meshes, with
their colours and names) in its body's frame, and every body's world pose (``xpos``, ``xquat``)
computed by ``mj_kinematics`` from the configuration the run's arrays give (the domain's
:attr:`fadi_mj.domains.base.View.configure`). The analytic plant's runs are posed the same way,
from their own state, so both plants show one scene.

Video frames are rendered offscreen by ``mujoco.Renderer`` from the same configurations
(:class:`VideoWriter`); choosing the OpenGL backend (EGL, else OSMesa) is
:mod:`fadi_mj.plants.gl`'s, before ``mujoco`` is imported.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import mujoco
import numpy as np

#: MuJoCo's default geom colour: a geom with a material and this rgba takes the material's.
_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)
#: Geom groups MuJoCo's viewer shows by default (3 and above are, by convention, collision or
#: hidden geoms, as in mujoco_menagerie's models).
VISIBLE_GROUPS = (0, 1, 2)
_KIND = {int(mujoco.mjtGeom.mjGEOM_PLANE): "plane", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
         int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
         int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
         int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder", int(mujoco.mjtGeom.mjGEOM_BOX): "box",
         int(mujoco.mjtGeom.mjGEOM_MESH): "mesh"}
#: Name of the camera a model without one is filmed by (:func:`default_camera`).
DEFAULT_CAMERA = "tracking"


@dataclass(frozen=True)
class Geom:
    """One visual geom in its body's frame, as compiled.

    Attributes
    ----------
    name : str
        The geom's name (``geom<i>`` for an unnamed one).
    body : str
        The body it belongs to.
    kind : str
        ``plane``, ``sphere``, ``capsule``, ``ellipsoid``, ``cylinder``, ``box`` or ``mesh``.
    size : ndarray (3,)
        MuJoCo's ``geom_size`` [m]: radius; radius and half-length; half sizes.
    rgba : ndarray (4,)
        Colour, 0..255 (the material's where the geom keeps the default colour).
    pos : ndarray (3,)
        Position in the body's frame [m].
    quat : ndarray (4,)
        Orientation in the body's frame, (w, x, y, z) (MuJoCo's order).
    vertices, faces : ndarray or None
        A mesh's vertices [m] in the geom's frame and its triangles (indices).
    """

    name: str
    body: str
    kind: str
    size: np.ndarray
    rgba: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None


@dataclass(frozen=True)
class Configuration:
    """Configurations of a model at k instants: ``qpos`` (k, nq), ``mocap_pos`` (k, nmocap, 3)
    [m] and ``mocap_quat`` (k, nmocap, 4) (w first), initialised to the model's defaults."""

    qpos: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray


def _name(model: mujoco.MjModel, kind: Any, i: int, prefix: str) -> str:
    return mujoco.mj_id2name(model, kind, i) or f"{prefix}{i}"


@dataclass
class Scene:
    """The scene of a compiled model (see the module's docstring).

    Parameters
    ----------
    model : mujoco.MjModel
        The model the plant steps (or, for the analytic plant, the one it stands for).

    Attributes
    ----------
    bodies : list of str
        Body names, by body id (``world`` first).
    geoms : list of Geom
        The visual geoms (groups :data:`VISIBLE_GROUPS`, not fully transparent).
    cameras : list of str
        The model's own cameras.
    center, extent : ndarray, float
        MuJoCo's ``stat.center`` [m] and ``stat.extent`` [m]: where the model is and how large.
    """

    model: mujoco.MjModel
    bodies: list[str] = field(init=False)
    geoms: list[Geom] = field(init=False)
    cameras: list[str] = field(init=False)

    def __post_init__(self) -> None:
        m = self.model
        self._data = mujoco.MjData(m)
        self.bodies = [_name(m, mujoco.mjtObj.mjOBJ_BODY, i, "body") for i in range(m.nbody)]
        self.cameras = [_name(m, mujoco.mjtObj.mjOBJ_CAMERA, i, "camera")
                        for i in range(m.ncam)]
        self.geoms = [g for g in (self._geom(i) for i in range(m.ngeom)) if g is not None]
        self.center = np.array(m.stat.center, dtype=float)
        self.extent = float(m.stat.extent)

    def _geom(self, i: int) -> Geom | None:
        m = self.model
        kind = _KIND.get(int(m.geom_type[i]))
        rgba = np.array(m.geom_rgba[i], dtype=float)
        mat = int(m.geom_matid[i])
        if mat >= 0 and tuple(float(v) for v in rgba) == _DEFAULT_RGBA:
            rgba = np.array(m.mat_rgba[mat], dtype=float)
        if kind is None or int(m.geom_group[i]) not in VISIBLE_GROUPS or rgba[3] <= 0.0:
            return None
        verts = faces = None
        if kind == "mesh":
            k = int(m.geom_dataid[i])
            va, vn = int(m.mesh_vertadr[k]), int(m.mesh_vertnum[k])
            fa, fn = int(m.mesh_faceadr[k]), int(m.mesh_facenum[k])
            verts = np.array(m.mesh_vert[va:va + vn], dtype=np.float32)
            faces = np.array(m.mesh_face[fa:fa + fn], dtype=np.uint32)
        return Geom(_name(m, mujoco.mjtObj.mjOBJ_GEOM, i, "geom"),
                    self.bodies[int(m.geom_bodyid[i])], kind, np.array(m.geom_size[i]),
                    np.round(255 * np.clip(rgba, 0, 1)).astype(np.uint8),
                    np.array(m.geom_pos[i]), np.array(m.geom_quat[i]), verts, faces)

    def qpos_address(self, joint: str) -> int:
        """The ``qpos`` index of a named hinge or slide joint."""
        return int(self.model.jnt_qposadr[self.model.joint(joint).id])

    def mocap_index(self, body: str) -> int:
        """The mocap index of a named mocap body (-1 where the body is not one)."""
        return int(self.model.body_mocapid[self.model.body(body).id])

    def has_joint(self, joint: str) -> bool:
        """Whether the model has a joint of that name."""
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, joint) >= 0

    def configuration(self, k: int) -> Configuration:
        """k copies of the model's default configuration (``qpos0``, the mocap bodies' own
        poses), for a domain to fill."""
        m = self.model
        mocap = [b for b in range(m.nbody) if m.body_mocapid[b] >= 0]
        mocap.sort(key=lambda b: m.body_mocapid[b])
        return Configuration(np.tile(m.qpos0, (k, 1)),
                             np.tile(np.array([m.body_pos[b] for b in mocap]).reshape(-1, 3),
                                     (k, 1, 1)),
                             np.tile(np.array([m.body_quat[b] for b in mocap]).reshape(-1, 4),
                                     (k, 1, 1)))

    def _set(self, c: Configuration, j: int) -> mujoco.MjData:
        d = self._data
        d.qpos[:] = c.qpos[j]
        if self.model.nmocap:
            d.mocap_pos[:] = c.mocap_pos[j]
            d.mocap_quat[:] = c.mocap_quat[j]
        return d

    def poses(self, c: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """World poses of every body at each configuration: ``xpos`` (k, nbody, 3) [m] and
        ``xquat`` (k, nbody, 4) (w first), MuJoCo's own (``mj_kinematics``)."""
        k = c.qpos.shape[0]
        nb = self.model.nbody
        xpos, xquat = np.empty((k, nb, 3)), np.empty((k, nb, 4))
        for j in range(k):
            d = self._set(c, j)
            mujoco.mj_kinematics(self.model, d)
            xpos[j], xquat[j] = d.xpos, d.xquat
        return xpos, xquat

    def floor_height(self) -> float:
        """Where a floor goes under the model [m]: the model's own plane, else a little below
        everything the model can reach (its centre less its extent)."""
        planes = [g for g in self.geoms if g.kind == "plane" and g.body == "world"]
        if planes:
            return float(planes[0].pos[2])
        return float(self.center[2] - 1.05 * self.extent)


def default_camera(scene: Scene) -> mujoco.MjvCamera:
    """The camera a model without one is filmed by: MuJoCo's tracking camera on the whole
    model's centre of mass (body 0's subtree), from the -y side and a little above, at 2.5
    extents (a model's swing plane is x-z in the shipped arms)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = 0
    cam.distance = 2.5 * scene.extent
    cam.azimuth = 90.0
    cam.elevation = -15.0
    cam.lookat[:] = scene.center
    return cam


def check_cameras(scene: Scene, names: Sequence[str]) -> list[str]:
    """The cameras a video films: ``names`` (each one the model's), or the model's own, or
    :data:`DEFAULT_CAMERA`; a ValueError names a camera the model lacks."""
    for name in set(names):
        if list(names).count(name) > 1:
            raise ValueError(f"output.video_cameras: {name!r} is named twice")
    for name in names:
        if name not in scene.cameras and name != DEFAULT_CAMERA:
            have = ", ".join(scene.cameras) or "none"
            raise ValueError(f"output.video_cameras: the model has no camera {name!r} "
                             f"(it has: {have}; {DEFAULT_CAMERA!r} is the default tracking "
                             f"camera)")
    return list(names) or list(scene.cameras) or [DEFAULT_CAMERA]


class VideoWriter:
    """Renders frames of a scene offscreen, one stream per camera.

    Parameters
    ----------
    scene : Scene
        What is filmed.
    cameras : sequence of str
        Camera names (:func:`check_cameras`).
    width, height : int
        Frame size [px] (even: H.264's 4:2:0 chroma needs it).
    """

    def __init__(self, scene: Scene, cameras: Sequence[str], width: int, height: int) -> None:
        m = scene.model
        if width > m.vis.global_.offwidth or height > m.vis.global_.offheight:
            m.vis.global_.offwidth = max(width, m.vis.global_.offwidth)
            m.vis.global_.offheight = max(height, m.vis.global_.offheight)
        self.scene, self.cameras = scene, list(cameras)
        try:
            self.renderer = mujoco.Renderer(m, height, width)
        except Exception as exc:  # mujoco.FatalError: the framebuffer cannot be that large
            raise ValueError(f"output.video_size: the renderer cannot make {width} x {height} "
                             f"px frames ({type(exc).__name__}: {str(exc).strip()})") from None
        self._data = mujoco.MjData(m)
        self._cams = {c: (default_camera(scene) if c == DEFAULT_CAMERA else c)
                      for c in self.cameras}

    def frames(self, c: Configuration) -> dict[str, np.ndarray]:
        """The frames of every camera at each configuration: name -> (k, height, width, 3)
        uint8."""
        m, d = self.scene.model, self._data
        k = c.qpos.shape[0]
        out = {name: np.empty((k, self.renderer.height, self.renderer.width, 3), np.uint8)
               for name in self.cameras}
        for j in range(k):
            d.qpos[:] = c.qpos[j]
            if m.nmocap:
                d.mocap_pos[:] = c.mocap_pos[j]
                d.mocap_quat[:] = c.mocap_quat[j]
            mujoco.mj_forward(m, d)
            for name, cam in self._cams.items():
                self.renderer.update_scene(d, camera=cam)
                out[name][j] = self.renderer.render()
        return out

    def close(self) -> None:
        """Free the renderer's context (once)."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


class Mp4:
    """An H.264 MP4 written frame by frame (PyAV, the ``[video]`` extra): yuv420p, which
    browsers and Rerun's viewer decode, a key frame every second.

    Parameters
    ----------
    path : path-like
        The file.
    fps : float
        Frame rate [1/s] (written as a fraction within 1e-3).
    """

    def __init__(self, path: Any, fps: float) -> None:
        import av

        self._av = av
        self.box = av.open(str(path), mode="w", format="mp4")
        self.fps = Fraction(fps).limit_denominator(1000)
        self.stream: Any = None

    def add(self, img: np.ndarray) -> None:
        """Encode one (height, width, 3) uint8 frame."""
        if self.stream is None:
            self.stream = self.box.add_stream("libx264", rate=self.fps)
            self.stream.width, self.stream.height = img.shape[1], img.shape[0]
            self.stream.pix_fmt = "yuv420p"
            self.stream.options = {"crf": "23", "g": str(max(1, round(float(self.fps))))}
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
        for packet in self.stream.encode(frame):
            self.box.mux(packet)

    def close(self) -> None:
        """Flush the encoder and close the file (once)."""
        if self.box is None:
            return
        if self.stream is not None:
            for packet in self.stream.encode():
                self.box.mux(packet)
        self.box.close()
        self.box = None
