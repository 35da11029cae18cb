"""``rattle-sim modes``: natural frequencies, mode shapes and the mobility (Fig. 5)."""

import argparse

import numpy as np

from rattle_sim.cli import common
from rattle_sim.cli.args import plot_file
from rattle_sim.errors import EXIT_OK
from rattle_sim.model import units

NAME = 'modes'


def add_parser(sub) -> None:
    """Register the verb and its options."""
    p = sub.add_parser('modes', help='natural frequencies, mode shapes and mobility',
                       description='Linearise at the static operating point (the clutch in '
                                   'the stage it sits in) and solve K v = w^2 M v.')
    common.add_scenario_arguments(p)
    p.add_argument('--json', action='store_true',
                   help='print JSON (key natural_frequencies_hz, sorted, in Hz)')
    p.add_argument('--plot', type=plot_file, metavar='FILE.png',
                   help='draw mode shapes and mobility (Fig. 5)')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print natural frequencies and mode shapes; optionally plot them with the mobility."""
    from rattle_sim.model.linear import mobility, modes
    scenario = common.scenario(args)
    result = modes(scenario)
    if args.json:
        data = result.to_dict()
        data.update({'preset': scenario.preset.name, 'condition': scenario.condition,
                     'rpm': scenario.rpm})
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
        from rattle_sim.plots.driveline import plot_modes
        freqs = np.logspace(0, 4, 800)
        path = plot_modes(result, freqs, mobility(scenario, freqs), args.plot,
                          title=f'{scenario.preset.name} {scenario.condition} '
                                f'{scenario.rpm:g} rpm')
        common.stderr(f'wrote {path}')
    return EXIT_OK
