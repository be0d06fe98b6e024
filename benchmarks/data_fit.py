"""Identification from measured data: what noise, outliers and the loss do.

Run: ``python benchmarks/data_fit.py [--seeds 0 1 2]``.

Experiments are made by the rod (``simulate_experiments``): the Table II loads, positions and
tangents of coil1, coil2 and the tip. For each seed of the noise it prints Table IV RMS
position errors [mm] (coil1 / coil2 / tip, the 3D validation against the rod) of
``identify --data`` on noise-free data (Huber), on noisy data with 5 % bad frames under Huber's
loss and under l2, and of ``identify`` on the rod itself; then the identified coil-moment
scales for data made with moments 0.9 of the config's (and 6 current experiments), and the
scale on E for data from a tube 10 % stiffer fitted with the rod reference (``--with-model``).
Times are wall times of one identification each.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from catheter_prbm import RodModel, default_config
from catheter_prbm.identify import identify
from catheter_prbm.identify.data import DataSet
from catheter_prbm.identify.objective import rod_reference
from catheter_prbm.identify.validate import current_cases, validate, validation_cases
from catheter_prbm.loads import table_ii
from catheter_prbm.measurements import simulate_experiments
from catheter_prbm.prbm import PrbmChain

NOISE = (1e-4, 1e-2)
OUTLIERS = (0.05, 1e-2, 0.5)


def with_data(config, **changes):
    data = dataclasses.replace(config.identify.data, **changes)
    return dataclasses.replace(config, identify=dataclasses.replace(config.identify, data=data))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    config = default_config()
    rod = RodModel(config)
    cases = table_ii(config, config.identify.lateral_seed_force).cases(config)
    validation, _ = validation_cases(config)
    points = PrbmChain.from_config(config).points
    reference = rod_reference(rod, validation, [point.s for point in points])

    def errors(result) -> str:
        metrics = validate(config, result.parameters, result.topology, rod, reference).metrics()
        return " / ".join(f"{1e3 * metrics[p]['position_rms']:.3f}" for p in metrics)

    def fit(experiments, fit_config, **options):
        clock = time.perf_counter()
        data = DataSet.from_experiments(experiments, fit_config, "benchmark")
        result = identify(fit_config, rod=rod, data=data, **options)
        return result, time.perf_counter() - clock

    clock = time.perf_counter()
    baseline = identify(config, rod=rod)
    print(f"identify on the rod: {errors(baseline)} mm ({time.perf_counter() - clock:.1f} s)")
    clean = simulate_experiments(config, cases, sigma=NOISE, rod=rod)
    result, seconds = fit(clean, config)
    print(f"--data, noise-free, huber: {errors(result)} mm ({seconds:.1f} s)")
    print("seed | noisy, huber [mm] | noisy, l2 [mm]")
    for seed in args.seeds:
        noisy = simulate_experiments(
            config, cases, noise=NOISE, sigma=NOISE, outliers=OUTLIERS, seed=seed, rod=rod
        )
        row = []
        for loss in ("huber", "l2"):
            result, seconds = fit(noisy, with_data(config, loss=loss))
            row.append(f"{errors(result)} ({seconds:.1f} s)")
        print(f"{seed} | " + " | ".join(row))

    names = [coil.name for coil in config.coils]
    currents = [
        {name: tuple(float(v) for v in row[3 * i : 3 * i + 3]) for i, name in enumerate(names)}
        for row in current_cases(config, 6, seed=1)
    ]
    scaled = simulate_experiments(config, cases, currents, sigma=NOISE, moment_scale=0.9, rod=rod)
    result, seconds = fit(scaled, with_data(config, moment_scale_bounds=(0.5, 1.5)))
    shown = ", ".join(f"{name} {value:.4f}" for name, value in result.scales.items())
    print(f"moments 0.9 of the config's, 6 current experiments: {shown} ({seconds:.1f} s)")

    stiffer = dataclasses.replace(
        config,
        tube=dataclasses.replace(config.tube, youngs_modulus=1.1 * config.tube.youngs_modulus),
    )
    measured = simulate_experiments(stiffer, cases, sigma=NOISE, rod=RodModel(stiffer))
    result, seconds = fit(
        measured, with_data(config, modulus_scale_bounds=(0.5, 2.0)), with_model=True
    )
    print(
        f"E 1.1 of the config's, with the model: modulus {result.scales['modulus']:.4f}; "
        f"Table IV of the fitted PRBM (nominal E) {errors(result)} mm ({seconds:.1f} s)"
    )


if __name__ == "__main__":
    main()
