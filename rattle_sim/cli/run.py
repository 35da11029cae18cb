"""``rattle-sim run``: one scenario to its steady state (or for a fixed time), its rattle."""

import argparse

import numpy as np

from rattle_sim.cli import common
from rattle_sim.cli.args import plot_file
from rattle_sim.cli.args import schema_value as value
from rattle_sim.errors import EXIT_OK, ParameterError
from rattle_sim.model import schema

NAME = 'run'


def add_parser(sub) -> None:
    """Register the verb and its options."""
    p = sub.add_parser('run', help='simulate one scenario and report rattle metrics',
                       description='Integrate from the static operating point (exact '
                                   'event-driven engine, or DOPRI5) to the steady state, or '
                                   'for --duration seconds; report P-P and impact types.')
    common.add_scenario_arguments(p)
    p.add_argument('--duration', type=value(schema.SimulatedDuration), default=None,
                   metavar='S',
                   help='fixed simulated duration [s] instead of steady-state detection')
    p.add_argument('--rtol', type=value(schema.RelativeTolerance), default=1e-6,
                   help='relative tolerance of the dopri5 engine (default: 1e-6)')
    p.add_argument('--sample-rate', type=value(schema.SampleRateHz), default=1e5, metavar='HZ',
                   help='output sample rate [Hz] (default: 100000)')
    p.add_argument('--json', action='store_true', help='print JSON')
    p.add_argument('--plot', type=plot_file, metavar='FILE.png',
                   help='draw clutch torque and gear relative motions (Fig. 7)')
    p.add_argument('--band-hz', type=value(schema.BandHz), default=None, metavar='HZ',
                   help='also report P-P after a zero-phase low-pass at HZ (a measurement '
                        "band, e.g. 1000: the paper's quiet-cell P-P hold no mesh ringing)")
    common.add_steady(p)
    common.add_engine(p)
    common.add_method(p)
    p.set_defaults(func=run)


def check_run(args: argparse.Namespace, scenario) -> None:
    """Refuse a band above the Nyquist frequency, or a window of too many samples.

    :raises ParameterError: naming the option, if ``--band-hz`` is not below half the
        sample rate or a window holds more than
        :data:`~rattle_sim.model.schema.WINDOW_SAMPLES_MAX` samples
    """
    if args.band_hz is not None and not args.band_hz < 0.5 * args.sample_rate:
        raise ParameterError('--band-hz', args.band_hz, 'must lie below the Nyquist frequency '
                             f'{0.5 * args.sample_rate:g} Hz of --sample-rate')
    window_s = min(args.cycles / scenario.firing_hz,
                   args.duration if args.duration is not None else args.max_duration)
    samples = window_s * args.sample_rate
    if samples > schema.WINDOW_SAMPLES_MAX:
        raise ParameterError('--cycles', args.cycles, f'a window of {window_s:.4g} s at '
                             f'--sample-rate {args.sample_rate:g} Hz holds {samples:.3g} '
                             f'samples, more than {schema.WINDOW_SAMPLES_MAX:g}; lower '
                             '--cycles or --sample-rate')


def run(args: argparse.Namespace) -> int:
    """Find one scenario's steady state (shooting or simulation), or simulate it, and report."""
    from rattle_sim.orbits.steady import steady_state
    from rattle_sim.solve.warming import warm_up
    scenario = common.scenario(args)
    check_run(args, scenario)
    if not args.quiet:
        common.stderr(common.damping_line(scenario))
    jit_s = warm_up(args.engine, log=None if args.quiet else common.stderr)
    if not args.quiet:
        common.stderr(f'JIT ready in {jit_s:.2f} s')
    result = steady_state(scenario, method=args.method, engine=args.engine,
                          duration_s=args.duration, steady=common.steady(args),
                          options=common.engine_options(args), coarse=args.coarse,
                          band_hz=args.band_hz, progress=common.progress(args.quiet))
    data = result.to_dict()
    data['jit_ready_s'] = jit_s
    if args.json:
        common.print_json(data)
    else:
        print(summary(result))
    if args.plot:
        from rattle_sim.plots.driveline import plot_rattle
        path = plot_rattle(result.samples, result.layout,
                           tuple(scenario.half_backlash(scenario.driveline.roles.get(
                               role, scenario.driveline.roles['engaged_mesh']))
                               for role in ('engaged_mesh', 'unloaded_mesh')), args.plot,
                           title=f'{scenario.preset.name} {scenario.condition} '
                                 f'{scenario.rpm:g} rpm (last {result.window_s:.3f} s)')
        common.stderr(f'wrote {path}')
    return EXIT_OK


def summary(result) -> str:
    """Return the text report of ``rattle-sim run``."""
    scenario, m = result.scenario, result.metrics
    kinds = {'quiet': 'steady (quiet)', 'statistical': 'steady (rattling: statistics)',
             'fixed-duration': 'fixed duration',
             'periodic': 'steady (periodic orbit, by shooting)'}
    kind = kinds.get(result.steady_kind, 'NOT converged')
    lines = [f'{scenario.preset.name}, {scenario.condition} at {scenario.rpm:g} rpm: {kind} '
             f'after {result.simulated_s:.3f} s simulated in {result.wall_s:.3g} s '
             f'(real-time factor {result.real_time_factor:.1f})']
    orbit = result.orbit
    if orbit and orbit.get('newton_iterations') is not None:
        verdict = 'accepted' if orbit['accepted'] else f"not accepted: {orbit['reason']}"
        lines.append(f"  orbit: {orbit['newton_iterations']} Newton iterations, scaled "
                     f"residual {orbit['residual']:.2g}, largest |mu| "
                     f"{orbit['max_multiplier']:.5f} (slowest decay {orbit['decay_s']:.3g} s), "
                     f"contact margin {orbit['contact_margin']:.3g}; {verdict}")
    elif orbit:
        lines.append(f"  orbit: not accepted: {orbit['reason']}")
    stats = result.statistics
    for i, (name, g) in enumerate(zip(m.labels, m.pairs)):  # the paper's: engaged, unloaded
        shown = name if m.paper_gearbox or i != m.engaged_index else f'{name}*'
        pp = f'P-P {g.pp_acceleration_m_s2:10.4g} m/s^2'
        if stats:
            pp += f' (mean of {stats["windows"]} windows, sd ' \
                  f'{stats[f"{name}_pp_m_s2"]["std"]:.3g})'
        if g.pp_band_limited_m_s2 is not None:
            pp += f' ({g.pp_band_limited_m_s2:.4g} below {m.band_hz:g} Hz)'
        lines.append(f'  {shown:9s} {pp}  {g.impact.value:13s} out of contact '
                     f'{100 * g.out_of_contact_fraction:5.1f} %  impacts/cycle '
                     f'{g.impacts_per_cycle:.2f}')
    lo, hi = m.clutch_deflection_range_rad
    lines.append(f'  clutch twist {np.degrees(lo):.3f} .. {np.degrees(hi):.3f} deg, torque '
                 f'{m.clutch_torque_range_nm[0]:.1f} .. {m.clutch_torque_range_nm[1]:.1f} N m'
                 + (f', on the stopper {100 * m.stopper_contact_fraction:.1f} %'
                    if m.stopper_contact_fraction else ''))
    lines.append('  solver: ' + solver_summary(result.solver, result.simulated_s))
    return '\n'.join(lines)


def solver_summary(solver: dict, simulated_s: float) -> str:
    """Return the engine's settings and work on one line (events per simulated second)."""
    parts = []
    for key, item in solver.items():
        if key in ('events', 'modes'):
            continue
        if key == 'events_per_s':
            rates = ', '.join(f'{kind} {rate:.0f}' for kind, rate in item.items() if rate)
            parts.append(f'events/s: {rates or "none"}')
        elif isinstance(item, float):
            parts.append(f'{key} {item:g}')
        else:
            parts.append(f'{key} {item}')
    return ', '.join(parts)
