"""Plant core cost: step time per integrator, dynamics call costs (Pinocchio chain and Merlet),
and the simulated real-time factor of the core with an in-process gravity-compensation loop.

Standalone: ``.venv/bin/python bench/bench_plant.py [--quick]``. Every row is timed in this run
next to the baseline row (one bare ``pin.constraintDynamics`` call on the same 24-DOF,
18-constraint model), quoted as median / p99 µs per call and as the ratio of medians, because
this 2-core VM is noisy (reference/environment-verified.md §1.12). No ROS: the node-level
lockstep factor over DDS is measured elsewhere.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import pinocchio as pin

from hexapod_kinematics.dynamics.closed_chain import ClosedChainModel
from hexapod_kinematics.dynamics.merlet import MerletModel
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.progress import Progress
from hexapod_sim.plant import PlantConfig, PlantSimulator
from hexapod_sim.sensors import SensorConfig

PRESET = 'inria_left_hand'


def _stats(samples_ns: list[int]) -> tuple[float, float]:
    us = sorted(x / 1e3 for x in samples_ns)
    return statistics.median(us), us[min(len(us) - 1, int(0.99 * len(us)))]


def _time_calls(fn, n: int, warmup: int = 50) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - t0)
    return _stats(samples)


def _state(preset):
    g = preset.geometry
    p = g.home_position + np.array([0.004, -0.003, 0.002])
    R = pin.rpy.rpyToMatrix(0.03, -0.02, 0.05)
    W = np.array([0.01, -0.02, 0.005, 0.1, -0.05, 0.2])
    Wd = np.array([0.2, 0.1, -0.3, 1.0, -2.0, 0.5])
    return p, R, W, Wd


def _plant(preset, **kwargs) -> PlantSimulator:
    # The drift of the timed steps would reach an end stop, and a braked step costs nothing:
    # the step rows time free motion (the check itself is in the step: one leg IK).
    kwargs.setdefault('end_stops', False)
    sim = PlantSimulator(preset, PlantConfig(**kwargs))
    sim.reset(W=np.array([0.005, -0.004, 0.003, 0.05, -0.04, 0.06]))
    return sim


def _gravity_compensation_loop(preset, integrator: str, ticks: int) -> tuple[float, float]:
    """measure → the controller's own model (gravity forces + leg-space PD) → step, in-process.
    Returns (median, p99) µs per tick."""
    sim = PlantSimulator(preset, PlantConfig(integrator=integrator))
    controller_model = ClosedChainModel(preset)  # the controller's own copy of the model
    rho_ref, _ = sim.leg_lengths_and_rates()
    rho_ref = rho_ref + 0.001
    p, R = sim.position, sim.rotation
    kp, kd = 2e3, 60.0
    samples = []
    for _ in range(ticks):
        t0 = time.perf_counter_ns()
        rho, rhod, _ = sim.measure()
        p, R = sim.position, sim.rotation  # the DK observer's job in the real graph
        f = controller_model.gravity_forces(p, R) + kp * (rho_ref - rho) - kd * rhod
        sim.step(f)
        samples.append(time.perf_counter_ns() - t0)
    assert not sim.brake_engaged, 'the loop drove the plant into an end stop: no sample'
    return _stats(samples)


def rows(quick: bool = False) -> list[dict]:
    """One dict per table row: name, median_us, p99_us, ratio (to the baseline), note."""
    n = 500 if quick else 3000
    preset = load_preset(PRESET)
    model = ClosedChainModel(preset)
    merlet = MerletModel.from_preset(preset, coriolis=True)
    p, R, W, Wd = _state(preset)
    f = model.gravity_forces(p, R) + 0.3
    out: list[dict] = []
    progress = Progress('bench_plant', 16, 'rows')

    def add(name, stats, note=''):
        out.append({'name': name, 'median_us': stats[0], 'p99_us': stats[1], 'note': note})
        progress.advance(detail=name)

    q = model.configuration(p, R)
    v = model.velocity(p, R, W)
    tau = np.zeros(model.nv)
    tau[model.actuated_velocity_indices] = f
    m, d = model.model, model.data
    cms, cds, prox = model.constraint_models, model.constraint_datas, model.proximal_settings
    add(
        'baseline: pin.constraintDynamics',
        _time_calls(lambda: pin.constraintDynamics(m, d, q, v, tau, cms, cds, prox), n),
        'one bare call, 24 DOF / 18 rows',
    )
    a = model.joint_accelerations(p, R, W, Wd)
    add('pin.rnea (tree)', _time_calls(lambda: pin.rnea(m, d, q, v, a), n))
    add(
        'ClosedChainModel.forward_dynamics',
        _time_calls(lambda: model.forward_dynamics(p, R, W, f), n),
        'IK projection + constraintDynamics',
    )
    add(
        'ClosedChainModel.inverse_dynamics',
        _time_calls(lambda: model.inverse_dynamics(p, R, W, Wd), n),
        'IK + rnea + virtual-power projection',
    )
    add('ClosedChainModel.gravity_forces', _time_calls(lambda: model.gravity_forces(p, R), n))
    add(
        'MerletModel.forward_dynamics',
        _time_calls(lambda: merlet.forward_dynamics(p, R, W, f), n),
        'book §9.3 + Coriolis term',
    )
    add(
        'MerletModel.inverse_dynamics',
        _time_calls(lambda: merlet.inverse_dynamics(p, R, W, Wd), n),
        'book: 18.5 µs on a 1.2 GHz 2006 CPU',
    )
    for name, kwargs in (
        ('semi_implicit_euler', {}),
        ('rk4', {'integrator': 'rk4'}),
        (
            'semi_implicit_euler + friction',
            {'viscous_friction': 20.0, 'coulomb_friction': 2.0, 'coulomb_velocity': 1e-3},
        ),
        (
            'rk4 + friction',
            {
                'integrator': 'rk4',
                'viscous_friction': 20.0,
                'coulomb_friction': 2.0,
                'coulomb_velocity': 1e-3,
            },
        ),
    ):
        sim = _plant(preset, **kwargs)
        hold = sim.model.gravity_forces(sim.position, sim.rotation)
        add(f'PlantSimulator.step ({name})', _time_calls(lambda s=sim, h=hold: s.step(h), n))
        assert not sim.brake_engaged, 'a braked step would time nothing'
    sim = _plant(preset, integrator='rk4', end_stops=True)
    hold = sim.model.gravity_forces(sim.position, sim.rotation)
    add('PlantSimulator.step (rk4, end stops on)', _time_calls(lambda: sim.step(hold), n // 4))
    assert not sim.brake_engaged, 'a braked step would time nothing'

    sim = _plant(preset)
    add('PlantSimulator.measure (ideal)', _time_calls(sim.measure, n))
    noisy = SensorConfig(length_resolution=1e-5, rate_noise_std=1e-4, force_noise_std=0.15)
    sim = _plant(preset, sensors=noisy)
    add('PlantSimulator.measure (noise + quantisation)', _time_calls(sim.measure, n))
    dt = PlantConfig().dt
    for integrator in ('semi_implicit_euler', 'rk4'):
        med, p99 = _gravity_compensation_loop(preset, integrator, n)
        add(
            f'loop tick: measure + gravity comp + step ({integrator})',
            (med, p99),
            f'real-time factor {dt * 1e6 / med:.1f}x (p99 tick: {dt * 1e6 / p99:.1f}x)',
        )
    progress.close()
    base = out[0]['median_us']
    for row in out:
        row['ratio'] = row['median_us'] / base
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer samples (smoke run)')
    args = parser.parse_args(argv)
    table = rows(quick=args.quick)
    print(f'plant core ({PRESET}, pin {pin.__version__}, numpy {np.__version__})')
    width = max(len(r['name']) for r in table)
    print(f'{"row":<{width}}  {"median µs":>10}  {"p99 µs":>9}  {"x base":>7}  note')
    for r in table:
        print(
            f'{r["name"]:<{width}}  {r["median_us"]:>10.1f}  {r["p99_us"]:>9.1f}  '
            f'{r["ratio"]:>7.2f}  {r["note"]}'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
