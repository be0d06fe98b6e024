"""Compiled statics shared across designs: the tube (L, E I, G J) and the reference points'
arc lengths are inputs of the compiled code, so designs that differ only there compile nothing
new, and give the answers of separate runs."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np

from catheter_prbm import Catheter, default_config
from catheter_prbm.identify import identify
from catheter_prbm.prbm import PrbmChain, statics_for
from catheter_prbm.prbm._compile import builds
from catheter_prbm.prbm.joints import Planar
from catheter_prbm.prbm.statics import geometry_vector, shared_structures, structure_key
from catheter_prbm.workspace import workspace

SCRIPT = """
import dataclasses, json, sys
from catheter_prbm import default_config
from catheter_prbm.identify import identify
c = default_config()
tube = dataclasses.replace(c.tube, outer_radius=float(sys.argv[1]))
coils = tuple(dataclasses.replace(x, position=float(sys.argv[2])) if x.name == "coil2" else x
              for x in c.coils)
r = identify(dataclasses.replace(c, tube=tube, coils=coils))
print(json.dumps([list(r.parameters.link_lengths), list(r.parameters.stiffness)]))
"""


def _design(radius, position):
    config = default_config()
    tube = dataclasses.replace(config.tube, outer_radius=radius)
    coils = tuple(
        dataclasses.replace(c, position=position) if c.name == "coil2" else c for c in config.coils
    )
    return dataclasses.replace(config, tube=tube, coils=coils)


def test_a_second_design_compiles_nothing_and_matches_a_separate_run():
    first = _design(0.52e-3, 0.0368)
    fit = identify(first)
    workspace(Catheter(first, fit.parameters, fit.topology), samples=100, rod_samples=0)
    structures, compiled = shared_structures(), builds()
    second = _design(0.58e-3, 0.0385)
    ours = identify(second)
    workspace(Catheter(second, ours.parameters, ours.topology), samples=100, rod_samples=0)
    assert shared_structures() == structures  # no new compiled statics in this process
    assert builds() == compiled  # and no compiler run (NLPs included)
    # a separate process, the second design alone: the same parameters (the same machine,
    # the same code: the same bits)
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT, "0.58e-3", "0.0385"],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    lengths, stiffness = json.loads(result.stdout.strip().splitlines()[-1])
    np.testing.assert_allclose(ours.parameters.link_lengths, lengths, rtol=1e-12, atol=0)
    np.testing.assert_allclose(ours.parameters.stiffness, stiffness, rtol=1e-12, atol=0)


def test_shared_statics_solve_each_chain_with_its_own_geometry(config):
    """Two tubes and coil layouts on one compiled structure: each solve is that chain's (the
    geometry goes in with the parameters), against the closed form of small deflection."""
    from catheter_prbm import PointLoad
    from catheter_prbm.prbm import PrbmModel

    designs = [_design(0.5e-3, 0.036), _design(0.6e-3, 0.039)]
    models = [PrbmModel(c, "table-iii", joint=Planar()) for c in designs]
    assert structure_key(models[0].chain) == structure_key(models[1].chain)
    assert statics_for(models[0].chain) is not statics_for(models[1].chain)
    assert not np.array_equal(geometry_vector(models[0].chain), geometry_vector(models[1].chain))
    for config, model in zip(designs, models, strict=True):
        force = 1e-7  # small deflection: the PRBM's compliance, ~ L^3 / (3 E I)
        solution = model.solve([PointLoad.at(config, "tip", force=(force, 0, 0))])
        tube = config.tube
        cantilever = force * tube.length**3 / (3 * tube.bending_stiffness)
        # the chain's own tip compliance (its identified stiffness, normalised by E I / L)
        assert 0.8 < solution.position("tip")[0] / cantilever < 1.2
        chain = PrbmChain.from_config(config, model.parameters, joint=Planar())
        assert [p.s for p in chain.points] == [
            config.coil(n).position for n in ("coil1", "coil2")
        ] + [tube.length]
