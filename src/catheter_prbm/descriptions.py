"""The default catheter as model files, for tools outside this package.

The wheel ships the default catheter's identified PRBM (``catheter-prbm identify``, seed 0) in
a z-up world (the configured gravity along -z, :mod:`catheter_prbm.prbm.frames`):

- :data:`URDF_PATH`: the rotation-vector chain as ``export-urdf`` writes it (revolutes x and y
  per joint; URDF tools simulate it as the gimbal chain, see ``docs/prbm.md``);
- :data:`MJCF_PATH`: the rotation-vector chain with torsion joints as ``export-mjcf --torsion``
  writes it, the model ``Catheter()`` solves; drive it with
  :class:`catheter_prbm.mujoco.CoilDrive`.

The loaders follow the ``robot_descriptions`` convention::

    from catheter_prbm.descriptions import MJCF_PATH, load_mujoco
    model = load_mujoco()          # mujoco.MjModel

``scripts/update_default_prbm.py`` writes both files; a test keeps them equal to the
generators' output for the packaged parameters.
"""

from __future__ import annotations

from importlib.resources import files
from typing import Any

PACKAGE_PATH = str(files("catheter_prbm") / "data")
URDF_PATH = str(files("catheter_prbm") / "data" / "catheter_prbm.urdf")
MJCF_PATH = str(files("catheter_prbm") / "data" / "catheter_prbm.xml")


def load_mujoco() -> Any:
    """The MJCF compiled by MuJoCo (``mujoco.MjModel``; needs the ``mujoco`` package)."""
    import mujoco

    return mujoco.MjModel.from_xml_path(MJCF_PATH)


def load_pinocchio() -> Any:
    """The URDF as a Pinocchio model (``pinocchio.Model``)."""
    import pinocchio as pin

    return pin.buildModelFromUrdf(URDF_PATH)


def load_yourdfpy() -> Any:
    """The URDF as a ``yourdfpy.URDF`` (kinematics, visual scene)."""
    import yourdfpy

    return yourdfpy.URDF.load(URDF_PATH)


def generate() -> tuple[str, str]:
    """The texts of :data:`URDF_PATH` and :data:`MJCF_PATH` from the packaged parameters and
    the embedded default catheter."""
    from .config import default_config
    from .prbm import PrbmChain, load_params, urdf_from_chain
    from .prbm.joints import RotationVector
    from .prbm.mjcf import chain_mjcf

    config = default_config()
    parameters, topology = load_params(str(files("catheter_prbm") / "data" / "default_params.json"))
    urdf = PrbmChain.from_config(
        config, parameters, topology=topology or None, joint=RotationVector()
    )
    mjcf = urdf.with_joint(RotationVector(torsion=True))
    return (
        urdf_from_chain(urdf, config, frame="z-up"),
        chain_mjcf(mjcf, config, frame="z-up"),
    )
