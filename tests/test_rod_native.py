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


@pytest.mark.parametrize(
    ("force", "factor"),
    [((1.0, 0.0, 0.2), 0.002), ((0.8, 0.6, 0.0), 0.01), ((0.3, -1.2, 0.4), 0.005)],
)
def test_multiple_shooting_matches_numba_bit_for_bit(force, factor):
    """Lateral tip forces of about 1 N: multiple shooting (several segments), one Newton call on
    each backend from the same unknowns (a continuation step from the unloaded tube). The
    second case differed while numba's rotation update went through BLAS (found by a fuzz run:
    3.5 % of random rotation vectors); both now multiply 3 x 3 matrices in one fixed order."""
    rod = RodModel(CONFIG)
    loads = [PointLoad.at(CONFIG, "tip", force=force)]
    layout = rod._layout(loads)
    bounds = rod._segment_bounds(layout)
    assert len(bounds) > 3
    problem = _problem(rod, layout, factor, False)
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


def test_exp_rotation_in_a_fixed_order():
    """numba's rotation update against the same products written out in the C's order, in
    Python floats (math.sin and cos are the C library's, as in both kernels)."""
    import math

    rng = np.random.default_rng(0)
    for phi in rng.normal(scale=0.5, size=(2000, 3)).tolist():
        t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
        h = [[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]]
        expected = [
            [
                (1.0 if i == j else 0.0)
                + a * h[i][j]
                + b * ((h[i][0] * h[0][j] + h[i][1] * h[1][j]) + h[i][2] * h[2][j])
                for j in range(3)
            ]
            for i in range(3)
        ]
        assert numba_kernels._exp_rotation(np.array(phi)).tolist() == expected


def test_a_singular_frame_gives_no_phase_on_either_backend():
    ys = np.zeros((5, 3, 3))
    zs = np.zeros((5, 3, 3))
    ys[:] = np.eye(3)
    ys[3] = 0.0  # Y + iZ singular at node 3
    for kernels in (numba_kernels, _native):
        phase, max_step = kernels.cayley_phase(ys, zs, 1.0)
        assert max_step == np.inf
        assert np.isnan(phase[:3]).all()
    # the stability test reads it as unresolved (refine) or not shown stable, never raises
    from catheter_prbm.rod.model import cayley_crossings

    nodes = np.linspace(0.0, CONFIG.length, 5)
    assert cayley_crossings(ys, zs, nodes, resolved_only=True) is None
    stability = cayley_crossings(ys, zs, nodes)
    assert not stability.stable and stability.margin == 0.0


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
    # shapes the C would read or write past (found by a review; each crashed the process)
    with pytest.raises(ValueError, match="w: shape"):
        _native.newton(np.zeros(5), *problem, rod._scale, 1e-10, 5, traj)
    with pytest.raises(ValueError, match="scale: shape"):
        _native.newton(np.zeros(6), *problem, rod._scale[:3], 1e-10, 5, traj)
    with pytest.raises(ValueError, match="res, jac"):
        _native.shoot(np.zeros(6), *problem, np.empty(3), np.empty((6, 6)), np.empty((0, 18)))
    with pytest.raises(ValueError, match="y_tip: shape"):
        ys = np.empty((len(layout.nodes), 3, 3))
        _native.jacobi_fields(traj[-1][:9], *problem, ys, ys.copy())
    bad_index = problem[1].copy()
    bad_index[3] = 10**12
    with pytest.raises(ValueError, match=r"load_index: values in \[-1, 1\)"):
        _native.newton(np.zeros(6), problem[0], bad_index, *problem[2:], rod._scale, 1e-10, 5, traj)
    with pytest.raises(ValueError, match="nodes: a 1-D array"):
        _native.newton(np.zeros(6), np.empty(0), np.empty(0, np.int64), *problem[2:],
                       rod._scale, 1e-10, 5, np.empty((0, 18)))  # fmt: skip
    with pytest.raises(ValueError, match="Fw, Mw"):
        _native.newton(np.zeros(6), *problem[:2], np.zeros((2, 3)), *problem[3:], rod._scale,
                       1e-10, 5, traj)  # fmt: skip
    unknowns = rod._unloaded(layout)
    bounds = np.array([0, 50, 10**9])
    with pytest.raises(ValueError, match="bounds: increasing"):
        _native.newton_segments(bounds, np.tile(np.eye(3).ravel(), (2, 1)), np.zeros((2, 6)),
                                *problem, rod._scale, 1e-10, 5, traj)  # fmt: skip
    assert len(unknowns.bounds) == 2  # (single shooting here)


def test_custom_flags_keep_strict_arithmetic(tmp_path):
    """$CATHETER_PRBM_CFLAGS with -march=native (FMA on this CPU) still gives numba's bits:
    -ffp-contract=off is added to any flags."""
    import json
    import os
    import subprocess
    import sys

    probe = (
        "import json\n"
        "from catheter_prbm import PointLoad, RodModel, default_config\n"
        "from catheter_prbm.rod import _native\n"
        "c = default_config()\n"
        "s = RodModel(c).solve([PointLoad.at(c, 'tip', force=(3e-3, 1e-3, -2e-3))])\n"
        "print(json.dumps([_native.backend().__name__, s.states.tolist()]))\n"
    )
    results = []
    for kernels, flags in (("numba", ""), ("c", "-O3 -march=native")):
        env = {
            **os.environ,
            "CATHETER_PRBM_CACHE": str(tmp_path),
            "CATHETER_PRBM_CFLAGS": flags,
            "CATHETER_PRBM_ROD_KERNELS": kernels,
        }
        out = subprocess.run(
            [sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True
        ).stdout
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert results[1][0] == "catheter_prbm.rod._native"
    assert results[0][1] == results[1][1]
