"""The rod's C kernels (``rod/_native.c``) against its numba kernels, the independent
implementation they were ported from (issue 12: the C compiles in ~2 s where numba took ~15 s).

Both follow the same operation order under strict IEEE arithmetic (no fused multiply-adds, no
reassociation), so the comparison is bit for bit: equality, not a tolerance. Loads cover every
kind the kernels take (world, body-fixed, magnetic, the distributed weight), both rod models,
single and multiple shooting, and the stability kernels."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from catheter_prbm import PointLoad, RodModel, default_config
from catheter_prbm.loads import DipoleLoad
from catheter_prbm.rod import _kernels as numba_kernels
from catheter_prbm.rod import _native

pytestmark = pytest.mark.skipif(_native.library() is None, reason="no C compiler")

CONFIG = default_config()


def _cases():
    c = CONFIG
    coil = c.arc_length("coil1")
    return {
        "tip force 3D": [PointLoad.at(c, "tip", force=(3e-3, 1e-3, -2e-3))],
        "moments and forces": [
            PointLoad.at(c, "coil1", moment=(1e-4, -2e-4, 3e-5)),
            PointLoad.at(c, "tip", force=(0.0, 2e-3, 1e-3)),
        ],
        "follower": [PointLoad.at(c, "tip", force=(1e-3, 0.0, -2e-3), frame="body")],
        "dipoles": [
            DipoleLoad(s=coil, dipole=(0.0, 0.0, 4e-5), field=(3.0, 0.5, 0.0)),
            DipoleLoad(s=c.arc_length("tip"), dipole=(2e-5, 0.0, 0.0), field=(3.0, 0.5, 0.0)),
        ],
    }


def _problem(rod, layout, factor, cosserat):
    return (
        layout.nodes,
        layout.load_index,
        *layout.loads(factor),
        rod._binv,
        rod._cinv,
        cosserat,
    )


@pytest.mark.parametrize("cosserat", [False, True])
@pytest.mark.parametrize("name", list(_cases()))
def test_single_shooting_and_stability_kernels_match_numba_bit_for_bit(name, cosserat):
    rod = RodModel(CONFIG)
    weight = np.array([0.0, 0.0, -2e-3])  # a distributed force [N/m]
    layout = rod._layout(_cases()[name], distributed=weight)
    for factor in (0.4, 1.0):
        problem = _problem(rod, layout, factor, cosserat)
        results = []
        for kernels in (numba_kernels, _native):
            w = np.zeros(6)
            traj = np.empty((len(layout.nodes), 18))
            status = kernels.newton(w, *problem, rod._scale, 1e-10, 40, traj)
            ys = np.empty((len(layout.nodes), 3, 3))
            zs = np.empty_like(ys)
            fields = kernels.jacobi_fields(traj[-1].copy(), *problem, ys, zs)
            phase = kernels.cayley_phase(ys, zs, 1.0)
            between = kernels.advance(traj[5], 0.37e-3, layout.fd, rod._binv, rod._cinv, cosserat)
            res = np.empty(6)
            jac = np.empty((6, 6))
            kernels.shoot(np.arange(6) * 1e-4, *problem, res, jac, np.empty((0, 18)))
            results.append((status, w, traj, fields, ys, zs, *phase, between, res, jac))
        assert results[0][0][0] == 0  # converged
        for a, b in zip(*results, strict=True):
            assert np.array_equal(np.asarray(a), np.asarray(b)), name


def test_multiple_shooting_matches_numba_bit_for_bit():
    """A 1 N lateral tip force: multiple shooting (several segments), solved through the model
    on each backend, and one Newton call on each from the same unknowns."""
    rod = RodModel(CONFIG)
    loads = [PointLoad.at(CONFIG, "tip", force=(1.0, 0.0, 0.2))]
    layout = rod._layout(loads)
    bounds = rod._segment_bounds(layout)
    assert len(bounds) > 3
    problem = _problem(rod, layout, 0.002, False)  # a continuation step from the unloaded
    results = []
    for kernels in (numba_kernels, _native):
        unknowns = rod._unloaded(layout)
        traj = np.empty((len(layout.nodes), 18))
        status = kernels.newton_segments(
            unknowns.bounds, unknowns.rotations, unknowns.wrenches, *problem, rod._scale,
            1e-10, 40, traj,
        )  # fmt: skip
        n = 6 + 9 * (len(bounds) - 2)
        res = np.empty(n)
        jac = np.empty((n, n))
        kernels.shoot_segments(
            unknowns.bounds, unknowns.rotations, unknowns.wrenches, *problem, res, jac, traj
        )
        results.append((status, unknowns.rotations, unknowns.wrenches, traj, res, jac))
    assert results[0][0][0] == 0
    for a, b in zip(*results, strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))


def test_the_model_solves_the_same_bits_on_either_backend(monkeypatch):
    loads = [PointLoad.at(CONFIG, "tip", force=(1.0, 0.0, 0.0))]  # multiple shooting
    loads_3d = _cases()["moments and forces"]
    solutions = []
    for backend in ("numba", "c"):
        monkeypatch.setenv("CATHETER_PRBM_ROD_KERNELS", backend)
        rod = RodModel(CONFIG)
        solutions.append([rod.solve(loads), rod.solve(loads_3d)])
    for a, b in zip(*solutions, strict=True):
        assert np.array_equal(a.states, b.states)
        assert a.stability == b.stability
        assert a.diagnostics == b.diagnostics
    assert _native.backend() is _native


def test_overflowed_jacobi_fields_are_reported_not_returned():
    rod = RodModel(CONFIG)
    layout = rod._layout([PointLoad.at(CONFIG, "tip", force=(1e-3, 0.0, 0.0))])
    problem = _problem(rod, layout, 1.0, False)
    y_tip = np.zeros(18)
    y_tip[3:12] = np.eye(3).ravel()
    y_tip[15] = np.inf  # a state no field survives
    for kernels in (numba_kernels, _native):
        ys = np.empty((len(layout.nodes), 3, 3))
        assert kernels.jacobi_fields(y_tip, *problem, ys, np.empty_like(ys)) == 1


def test_concurrent_calls_give_each_thread_its_own_answer():
    """The C kernels keep no state and release the GIL: 8 threads solving different loads at
    once get what each gets alone."""
    rod = RodModel(CONFIG)
    forces = [(1e-3 * (i + 1), 5e-4 * i, -1e-3) for i in range(8)]
    layouts = [rod._layout([PointLoad.at(CONFIG, "tip", force=f)]) for f in forces]

    def solve(layout):
        w = np.zeros(6)
        traj = np.empty((len(layout.nodes), 18))
        for _ in range(20):
            w[:] = 0.0
            _native.newton(w, *_problem(rod, layout, 1.0, False), rod._scale, 1e-10, 40, traj)
        return traj

    alone = [solve(layout) for layout in layouts]
    together: list[np.ndarray | None] = [None] * len(layouts)

    def run(i):
        together[i] = solve(layouts[i])

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(layouts))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for a, b in zip(alone, together, strict=True):
        assert np.array_equal(a, b)


def test_bad_arrays_are_refused_before_the_c_call():
    rod = RodModel(CONFIG)
    layout = rod._layout([PointLoad.at(CONFIG, "tip", force=(1e-3, 0.0, 0.0))])
    problem = _problem(rod, layout, 1.0, False)
    traj = np.empty((len(layout.nodes), 18))
    with pytest.raises(ValueError, match="w: a writeable C-contiguous float64"):
        _native.newton(np.zeros(6, dtype=np.float32), *problem, rod._scale, 1e-10, 5, traj)
    with pytest.raises(ValueError, match="traj: shape"):
        _native.newton(np.zeros(6), *problem, rod._scale, 1e-10, 5, traj[:-1])
    with pytest.raises(ValueError, match="ys: shape"):
        ys = np.empty((3, 3, 3))
        _native.jacobi_fields(traj[-1], *problem, ys, ys.copy())
    with pytest.raises(ValueError, match="load_index"):
        _native.newton(np.zeros(6), problem[0], problem[1][:-1], *problem[2:], rod._scale,
                       1e-10, 5, traj)  # fmt: skip
