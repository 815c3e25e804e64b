"""What a domain (one system the package can run) offers the general code.

A domain is a folder of its own under :mod:`fadi_mj.domains` (or any importable module,
registered with :func:`fadi_mj.domains.register`): its parameters, its f_i for the loop, the
plants it runs on, its extra streams and 3D geometry for the recording, its analyses. The
runner, the recording, ``compare``, sweeps and the report ask the registry for these and never
test for a particular system.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..core.system import PureFeedbackSystem


@dataclass(frozen=True)
class Model:
    """One side of a scenario's system: the controller's nominal model or the plant's true one.

    Attributes
    ----------
    system : PureFeedbackSystem
        The f_i, sigma, M, labels and units (with the kernel the loop compiles).
    params : object
        The domain's parameters (a frozen dataclass such as
        :class:`~fadi_mj.domains.arm.model.ArmParameters`), or None.
    used : dict
        Every constant the model uses, name -> value (SI): what ``fadi-mj show`` and the
        recording's properties list.
    units : dict
        name -> SI unit of the constants in ``used`` that have one (``"-"``: dimensionless);
        a user's constants (expressions, Python systems) have none.
    """

    system: PureFeedbackSystem
    params: Any = None
    used: Mapping[str, Any] = field(default_factory=dict)
    units: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Stream:
    """An extra scalar stream of the recording: entity ``path`` (under the run's root), series
    ``name`` (with its unit), read from column ``column`` of the plant's extra ``extra``."""

    path: str
    name: str
    extra: str
    column: int


@dataclass(frozen=True)
class View:
    """What the recording draws of a domain beyond the general streams.

    ``streams`` are extra scalar series with their panel titles (``panels``: title -> entity
    sub-paths). The 3D scene is the plant's compiled MuJoCo model
    (:meth:`Domain.scene_model`, drawn by :mod:`fadi_mj.plants.scene`), posed at
    :data:`fadi_mj.recording.POSE_RATE` by ``configure(scene, result, rows)``, which returns
    the :class:`~fadi_mj.plants.scene.Configuration` (qpos, mocap poses) of the result's
    ``rows``; ``trace_body`` names the body whose path is drawn as a trail; ``eye`` and
    ``target`` place the 3D camera [m].
    """

    streams: tuple[Stream, ...] = ()
    panels: tuple[tuple[str, tuple[str, ...]], ...] = ()
    configure: Callable[[Any, Any, Any], Any] | None = None
    trace_body: str = ""
    eye: tuple[float, float, float] = (0.35, -1.05, 0.2)
    target: tuple[float, float, float] = (0.0, 0.0, -0.05)


class Domain:
    """Base of every domain: override what the domain offers.

    Attributes
    ----------
    name : str
        What ``system.kind`` names.
    description : str
        One line.
    plants : tuple of str
        The plant kinds it runs on (``analytic`` always: RK4 on its f_i).
    system_keys, plant_keys : type or None
        Frozen dataclasses of the keys it adds to ``[system]`` and ``[plant]``
        (:func:`fadi_mj.keys.key`).
    runs_code : bool
        True where building it runs Python named in the scenario (needs ``--trust-code``).
    """

    name = ""
    description = ""
    plants: tuple[str, ...] = ("analytic",)
    system_keys: type | None = None
    plant_keys: type | None = None
    runs_code = False

    def matches(self, kind: str) -> bool:
        """Whether ``system.kind = kind`` names this domain."""
        return kind == self.name

    def models(self, spec: Any, source: str) -> tuple[Model, Model]:
        """(nominal, true) models of a scenario spec; the true one reads ``plant.constants``
        over ``system.constants``. Raise ``ValueError("key: message")`` naming the scenario key
        (``system.constants.M``) for a bad value."""
        raise NotImplementedError

    def make_plant(self, kind: str, scenario: Any) -> Any:
        """A plant of ``kind`` other than ``analytic`` (see :mod:`fadi_mj.plants.base`)."""
        raise ValueError(f"plant.kind: {kind!r} is not available for system "
                         f"{self.name!r} (it runs on {', '.join(self.plants)})")

    def analytic_plant(self, scenario: Any) -> Any:
        """The domain's own ``analytic`` plant, or None for the general one (RK4 on the true
        system's f_i, :class:`fadi_mj.plants.analytic.AnalyticPlant`)."""
        return None

    def analytic_extras(self, true: Model) -> tuple[dict[str, tuple[str, ...]], Any,
                                                    Sequence[float]] | None:
        """Extra streams of the analytic plant: (labels, template, constants) or None."""
        return None

    def view(self, meta: Mapping[str, Any]) -> View | None:
        """What the recording draws beyond the general streams, for a run with ``meta``."""
        return None

    def scene_model(self, scenario: Any) -> Any:
        """The compiled ``mujoco.MjModel`` the recording's 3D scene draws (the MuJoCo plant's
        model with the true constants; the analytic plant's runs are posed in it from their
        own state), or None for a system without one."""
        return None

    def analysis(self, scenario: Any) -> dict[str, Any] | None:
        """Domain-specific numbers for ``fadi-mj compare`` (JSON-ready), with a ``summary``
        line; None where there are none."""
        return None
