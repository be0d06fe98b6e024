"""Coil actuation and the exact joint model of an exported MJCF, in MuJoCo.

``catheter-prbm export-mjcf`` (or :func:`catheter_prbm.prbm.mjcf.chain_mjcf`) writes the PRBM
as an MJCF whose ``<custom><text name="catheter_prbm">`` records the coils, the field and each
joint's springs. :class:`CoilDrive` reads that record from a compiled ``mujoco.MjModel`` and
supplies, as generalized forces [N m] on MuJoCo's degrees of freedom, what MuJoCo's own
elements do not express:

- **coil torques**: each coil set's magnetic moment ``m = N A I`` (per coil axis, in the coil
  frame; ``N A`` from the configuration) turned by the coil body's orientation in MuJoCo,
  ``tau = (R m) x B`` with B the world field, applied to the coil body (``mj_applyFT``);
- **the twist of rotation-vector joints**: MuJoCo's ball spring ``-k theta`` is the model's
  bending energy and an isotropic twist stiffness k; the model's twist stiffness is ``k_t``
  (``k G J / E I`` with torsion joints; a lock of 1e4 k without them), so the drive adds the
  generalized force of ``1/2 (k_t - k) theta_z^2``: ``-(k_t - k) theta_z J_l(theta)^-1 e_z``,
  theta the ball's rotation vector, J_l the left Jacobian of SO(3) (the transpose of the right
  Jacobian that maps theta's rate to the local angular velocity, MuJoCo's ball velocity).

With both, the MJCF rests at the package's statics (``Catheter.solve`` of the same chain) to
the rest tolerance (tested to 1e-8 m in any bending plane, with gravity in a z-up world).

Use it in a rollout (:meth:`CoilDrive.step`, :meth:`CoilDrive.rest`) or, for code that calls
``mj_step`` itself (``mujoco.viewer``), through MuJoCo's passive-force callback
(:meth:`CoilDrive.installed`)::

    import mujoco
    from catheter_prbm.mujoco import CoilDrive

    model = mujoco.MjModel.from_xml_path("catheter.xml")
    data = mujoco.MjData(model)
    drive = CoilDrive(model)
    drive.step(data, {"coil1": (0.0, 0.0, 0.3)}, nstep=2000)   # 2 s at 0.3 A
    print(data.site("tip").xpos)

Thread safety: a CoilDrive holds no per-call state; one may serve several MjData in several
threads. The passive callback is MuJoCo's, one per process: :meth:`CoilDrive.installed` chains
any callback already set and restores it on exit.

Requires the ``mujoco`` package (``pip install "catheter-prbm[mujoco]"``).
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from ._currents import current_vector
from .errors import ConfigError, ConvergenceError
from .prbm.mjcf import METADATA_NAME, METADATA_VERSION

try:
    import mujoco as _mujoco
except ImportError as error:  # pragma: no cover - exercised only without mujoco
    raise ImportError(
        "catheter_prbm.mujoco needs the mujoco package: pip install 'catheter-prbm[mujoco]'"
    ) from error

CurrentsLike = Mapping[str, Sequence[float] | np.ndarray] | Sequence[float] | np.ndarray | None
Schedule = CurrentsLike | Callable[[float], CurrentsLike]

# Below this |theta|^2 [rad^2] the ratio e of J_l^-1 takes its Taylor series (error below 1e-17
# there): its closed form loses its digits to cancellation near 0.
_SERIES_BELOW = 1e-4


class CoilDrive:
    """The coils and exact joint springs of an exported catheter MJCF, for one MjModel.

    Parameters
    ----------
    model : mujoco.MjModel
        Compiled from an MJCF written by this package (format version 2 or later), alone or
        included in a larger model.
    prefix : str, optional
        The export's name prefix; needed only when the model holds several catheters
        (default: that of the model's one ``catheter_prbm`` record).

    Raises
    ------
    ConfigError
        The model carries no (or an older) ``catheter_prbm`` record, several and no
        ``prefix``, or the record names a body or joint the model does not have.
    """

    def __init__(self, model: Any, prefix: str | None = None) -> None:
        self.model = model
        meta = _metadata(model, prefix)
        self.prefix: str = str(meta.get("prefix", ""))
        self.metadata: dict[str, Any] = meta
        self.coils: tuple[str, ...] = tuple(coil["name"] for coil in meta["coils"])
        self._bodies = [
            _id(model, _mujoco.mjtObj.mjOBJ_BODY, self.prefix + coil["body"])
            for coil in meta["coils"]
        ]
        self._moments = np.array(
            [coil["moment_per_ampere"] for coil in meta["coils"]], dtype=float
        ).reshape(-1, 3)
        self._limits = np.repeat([float(coil["max_current"]) for coil in meta["coils"]], 3)
        self.field = np.array(meta["field"], dtype=float)
        self.field.setflags(write=False)
        self.world_from_package = np.array(meta["world_from_package"], dtype=float)
        self.world_from_package.setflags(write=False)
        qpos, dofs, extra = [], [], []
        for spring in meta["joints"]:
            joint = _id(model, _mujoco.mjtObj.mjOBJ_JOINT, self.prefix + spring["name"])
            if spring["type"] != "ball":
                continue
            difference = float(spring["twist_stiffness"]) - float(spring["stiffness"])
            if difference != 0.0:
                qpos.append(int(model.jnt_qposadr[joint]))
                dofs.append(int(model.jnt_dofadr[joint]))
                extra.append(difference)
        self._balls = tuple(zip(qpos, dofs, extra, strict=True))
        self._field = tuple(float(v) for v in self.field)

    # ------------------------------------------------------------------------------------------

    def current_vector(self, currents: CurrentsLike) -> np.ndarray:
        """Currents as one vector (x, y, z of each coil set in the record's order) [A].

        Parameters
        ----------
        currents : mapping of coil set name to 3 floats, or array (3 n_coils,), or None
            [A]; unnamed sets (and None) carry none.

        Raises
        ------
        ConfigError
            Unknown coil set, not 3 finite real numbers, or beyond the set's ``max_current``.
        """
        return current_vector(currents, self.coils, self._limits)

    def coil_torques(self, data: Any, currents: CurrentsLike) -> np.ndarray:
        """World torques ``(R m) x B`` on the coil bodies, shape (n_coils, 3) [N m], at the
        orientations in ``data`` (kinematics must be current: after ``mj_step1``,
        ``mj_forward`` or ``mj_kinematics``)."""
        moments = (self._moments * self.current_vector(currents).reshape(-1, 3)).tolist()
        bx, by, bz = self._field
        torques = []
        for body, (mx, my, mz) in zip(self._bodies, moments, strict=True):
            r = data.xmat[body].tolist()  # row-major R of the coil frame
            x = r[0] * mx + r[1] * my + r[2] * mz
            y = r[3] * mx + r[4] * my + r[5] * mz
            z = r[6] * mx + r[7] * my + r[8] * mz
            torques.append((y * bz - z * by, z * bx - x * bz, x * by - y * bx))
        return np.array(torques).reshape(-1, 3)

    def twist_forces(self, data: Any) -> np.ndarray:
        """The generalized forces that make the ball joints' twist the model's, shape (nv,)
        [N m]: ``-(k_t - k) theta_z J_l(theta)^-1 e_z`` on each ball's three dofs."""
        out = np.zeros(self.model.nv)
        qpos = data.qpos
        for address, dof, extra in self._balls:
            w, x, y, z = qpos[address : address + 4].tolist()
            if w < 0.0:  # the short way round
                w, x, y, z = -w, -x, -y, -z
            sine = math.sqrt(x * x + y * y + z * z)  # |q| sin(t / 2): no need to normalise
            scale = 2.0 * math.atan2(sine, w) / sine if sine > 0.0 else 0.0
            x, y, z = scale * x, scale * y, scale * z  # theta, the rotation vector [rad]
            out[dof : dof + 3] = _twist_force(x, y, z, extra)
        return out

    def forces(
        self,
        data: Any,
        currents: CurrentsLike = None,
        point_loads: Sequence[tuple[str, Sequence[float], Sequence[float]]] = (),
    ) -> np.ndarray:
        """Generalized forces, shape (nv,) [N m], at the state in ``data`` (kinematics current):
        the coil torques of ``currents``, the twist correction and any ``point_loads``.

        Parameters
        ----------
        data : mujoco.MjData
        currents : see :meth:`current_vector`
        point_loads : sequence of (site name, force (3,) [N], moment (3,) [N m])
            World-fixed loads at the model's sites (``coil1``, ``coil2``, ``tip``, without the
            prefix), world frame.
        """
        model = self.model
        out = self.twist_forces(data)
        zero = np.zeros(3)
        for body, torque in zip(self._bodies, self.coil_torques(data, currents), strict=True):
            if torque.any():
                _mujoco.mj_applyFT(model, data, zero, torque, data.xpos[body], body, out)
        for name, force, moment in point_loads:
            site = _id(model, _mujoco.mjtObj.mjOBJ_SITE, self.prefix + name)
            _mujoco.mj_applyFT(
                model,
                data,
                np.asarray(force, dtype=float),
                np.asarray(moment, dtype=float),
                data.site_xpos[site].copy(),
                int(model.site_bodyid[site]),
                out,
            )
        return out

    def step(
        self,
        data: Any,
        currents: Schedule = None,
        nstep: int = 1,
        point_loads: Sequence[tuple[str, Sequence[float], Sequence[float]]] = (),
    ) -> None:
        """Advance ``data`` by ``nstep`` MuJoCo steps under the coils' torques.

        Parameters
        ----------
        data : mujoco.MjData
        currents : currents (see :meth:`current_vector`) or a callable of the simulation time
            [s] returning them (a current schedule, evaluated at every step)
        nstep : int
            Steps of ``model.opt.timestep``.
        point_loads : see :meth:`forces`

        What the caller put in ``data.qfrc_applied`` stays applied (and is left as it was).
        """
        schedule = currents if callable(currents) else None
        for _ in range(int(nstep)):
            _mujoco.mj_step1(self.model, data)
            now = schedule(float(data.time)) if schedule is not None else currents
            extra = self.forces(data, now, point_loads)  # type: ignore[arg-type]
            data.qfrc_applied[:] += extra
            try:
                _mujoco.mj_step2(self.model, data)
            finally:
                data.qfrc_applied[:] -= extra

    def rest(
        self,
        data: Any,
        currents: CurrentsLike = None,
        point_loads: Sequence[tuple[str, Sequence[float], Sequence[float]]] = (),
        velocity_tolerance: float = 1e-12,
        max_steps: int = 500_000,
    ) -> int:
        """Step until every joint rate is below ``velocity_tolerance`` [rad/s] (after at
        least 100 steps); returns the steps taken.

        Raises
        ------
        ConvergenceError
            Not at rest after ``max_steps``, or the state became non-finite.
        """
        chunk = 100
        warnings = int(data.warning[_mujoco.mjtWarning.mjWARN_BADQACC].number)
        velocity = np.abs(np.asarray(data.qvel))  # reported if max_steps allows no chunk
        for done in range(0, int(max_steps), chunk):
            self.step(data, currents, chunk, point_loads)
            velocity = np.abs(np.asarray(data.qvel))
            unstable = int(data.warning[_mujoco.mjtWarning.mjWARN_BADQACC].number) > warnings
            if unstable or not np.isfinite(velocity).all() or not np.isfinite(data.qpos).all():
                raise ConvergenceError(
                    "MuJoCo's simulation became unstable (non-finite accelerations)",
                    {"steps": done + chunk, "time": float(data.time)},
                )
            if velocity.max(initial=0.0) < velocity_tolerance:
                return done + chunk
        raise ConvergenceError(
            "MuJoCo did not come to rest",
            {"steps": int(max_steps), "max_joint_rate": float(velocity.max(initial=0.0))},
        )

    @contextlib.contextmanager
    def installed(self, currents: Schedule = None) -> Iterator[PassiveDrive]:
        """Apply the drive inside every ``mj_step`` / ``mj_forward`` of this model (MuJoCo's
        passive-force callback), e.g. for ``mujoco.viewer``; yields a :class:`PassiveDrive`
        whose ``currents`` may be changed while it runs. Other models go to any callback that
        was set before, which is restored on exit."""
        handle = PassiveDrive(self, currents)
        previous = _mujoco.get_mjcb_passive()
        model = self.model

        address = getattr(model, "_address", None)

        def passive(m: Any, d: Any) -> None:
            # the same model, also when a caller (a viewer) hands MuJoCo's pointer in a new
            # wrapper
            if m is model or (address is not None and getattr(m, "_address", None) == address):
                d.qfrc_passive[:] += handle.forces(d)
            elif previous is not None:
                previous(m, d)

        _mujoco.set_mjcb_passive(passive)
        try:
            yield handle
        finally:
            _mujoco.set_mjcb_passive(previous)


class PassiveDrive:
    """The currents a :meth:`CoilDrive.installed` callback applies; set :attr:`currents`
    (validated, thread-safe) while the simulation runs."""

    def __init__(self, drive: CoilDrive, currents: Schedule) -> None:
        self._drive = drive
        self._lock = threading.Lock()
        self._currents: Schedule = None
        self.currents = currents

    @property
    def currents(self) -> Schedule:
        """The applied currents (see :meth:`CoilDrive.current_vector`) or schedule."""
        return self._currents

    @currents.setter
    def currents(self, value: Schedule) -> None:
        if not callable(value):
            value = self._drive.current_vector(value)
        with self._lock:
            self._currents = value

    def forces(self, data: Any) -> np.ndarray:
        """The drive's generalized forces at ``data`` [N m], shape (nv,)."""
        with self._lock:
            currents = self._currents
        if callable(currents):
            currents = currents(float(data.time))
        return self._drive.forces(data, currents)


def _twist_force(x: float, y: float, z: float, extra: float) -> tuple[float, float, float]:
    """``-extra theta_z J_l(theta)^-1 e_z`` for ``theta = (x, y, z)`` [rad], ``extra = k_t -
    k`` [N m/rad].

    ``J_l^-1 = I - 1/2 theta^ + e theta^2`` with ``e = (1 - t sin t / (2 (1 - cos t))) / t^2``
    (its series ``1/12 + t^2/720 + t^4/30240`` below :data:`_SERIES_BELOW`, where the closed
    form cancels), ``t = |theta|``; ``theta^ e_z = theta x e_z = (y, -x, 0)`` and
    ``theta^2 e_z = theta_z theta - t^2 e_z``.
    """
    s = x * x + y * y + z * z
    if s < _SERIES_BELOW:
        e = 1.0 / 12.0 + s / 720.0 + s * s / 30240.0
    else:
        t = math.sqrt(s)
        e = (1.0 - t * math.sin(t) / (2.0 * (1.0 - math.cos(t)))) / s
    f = -extra * z
    return (f * (-0.5 * y + e * z * x), f * (0.5 * x + e * z * y), f * (1.0 + e * z * z - e * s))


def _id(model: Any, kind: Any, name: str) -> int:
    index = int(_mujoco.mj_name2id(model, kind, name))
    if index < 0:
        raise ConfigError(
            f"the catheter_prbm record names {name!r}, which the MuJoCo model does not have"
        )
    return index


def _metadata(model: Any, prefix: str | None) -> dict[str, Any]:
    """The JSON of the model's ``<custom><text name="<prefix>catheter_prbm">``."""
    text = _mujoco.mjtObj.mjOBJ_TEXT
    if prefix is None:
        names = [_mujoco.mj_id2name(model, text, i) or "" for i in range(model.ntext)]
        found = [i for i, name in enumerate(names) if name.endswith(METADATA_NAME)]
        if len(found) > 1:
            raise ConfigError(
                f"model: {len(found)} catheter_prbm records ("
                f"{', '.join(names[i] for i in found)}); give the prefix of the one to drive"
            )
        index = found[0] if found else -1
    else:
        index = int(_mujoco.mj_name2id(model, text, prefix + METADATA_NAME))
    if index < 0:
        raise ConfigError(
            f"model: no <custom><text name='{prefix or ''}catheter_prbm'>; expected an MJCF "
            "written by catheter-prbm export-mjcf"
        )
    start, size = int(model.text_adr[index]), int(model.text_size[index])
    raw = bytes(model.text_data[start : start + size]).split(b"\0", 1)[0]
    try:
        meta = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ConfigError(f"model: the catheter_prbm record is not JSON ({error})") from None
    if not isinstance(meta, dict) or int(meta.get("version", 1)) < METADATA_VERSION:
        raise ConfigError(
            "model: the catheter_prbm record predates coil actuation; export the MJCF again "
            "with this version of catheter-prbm"
        )
    return meta
