"""The main job: the paper's tip-out (Fig. 13), live on the node, recorded and analysed.

For clutch A and then clutch C (Yoon & Kim 2015, Table 1), at 3000 rpm:

1. start ``sim_node`` in lock-step, recording to a new bag under ``runs/``
   (:class:`rattle_sim.ros.handle.SimHandle`: a private ROS domain, discovery on
   localhost);
2. step it through :data:`WOT_S` of wide-open throttle, tip out to coast on
   ``/throttle`` (it applies from the next step, at exactly that time), step it
   through :data:`COAST_S` of coast;
3. stop it as a terminal's Ctrl-C does, which finalises the bag;
4. analyse the bag offline.

Then print both clutches' segments side by side with the paper's impact types
(Tables 4 and 6: A rattles double-sided once it coasts; C is quiet in steady coast,
its unloaded gear crossing the backlash only in the tip-out's transient), and draw
the unloaded pair's relative motion and acceleration around the tip-out, where
clutch A's rattle sets in.
"""

from datetime import datetime
from pathlib import Path

import numpy as np

from rattle_sim.errors import NodeError

__all__ = ['COAST_S', 'PRESETS', 'run_demo', 'RPM', 'WOT_S']

#: The clutches compared: the paper's rattling and quiet ones.
PRESETS = ('clutch_a', 'clutch_c')
#: Engine speed [rpm] (Fig. 13: WOT 3000 rpm, then coast).
RPM = 3000.0
#: Simulated seconds of WOT before the tip-out, and of coast after it.
WOT_S, COAST_S = 2.0, 3.0
#: Simulated time of one step of the demo's lock-step session [s].
STEP_S = 1.0
#: The span drawn around the tip-out [s before, s after].
AROUND_S = (0.1, 0.4)


def _say(message: str) -> None:
    print(message, flush=True)


def _run(preset: str, rpm: float, bag: Path) -> None:
    """Run one clutch in lock-step: WOT, the tip-out at exactly :data:`WOT_S`, coast."""
    from rattle_sim.ros.handle import SimHandle

    duration = WOT_S + COAST_S
    _say(f'[demo] starting sim_node ({preset}, {rpm:g} rpm, WOT) in lock-step, recording to '
         f'{bag}')
    sim = SimHandle(preset, record=bag, parameters={'engine_rpm': rpm})
    try:
        while sim.t < duration - 1e-9:
            if abs(sim.t - WOT_S) < 1e-9:
                sim.publish('throttle', 0.0)
                _say(f'[demo] tip-out at t = {sim.t:.3f} s: /throttle <- 0.0')
            t = sim.step(min(STEP_S, duration - sim.t))
            _say(f'[demo] simulated {t:.1f} s of {duration:g} s '
                 f'({"wot" if t <= WOT_S + 1e-9 else "coast"})')
    finally:
        code = sim.stop()
    if code != 0:
        raise NodeError(f'sim_node exited with code {code}:\n{sim.log()}')


def _around(bag: Path, t_tip: float) -> tuple:
    """Return the unloaded pair's (t, relative displacement, acceleration) around the tip-out."""
    from rattle_sim.ros.bag_reader import BagReader, iter_state

    t, delta, accel = [], [], []
    lo, hi = t_tip - AROUND_S[0], t_tip + AROUND_S[1]
    for batch in iter_state(BagReader(bag)):
        keep = (batch.t >= lo) & (batch.t <= hi)
        if keep.any():
            t.append(batch.t[keep])
            delta.append(batch.data[keep, batch.columns.index('unloaded_mesh.delta')])
            accel.append(batch.data[keep, batch.columns.index('unloaded_mesh.accel')])
    return np.concatenate(t), np.concatenate(delta), np.concatenate(accel)


def side_by_side(reports: dict, rpm: float = RPM) -> str:
    """Return every clutch's segments in one table, with the paper's impact type at ``rpm``."""
    from rattle_sim.solve.trace import format_pp
    from rattle_sim.paper.tables import paper_cells

    paper = {(c.preset, c.condition, c.rpm): c.impact for c in paper_cells()}
    lines = [f"{'clutch':9s} {'condition':9s} {'from [s]':>8s} {'to [s]':>7s} "
             f"{'engaged P-P':>12s} {'impact':13s} {'unloaded P-P':>13s} {'impact':13s} paper"]
    for preset, report in reports.items():
        for s in report['segments']:
            lines.append(
                f"{preset:9s} {s['condition']:9s} {s['start_s']:8.3f} {s['end_s']:7.3f} "
                f"{format_pp(s['engaged']['pp_acceleration_m_s2']):>12s} "
                f"{s['engaged']['impact']:13s} "
                f"{format_pp(s['unloaded']['pp_acceleration_m_s2']):>13s} "
                f"{s['unloaded']['impact']:13s} "
                f"{paper.get((preset, s['condition'], rpm), '—')}")
    return '\n'.join(lines)


def run_demo(*, presets=PRESETS, rpm: float = RPM, runs_dir: Path = Path('runs')) -> int:
    """Run the demo; return the exit code.

    :param presets: the clutches, one live run each
    :param rpm: the engine speed [rev/min]
    :param runs_dir: where the bags and plots go
    """
    from rattle_sim.ros.bag_reader import BagReader
    from rattle_sim.ros.analysis import analyze_bag, format_table, read_description
    from rattle_sim.plots.driveline import plot_tip_out

    stamp = datetime.now().strftime('%Y%m%d_%H%M%S')
    reports, traces = {}, []
    for preset in presets:
        bag = runs_dir / f'demo_{preset}_{stamp}'
        runs_dir.mkdir(parents=True, exist_ok=True)
        _run(preset, rpm, bag)
        _say(f'[demo] analysing {bag}')
        report = analyze_bag(bag, plot_dir=runs_dir / f'{bag.name}_plots')
        # where the recorded throttle changed: the node applies the tip-out at a chunk
        t_tip = next((s['start_s'] for s in report['segments'] if s['condition'] != 'wot'),
                     WOT_S)
        print(format_table(report))
        for path in report['plots']:
            _say(f'[demo] plot: {path}')
        reports[preset] = report
        description = read_description(BagReader(bag)) or {}
        backlash = description.get('couplings', {}).get('unloaded_mesh', {}).get('backlash_m')
        traces.append((preset, t_tip, *_around(bag, t_tip), backlash))
        _say(f'[demo] bag: {bag} (open it with ros2 bag info / play, or rattle-replay)')
    _say(f"[demo] the paper's tip-out at {rpm:g} rpm, clutch by clutch (Tables 4 and 6):")
    print(side_by_side(reports, rpm))
    path = plot_tip_out(traces, runs_dir / f'demo_{stamp}_tip_out.png',
                        title=f'tip-out at {rpm:g} rpm: the unloaded pair')
    _say(f'[demo] plot of the tip-out: {path}')
    return 0
