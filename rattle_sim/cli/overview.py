"""``rattle-sim overview``: the clutch modes and the static point of every preset, offline."""

import argparse

import numpy as np

from rattle_sim.errors import EXIT_OK
from rattle_sim.model import units
from rattle_sim.model.presets import PRESET_NAMES

NAME = 'overview'


def add_parser(sub) -> None:
    """Register the verb."""
    p = sub.add_parser('overview', help='offline overview: modes and a summary of every preset',
                       description='Clutch modes in WOT and coast and the static operating '
                                   'point of every preset.')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Offline overview: the clutch_a modes and a summary of every preset."""
    from rattle_sim.model.linear import modes
    from rattle_sim.model.scenario import build_scenario
    for condition, rpm in (('wot', 1800.0), ('coast', 3000.0)):
        result = modes(build_scenario('clutch_a', condition, rpm))
        i = result.mode_of('clutch_damper')
        print(f'clutch_a {condition:5s} {rpm:g} rpm: clutch mode '
              f'{result.frequencies_hz[i]:.1f} Hz; all modes ' +
              ', '.join(f'{f:.1f}' for f in result.frequencies_hz) + ' Hz')
    print()
    print(f"{'preset':16s} {'condition':9s} {'rpm':>5s} {'T_C static':>12s} "
          f"{'twist':>9s} {'stage k':>14s} {'clutch mode':>12s}")
    for name in PRESET_NAMES:
        for condition, rpm in (('wot', 1800.0), ('wot', 3000.0), ('coast', 3000.0)):
            s = build_scenario(name, condition, rpm)
            m = modes(s)
            j = 1 if s.driveline.name == 'dmf' else 0
            print(f'{name:16s} {condition:9s} {rpm:5.0f} '
                  f'{units.nm_to_kgfm(s.static_forces[j]):8.2f} kgfm '
                  f'{np.degrees(s.static_deflections[0]):7.2f}° '
                  f'{units.nm_per_rad_to_kgfm_per_deg(s.stiffness[0]):7.3f} kgfm/° '
                  f'{m.frequencies_hz[m.mode_of(s.driveline.coupling_names[0])]:9.1f} Hz')
    return EXIT_OK
