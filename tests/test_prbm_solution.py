"""PrbmSolution built from the compiled driver's output on first read: the same values as the
eager path, read-only, and the same for threads that read one solution at once."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from catheter_prbm import PointLoad, default_config
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import Planar, RotationVector

CASES = [
    [PointLoad(s=0.06, force=(0.005, 0.0, 0.0))],  # direct
    [PointLoad(s=0.06, force=(1e-3, 0.0, -9e-3))],  # beyond the Euler load: continued
    [PointLoad(s=0.0375, moment=(0.0, 4e-4, 0.0))],  # a large rotation
]


@pytest.fixture(scope="module")
def model():
    return PrbmModel(default_config(), joint=Planar())


@pytest.mark.parametrize("index", range(len(CASES)))
def test_driver_solution_equals_the_eager_one(model, index):
    """solve() without a warm start reads the driver's output lazily; a zero warm start takes
    the eager path (PrbmStatics.solve) through the same driver: the values agree bit for bit."""
    lazy = model.solve(CASES[index])
    eager = model.solve(CASES[index], warm_start=np.zeros(model.chain.n_dofs))
    assert lazy._output is not None and eager._output is None
    np.testing.assert_array_equal(lazy.angles, eager.angles)
    np.testing.assert_array_equal(lazy.positions, eager.positions)
    np.testing.assert_array_equal(lazy.rotations, eager.rotations)
    assert lazy.stability == eager.stability
    assert lazy.residual == eager.residual
    assert lazy.diagnostics == eager.diagnostics
    np.testing.assert_array_equal(lazy.tangent("tip"), eager.tangent("tip"))
    if index < 2:  # the first two cases take one path each
        assert lazy.diagnostics["method"] == ("newton", "continuation")[index]


def test_spatial_driver_solution_equals_the_eager_one():
    """The rotation-vector chain under a tip force turned 45 deg about the tube axis and a
    coil moment in another plane: the lazy and the eager solution agree bit for bit."""
    spatial = PrbmModel(default_config(), joint=RotationVector())
    f = 0.005 / math.sqrt(2.0)
    loads = [
        PointLoad(s=0.06, force=(f, f, 0.0)),
        PointLoad(s=0.0225, moment=(-1e-4, 2e-4, 0.0)),
    ]
    lazy = spatial.solve(loads)
    eager = spatial.solve(loads, warm_start=np.zeros(spatial.chain.n_dofs))
    assert lazy._output is not None and eager._output is None
    np.testing.assert_array_equal(lazy.angles, eager.angles)
    np.testing.assert_array_equal(lazy.positions, eager.positions)
    np.testing.assert_array_equal(lazy.rotations, eager.rotations)
    assert (lazy.stability, lazy.residual) == (eager.stability, eager.residual)
    assert lazy.diagnostics == eager.diagnostics
    assert abs(lazy.positions[-1, 1]) > 1e-4  # it bent out of the xz-plane


def test_solution_attributes_are_read_only(model):
    solution = model.solve(CASES[0])
    for name in ("angles", "positions", "chain", "stability", "residual", "diagnostics"):
        with pytest.raises(AttributeError):
            setattr(solution, name, None)


def test_threads_reading_one_solution_see_the_same_values(model):
    """Eight threads read every attribute of fresh solutions at once (first reads race)."""
    reference = model.solve(CASES[1], warm_start=np.zeros(model.chain.n_dofs))
    for _ in range(20):
        solution = model.solve(CASES[1])
        barrier = threading.Barrier(8)
        seen: list[tuple] = []

        def read(solution=solution, barrier=barrier, seen=seen) -> None:
            barrier.wait()
            seen.append(
                (
                    solution.diagnostics["method"],
                    solution.stability,
                    solution.residual,
                    solution.rotations.copy(),
                    solution.positions.copy(),
                    solution.angles.copy(),
                )
            )

        threads = [threading.Thread(target=read) for _ in range(8)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert len(seen) == 8
        for method, stability, residual, rotations, positions, angles in seen:
            assert method == "continuation" and stability == reference.stability
            assert residual == reference.residual
            np.testing.assert_array_equal(angles, reference.angles)
            np.testing.assert_array_equal(positions, reference.positions)
            np.testing.assert_array_equal(rotations, reference.rotations)
