"""``rattle-sim demo``: the main job, the paper's tip-out live on the node."""

import argparse
from pathlib import Path

from rattle_sim.cli.args import schema_value as value
from rattle_sim.model import schema

NAME = 'demo'


def add_parser(sub) -> None:
    """Register the verb and its options."""
    p = sub.add_parser('demo', help="the main job: the paper's tip-out (Fig. 13) live on the "
                                    'node, clutch A against clutch C, recorded and analysed',
                       description='For each clutch: start sim_node in lock-step at WOT, tip '
                                   'out to coast on /throttle after 2 s, stop after 3 s of '
                                   'coast, record a bag under runs/ and analyse it; then '
                                   "print the clutches' segments side by side with the "
                                   "paper's impact types and draw the unloaded pair around "
                                   'the tip-out.')
    p.add_argument('--presets', default='clutch_a,clutch_c', metavar='LIST',
                   help='comma-separated presets (default: clutch_a,clutch_c)')
    p.add_argument('--rpm', type=value(schema.EngineSpeedRpm), default=3000.0,
                   help='engine speed [rev/min] (default: 3000, as Fig. 13)')
    p.add_argument('--runs-dir', default='runs', help='where bags and plots go (default: runs)')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Live demo: WOT, tip-out, coast for each clutch; record, analyse, compare."""
    from rattle_sim.ros.demo import run_demo
    presets = tuple(p.strip() for p in args.presets.split(',') if p.strip())
    return run_demo(presets=presets, rpm=args.rpm, runs_dir=Path(args.runs_dir))
