"""Identification: objective (2a) and its smooth equivalent, the plan, determinism, hygiene
(logging, global RNG), the default run's acceptance, and the classic 3R tip-load check."""

import dataclasses
import json
import logging
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from catheter_prbm import ConfigError, PointLoad, RodModel, default_config
from catheter_prbm.config import IpoptSpec, PsoSpec, config_from_dict
from catheter_prbm.identify import identify, objective_2a, stages_for, topology_for
from catheter_prbm.identify.objective import (
    ReferenceData,
    pose_errors,
    rod_reference,
    smooth_form,
)
from catheter_prbm.identify.validate import validate_with_baseline
from catheter_prbm.prbm import PrbmModel, PrbmParameters, load_params
from catheter_prbm.prbm.joints import RotationVector

ROOT = Path(__file__).resolve().parents[1]


def small(config, **identify_changes):
    """The config with a small PSO/IPOPT budget (a few seconds per identification)."""
    spec = dataclasses.replace(
        config.identify,
        pso=PsoSpec(particles=8, iterations=6),
        ipopt=IpoptSpec(candidates=1, max_iterations=15),
        **identify_changes,
    )
    return dataclasses.replace(config, identify=spec)


def test_objective_2a_as_written():
    """Two cases, two points, hand-computed."""
    L = 0.05
    reference = ReferenceData(
        positions=np.zeros((2, 2, 3)), tangents=np.tile([0.0, 0.0, 1.0], (2, 2, 1))
    )
    positions = np.zeros((2, 2, 3))
    positions[0, 1] = [3e-3, 4e-3, 0.0]  # |dx| = 5 mm = 0.1 L
    tangents = np.tile([0.0, 0.0, 1.0], (2, 2, 1))
    tangents[1, 0] = [1.0, 0.0, 0.0]  # 90 degrees
    e_x, e_u = pose_errors(positions, tangents, reference, L)
    value = objective_2a(e_x, e_u, np.array([2.0, 3.0]), np.array([5.0, 7.0]))
    assert value == pytest.approx(3.0 * 0.1 + 5.0 * (np.pi / 2) / np.pi, rel=1e-15)


def test_objective_2a_in_the_l2_norm_as_written():
    """The same errors as the hand-computed l1 case, squared and summed under a root."""
    L = 0.05
    reference = ReferenceData(
        positions=np.zeros((2, 2, 3)), tangents=np.tile([0.0, 0.0, 1.0], (2, 2, 1))
    )
    positions = np.zeros((2, 2, 3))
    positions[0, 1] = [3e-3, 4e-3, 0.0]  # |dx| = 0.1 L
    tangents = np.tile([0.0, 0.0, 1.0], (2, 2, 1))
    tangents[1, 0] = [1.0, 0.0, 0.0]  # 90 degrees
    e_x, e_u = pose_errors(positions, tangents, reference, L)
    value = objective_2a(e_x, e_u, np.array([2.0, 3.0]), np.array([5.0, 7.0]), "l2")
    assert value == pytest.approx(np.sqrt(3.0 * 0.1**2 + 5.0 * 0.5**2), rel=1e-15)
    with pytest.raises(ValueError, match="norm = 'l3'"):
        objective_2a(e_x, e_u, np.ones(2), np.ones(2), "l3")


@pytest.mark.parametrize("planar", [False, True])
@pytest.mark.parametrize("norm", ["l1", "l2"])
def test_smooth_form_has_the_minimum_of_2a(norm, planar):
    """The NLP IPOPT solves: in l1, with the epigraph variables at the errors every constraint
    is active and the objective is (2a) exactly (positions, planar signed angles and spatial
    chord angles alike); in l2 the objective is the sum of squares under (2a)'s root."""
    rng = np.random.default_rng(0)
    count, points, L, eps = 6, 3, 0.06, 1e-6

    def unit(v):
        if planar:
            v[..., 1] = 0.0
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    ref_t = unit(rng.normal(size=(count, points, 3)))
    tangents = unit(ref_t + 0.05 * rng.normal(size=ref_t.shape))
    tangents[0, 0] = ref_t[0, 0]  # an exact match: the kink of (2a)
    reference = ReferenceData(rng.normal(size=(count, points, 3)) * 1e-3, ref_t)
    positions = reference.positions + rng.normal(size=(count, points, 3)) * 1e-4
    positions[1, 2] = reference.positions[1, 2]
    alpha, beta = np.array([1.0, 0.5, 2.0]), np.array([1.0, 1.0, 0.0])
    e_x, e_u = pose_errors(positions, tangents, reference, L)
    exact = float(objective_2a(e_x, e_u, alpha, beta, norm))
    px, pu = ca.SX.sym("x", 3, count * points), ca.SX.sym("u", 3, count * points)
    form = smooth_form(px, pu, reference, alpha, beta, L, eps, norm, planar)
    function = ca.Function("form", [px, pu, form.bounds], [form.objective, form.constraints])
    values = [positions.reshape(-1, 3).T, tangents.reshape(-1, 3).T]
    if norm == "l2":
        assert form.bounds.numel() == 0
        value = float(function(*values, np.zeros(0))[0])
        assert value == pytest.approx(exact**2, rel=1e-9 if planar else 1e-6)
        return
    size = form.bounds.numel()
    assert size == count * (np.count_nonzero(alpha) + np.count_nonzero(beta))
    # t at the errors (positions smoothed by eps): every constraint holds, those of the
    # positions and spatial angles with equality, and the objective is (2a) plus at most eps
    # per position term (exactly (2a) in the angles)
    t = np.concatenate([np.hypot(e_x[:, alpha > 0].ravel(), eps), e_u[:, beta > 0].ravel()])
    value, constraints = (np.asarray(v).ravel() for v in function(*values, t))
    n_x = count * np.count_nonzero(alpha)
    assert exact - 1e-15 <= value <= exact + n_x * alpha.max() * eps
    # a spatial angle's smoothed chord raises it by at most eps (at an exact match)
    assert np.all(constraints <= (1e-12 if planar else 1.01 * eps))
    active = constraints[:n_x] if planar else constraints
    assert np.all(np.abs(active) <= (1e-12 if planar else 1.01 * eps))
    t_at = t
    # and a t below its error breaks its constraint
    lower = t_at.copy()
    lower[0] *= 0.9
    assert np.asarray(function(*values, lower)[1]).ravel()[0] > 0


def test_default_plan_is_the_papers(config):
    topology = topology_for(config, 4)
    assert topology == {"coil1": 2, "coil2": 3, "tip": 4}
    stages = stages_for(config, 4, topology)
    assert [s.point for s in stages] == ["coil1", "coil2", "tip"]
    assert [s.joints for s in stages] == [2, 3, 4]
    assert [s.alpha.tolist() for s in stages] == [[1.0], [0.0, 1.0], [0.0, 0.0, 1.0]]
    assert [s.beta.tolist() for s in stages] == [[1.0], [1.0, 1.0], [1.0, 1.0, 1.0]]
    assert {s.norm for s in stages} == {"l1"}
    assert [len(s.cases(config)) for s in stages] == [10, 20, 30]  # Table II, cumulative
    assert stages[-1].final and not stages[0].final
    assert topology_for(config, 8) == {"coil1": 3, "coil2": 5, "tip": 8}


def test_plan_beyond_four_joints_weighs_every_position_the_angles_lightly_in_l2(config):
    stages = stages_for(config, 8, topology_for(config, 8))
    assert [s.alpha.tolist() for s in stages] == [[1.0], [1.0, 1.0], [1.0, 1.0, 1.0]]
    assert [s.beta.tolist() for s in stages] == [[0.1], [0.1, 0.1], [0.1, 0.1, 0.1]]
    assert {s.norm for s in stages} == {"l2"}
    # both are settings: the paper's weights on eight joints
    paper = dataclasses.replace(
        config,
        identify=dataclasses.replace(config.identify, positions="stage", angle_weight=1, norm="l1"),
    )
    stages = stages_for(paper, 8, topology_for(paper, 8))
    assert {s.norm for s in stages} == {"l1"}
    assert [s.alpha.tolist() for s in stages] == [[1.0], [0.0, 1.0], [0.0, 0.0, 1.0]]
    assert [s.beta.tolist() for s in stages] == [[1.0], [1.0, 1.0], [1.0, 1.0, 1.0]]


def config_with(identify_table):
    data = {
        "tube": {
            "youngs_modulus": 350e6,
            "poissons_ratio": 0.3,
            "inner_radius": 0.45e-3,
            "outer_radius": 0.5e-3,
            "length": 0.06,
        },
        "coils": {"coil1": {"position": 0.0225}, "coil2": {"position": 0.0375}},
        "identify": identify_table,
    }
    return config_from_dict(data)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"subproblem": [{"point": "coil1", "alpha": [1.0], "beta": [1.0]}]}, "expected 'tip'"),
        ({"subproblem": [{"point": "tip", "alpha": [1.0], "beta": [1.0, 1, 1]}]}, "expected 3"),
        ({"subproblem": [{"point": "coil9", "alpha": [1.0], "beta": [1.0]}]}, "coil9"),
        ({"joints": 0}, "identify.joints = 0"),
        ({"stiffness_bounds": [5.0, 1.0]}, "0 < k_min < k_max"),
        ({"pso": {"particles": 1}}, "identify.pso.particles = 1"),
        ({"bogus": 1}, "identify.bogus: unknown key"),
        ({"topology": {"coil1": 1, "coil2": 2, "tip": 5}}, "identify.topology.tip = 5"),
    ],
)
def test_bad_identify_settings(table, message):
    with pytest.raises(ConfigError, match=message):
        config = config_with(table)
        identify(small(config))


def test_same_seed_same_parameters_and_no_side_effects(config, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    np.random.seed(123)  # noqa: NPY002 - the caller's global state must survive
    state = np.random.get_state()  # noqa: NPY002
    first = identify(small(config), seed=5)
    assert np.random.get_state()[1].tolist() == state[1].tolist()  # noqa: NPY002
    second = identify(small(config), seed=5)
    other = identify(small(config), seed=6)
    assert first.parameters == second.parameters
    assert first.parameters != other.parameters
    assert list(root.handlers) == handlers and root.level == level
    assert not list(tmp_path.iterdir())  # no report.log or anything else written here


def test_default_run_meets_the_acceptance(config):
    """The default identification (as `catheter-prbm identify` runs it): at every reference
    point the validation RMS position error is at most a third of the Table III baseline's on
    the same rod reference; and it reproduces the committed default parameters."""
    rod = RodModel(config)
    result = identify(config, rod=rod)
    ours, baseline = validate_with_baseline(config, result.parameters, result.topology, rod)
    for name, row in ours.metrics().items():
        assert row["position_rms"] <= baseline.metrics()[name]["position_rms"] / 3, name
    assert not ours.failed
    # The committed parameters are this run's, on any machine: every stage converges to an
    # isolated minimum, so last-bit differences of the arithmetic (another CPU, compiler or
    # library version; test_reproducible.py perturbs the rod reference by 1e-13) move the
    # parameters by ~1e-9 relative. Checked to 1e-5, the objective to 1e-4, the validation to 1 %.
    committed, topology = load_params(ROOT / "urdf" / "catheter_prbm.params.json")
    assert topology == result.topology
    np.testing.assert_allclose(
        result.parameters.to_vector(), committed.to_vector(), rtol=1e-5, atol=0
    )
    document = json.loads((ROOT / "urdf" / "catheter_prbm.params.json").read_text())
    for stage in result.stages:
        final = document["objective_2a"][stage.point]["final"]
        assert stage.objective == pytest.approx(final, rel=1e-4), stage.point
        assert stage.converged == len(stage.ipopt), stage.point
        assert stage.valley["parameters"] == {}, stage.point  # every parameter determined
    for name, row in ours.metrics().items():
        assert row["position_rms"] == pytest.approx(
            document["validation"][name]["position_rms"], rel=0.01
        )


def test_three_joint_tip_loads_beat_chen_3r():
    """Classic check: tip forces perpendicular to the undeflected beam up to P L^2/(E I) = 10;
    the identified 3-joint PRBM has a lower maximum tip position error than the PSO-optimised
    3R PRBM of Chen et al. (gamma = [0.125, 0.35, 0.388, 0.136], k = [3.25, 2.84, 2.95])."""
    base = default_config()
    ei, length = base.tube.bending_stiffness, base.length
    unit = ei / length**2  # P for P L^2 / (E I) = 1 [N]
    data = {
        "tube": {
            "youngs_modulus": base.tube.youngs_modulus,
            "poissons_ratio": base.tube.poissons_ratio,
            "inner_radius": base.tube.inner_radius,
            "outer_radius": base.tube.outer_radius,
            "length": length,
        },
        "identify": {
            "joints": 3,
            "subproblem": [{"point": "tip", "alpha": [1.0], "beta": [0.0]}],
            "training": [
                {
                    "at": "tip",
                    "quantity": "force",
                    "axis": "x",
                    "start": unit,
                    "stop": 10 * unit,
                    "increment": unit,
                }
            ],
            "validation": [
                {
                    "at": "tip",
                    "quantity": "force",
                    "axis": "x",
                    "start": 0.5 * unit,
                    "stop": 10 * unit,
                    "increment": 0.5 * unit,
                }
            ],
        },
    }
    config = config_from_dict(data)
    result = identify(config)
    gamma = np.array([0.125, 0.35, 0.388, 0.136])
    chen = PrbmParameters(tuple(gamma / gamma.sum()), (3.25, 2.84, 2.95))
    rod = RodModel(config)
    loads = [
        [PointLoad.at(config, "tip", force=(p * unit, 0.0, 0.0))]
        for p in np.arange(0.5, 10.01, 0.5)
    ]
    reference = [rod.solve(case).position("tip") for case in loads]

    def worst(parameters):
        model = PrbmModel(config, parameters)
        batch = model.solve_batch(loads)
        return max(np.linalg.norm(batch.positions[i, -1] - reference[i]) for i in range(len(loads)))

    ours, theirs = worst(result.parameters), worst(chen)
    assert ours < theirs, (ours / length, theirs / length)


def test_committed_default_urdf_is_the_identified_chain(config):
    """urdf/catheter_prbm.urdf is the spatial URDF of urdf/catheter_prbm.params.json, which is
    the default run's params.json (`python scripts/update_default_prbm.py` writes both)."""
    from catheter_prbm.prbm import PrbmChain, urdf_from_chain

    parameters, topology = load_params(ROOT / "urdf" / "catheter_prbm.params.json")
    chain = PrbmChain.from_config(config, parameters, joint=RotationVector(), topology=topology)
    written = urdf_from_chain(chain, config, frame="z-up")
    assert (ROOT / "urdf" / "catheter_prbm.urdf").read_text() == written
    document = json.loads((ROOT / "urdf" / "catheter_prbm.params.json").read_text())
    assert document["source"] == "catheter-prbm identify" and document["seed"] == 0


def test_packaged_default_parameters_are_the_committed_ones():
    """Catheter() and `reach` use src/catheter_prbm/data/default_params.json: the same file as
    urdf/catheter_prbm.params.json (both written by scripts/update_default_prbm.py)."""
    packaged = ROOT / "src" / "catheter_prbm" / "data" / "default_params.json"
    assert packaged.read_text() == (ROOT / "urdf" / "catheter_prbm.params.json").read_text()


@pytest.mark.parametrize("norm", ["l1", "l2"])
def test_combined_training_in_other_planes_is_fitted_on_the_spatial_chain(norm):
    """identify.combined with planes: the final stage's (2a), as reported, equals (2a) evaluated
    independently, by the spatial PrbmModel under every stage case (out-of-plane ones
    included) against a fresh rod reference, in either norm."""
    from catheter_prbm.config import CombinedSpec

    base = default_config()
    spec = dataclasses.replace(
        base.identify,
        joints=4,
        norm=norm,
        combined=CombinedSpec(cases=4, components=2, planes=True, seed=2),
        pso=PsoSpec(particles=8, iterations=6),
        ipopt=IpoptSpec(candidates=1, max_iterations=15),
    )
    config = dataclasses.replace(base, identify=spec)
    rod = RodModel(config)
    result = identify(config, rod=rod)
    final = stages_for(config, 4, result.topology)[-1]
    cases = final.cases(config)
    assert result.stages[-1].cases == len(cases) == 30 + 4
    assert any(load.force[1] or load.moment[0] for case in final.combined for load in case)
    model = PrbmModel(config, result.parameters, joint=RotationVector(), topology=result.topology)
    solved = model.solve_batch(cases)
    points = [point.s for point in model.chain.points]
    reference = rod_reference(rod, cases, points)
    e_x, e_u = pose_errors(solved.positions, solved.rotations[..., 2], reference, config.length)
    # tolerance: the two Newton solves agree to ~1e-12 rad; (2a) sums 34 x 3 terms
    assert final.norm == norm
    assert objective_2a(e_x, e_u, final.alpha, final.beta, norm) == pytest.approx(
        result.stages[-1].objective, rel=1e-8
    )
