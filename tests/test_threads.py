"""Thread safety: every public solve, batch, Jacobian, derivative and currents_for called from
4 threads on shared objects, 3 repetitions, gives exactly the serial results.

Exact means equal to 1e-15 (the issue's bound): each call is a deterministic sequence of the
same floating-point operations on its own buffers, so anything but bitwise equality would be
a buffer shared between calls.
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from catheter_prbm import Catheter, PointLoad
from catheter_prbm.prbm import PrbmModel
from catheter_prbm.prbm.joints import RotationVector

THREADS = 4
REPETITIONS = 3
EXACT = 1e-15


def concurrently(function, items):
    with ThreadPoolExecutor(THREADS) as pool:
        return list(pool.map(function, items))


def assert_same(serial, parallel):
    assert len(serial) == len(parallel)
    for a, b in zip(serial, parallel, strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=0, atol=EXACT)


@pytest.fixture(scope="module")
def catheter():
    return Catheter()


@pytest.fixture(scope="module")
def currents():
    rng = np.random.default_rng(1)
    return [rng.uniform(-0.25, 0.25, 6) for _ in range(60)]


def test_prbm_solve_from_threads(config):
    """The issue's reproduction: 400 planar solves of a tip force and a coil moment."""
    model = PrbmModel(config)
    rng = np.random.default_rng(0)
    cases = [
        [
            PointLoad.at(config, "tip", force=(rng.uniform(-8e-3, 8e-3), 0, 0)),
            PointLoad.at(config, "coil1", moment=(0, rng.uniform(-3e-4, 3e-4), 0)),
        ]
        for _ in range(400)
    ]
    serial = [model.solve(case).positions for case in cases]
    for _ in range(REPETITIONS):
        assert_same(serial, concurrently(lambda case: model.solve(case).positions, cases))


def test_prbm_solve_batch_and_derivatives_from_threads(config):
    model = PrbmModel(config, joint=RotationVector(torsion=True))
    rng = np.random.default_rng(2)
    cases = [
        [PointLoad.at(config, "tip", force=tuple(rng.uniform(-4e-3, 4e-3, 3)))] for _ in range(48)
    ]
    batches = [cases[i : i + 6] for i in range(0, len(cases), 6)]
    serial = [model.solve_batch(batch).positions for batch in batches]
    solutions = [model.solve(case) for case in cases[:12]]

    def derivative(index):
        return model.derivatives(solutions[index], cases[index])["loads"]

    serial_derivatives = [derivative(i) for i in range(12)]
    for _ in range(REPETITIONS):
        assert_same(serial, concurrently(lambda b: model.solve_batch(b).positions, batches))
        assert_same(serial_derivatives, concurrently(derivative, range(12)))


def test_catheter_solve_and_jacobian_from_threads(catheter, currents):
    serial = [catheter.solve(c).tip_position for c in currents]
    states = [catheter.solve(c) for c in currents]
    serial_jacobians = [catheter.actuation_jacobian(s) for s in states]
    serial_frames = [catheter.frame_jacobians(s)["tip"] for s in states]
    for _ in range(REPETITIONS):
        assert_same(serial, concurrently(lambda c: catheter.solve(c).tip_position, currents))
        assert_same(serial_jacobians, concurrently(catheter.actuation_jacobian, states))
        assert_same(
            serial_frames, concurrently(lambda s: catheter.frame_jacobians(s)["tip"], states)
        )


def test_currents_for_from_threads(catheter, currents):
    """Used to kill the process (IPOPT and MUMPS entered from several threads)."""
    targets = [catheter.solve(c).tip_position for c in currents[:16]]

    def reach(target):
        result = catheter.currents_for(target)
        return np.concatenate([*result.currents.values(), [result.error]])

    serial = [reach(t) for t in targets]
    for _ in range(REPETITIONS):
        assert_same(serial, concurrently(reach, targets))


def test_rod_from_threads(config, rod):
    rng = np.random.default_rng(3)
    cases = [
        [
            PointLoad.at(config, "tip", force=tuple(rng.uniform(-5e-3, 5e-3, 3))),
            PointLoad.at(config, "coil1", moment=tuple(rng.uniform(-1e-4, 1e-4, 3))),
        ]
        for _ in range(24)
    ]
    serial = [rod.solve(case).position(config.length) for case in cases]
    for _ in range(REPETITIONS):
        assert_same(serial, concurrently(lambda c: rod.solve(c).position(config.length), cases))
