"""``rattle-sim modes``: natural frequencies, mode shapes and the mobility (Fig. 5)."""

import argparse

import numpy as np

from rattle_sim.cli import common
from rattle_sim.cli.args import plot_file
from rattle_sim.errors import EXIT_OK
from rattle_sim.model import units

NAME = 'modes'

#: Frequencies of the plotted mobility [Hz].
PLOT_HZ = np.logspace(0, 4, 800)

#: Frequencies of the mobility in ``--json`` [Hz]: 20 per decade, 1 Hz to 10 kHz.
JSON_HZ = np.logspace(0, 4, 81)


def add_parser(sub) -> None:
    """Register the verb and its options."""
    p = sub.add_parser('modes', help='natural frequencies, mode shapes and mobility',
                       description='Linearise at the static operating point (the clutch in '
                                   'the stage it sits in) and solve K v = w^2 M v.')
    common.add_scenario_arguments(p)
    p.add_argument('--json', action='store_true',
                   help='print JSON (keys natural_frequencies_hz, sorted, in Hz, and '
                        'mobility, at each loose gear by pair)')
    p.add_argument('--plot', type=plot_file, metavar='FILE.png',
                   help='draw mode shapes and the mobility at each loose gear (Fig. 5)')
    p.set_defaults(func=run)


def mobility_dict(scenario) -> dict:
    """Return the JSON form of the mobility at each loose gear, by pair, on :data:`JSON_HZ`.

    ``{'frequencies_hz': [...], 'pairs': {pair: {'inertia', 'magnitude_rad_per_s_nm',
    'phase_deg'}}}``, the pairs in the gearbox's order (none without a loose pair).
    """
    from rattle_sim.model.linear import loose_gears, mobilities
    gears = loose_gears(scenario.driveline)
    pairs = {label: {'inertia': gears[label],
                     'magnitude_rad_per_s_nm': [float(v) for v in np.abs(y)],
                     'phase_deg': [float(v) for v in np.degrees(np.angle(y))]}
             for label, y in mobilities(scenario, JSON_HZ).items()}
    return {'frequencies_hz': [float(f) for f in JSON_HZ], 'pairs': pairs}


def run(args: argparse.Namespace) -> int:
    """Print natural frequencies and mode shapes; optionally plot them with the mobility."""
    from rattle_sim.model.linear import modes
    scenario = common.scenario(args)
    result = modes(scenario)
    if args.json:
        data = result.to_dict()
        data.update({'preset': scenario.preset.name, 'condition': scenario.condition,
                     'rpm': scenario.rpm, 'mobility': mobility_dict(scenario)})
        common.print_json(data)
    else:
        print(f'{scenario.preset.name}, {scenario.condition} at {scenario.rpm:g} rpm '
              f'({scenario.driveline.coupling_names[0]} stage stiffness '
              f'{units.nm_per_rad_to_kgfm_per_deg(scenario.stiffness[0]):.4g} kgf m/deg)')
        names = result.inertia_names
        print(f"{'mode':>4} {'f [Hz]':>10}  {'dominant coupling':<18} " +
              ' '.join(f'{n[:13]:>13}' for n in names))
        for i, f in enumerate(result.frequencies_hz):
            shape = ' '.join(f'{v:13.4f}' for v in result.shapes[:, i])
            print(f'{i + 1:4d} {f:10.2f}  {result.dominant_coupling(i):<18} {shape}')
    if args.plot:
        from rattle_sim.model.linear import loose_gears, mobilities, mobility
        from rattle_sim.plots.driveline import plot_modes
        gears = loose_gears(scenario.driveline)
        curves = {gears[label]: y for label, y in mobilities(scenario, PLOT_HZ).items()} or {
            'output_shaft': mobility(scenario, PLOT_HZ, 'output_shaft')}
        path = plot_modes(result, PLOT_HZ, curves, args.plot,
                          title=f'{scenario.preset.name} {scenario.condition} '
                                f'{scenario.rpm:g} rpm')
        common.stderr(f'wrote {path}')
    return EXIT_OK
