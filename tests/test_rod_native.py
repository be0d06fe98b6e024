"""The rod's C kernels (``rod/_native.c``), built into the package when it is installed and
loaded without a run-time compiler: their results on Tables II and IV against those the kernels
gave when they were compiled at run time (-O1; now -O3, both with strict IEEE arithmetic), the
rotation update's fixed order, singular and overflowing inputs, threads, and the checks that
keep bad arrays from the C."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from catheter_prbm import ConvergenceError, PointLoad, RodModel, default_config
from catheter_prbm.loads import DipoleLoad
from catheter_prbm.rod import _native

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


def test_a_singular_frame_gives_no_phase():
    ys = np.zeros((5, 3, 3))
    zs = np.zeros((5, 3, 3))
    ys[:] = np.eye(3)
    ys[3] = 0.0  # Y + iZ singular at node 3
    phase, max_step = _native.cayley_phase(ys, zs, 1.0)
    assert max_step == np.inf
    assert np.isnan(phase[:3]).all()
    # the stability test reads it as unresolved (refine) or not shown stable, never raises
    from catheter_prbm.rod.model import cayley_crossings

    nodes = np.linspace(0.0, CONFIG.length, 5)
    assert cayley_crossings(ys, zs, nodes, resolved_only=True) is None
    stability = cayley_crossings(ys, zs, nodes)
    assert not stability.stable and stability.margin == 0.0


def test_overflowed_jacobi_fields_are_reported_not_returned():
    rod = RodModel(CONFIG)
    layout = rod._layout([PointLoad.at(CONFIG, "tip", force=(1e-3, 0.0, 0.0))])
    problem = _problem(rod, layout, 1.0, False)
    y_tip = np.zeros(18)
    y_tip[3:12] = np.eye(3).ravel()
    y_tip[15] = np.inf  # a state no field survives
    ys = np.empty((len(layout.nodes), 3, 3))
    assert _native.jacobi_fields(y_tip, *problem, ys, np.empty_like(ys)) == 1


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


def test_tables_ii_and_iv_are_the_run_time_kernels_results():
    """The installed kernels (-O3, strict IEEE) on the default catheter under Tables II and IV:
    the tip where the kernels compiled at run time (-O1) put it, to 1e-12 L (measured: the same
    bits), and the same cases without a stable equilibrium."""
    import json
    from pathlib import Path

    reference = json.loads((Path(__file__).parent / "data" / "rod_reference.json").read_text())
    rod = RodModel(CONFIG)
    length = CONFIG.length
    for case in reference["cases"]:
        loads = [PointLoad(e[0], tuple(e[1:4]), tuple(e[4:7]), e[7]) for e in case["loads"]]
        if case["tip"] is None:
            with pytest.raises(ConvergenceError):
                rod.solve(loads)
            continue
        solution = rod.solve(loads)
        assert np.abs(solution.position(length) - case["tip"]).max() <= 1e-12 * length
        np.testing.assert_allclose(
            solution.rotation(length).ravel(), case["rotation"], rtol=0, atol=1e-12
        )


def test_the_library_is_the_installed_extension():
    """Loaded from the package (built by pip), not compiled into a cache at run time."""
    import importlib.util

    spec = importlib.util.find_spec("catheter_prbm.rod._rodlib")
    assert spec is not None and spec.origin.endswith(".so")
    assert _native.backend() is _native
