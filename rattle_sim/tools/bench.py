"""Benchmark: real-time factor, work counters and accuracy of every reproduce cell.

The real-time factor is simulated seconds per wall-clock second on one core
with a warm JIT.  The accuracy check compares each no-impact cell's P-P at the
default tolerance against the same integrator at rtol 1e-10 (same sample
rate, same duration).  A step profile attributes integrator steps to the
clutch's stick phases (hysteresis sign flips), to gear impacts, or to the
rest (mostly gear-mesh ringing).
"""

import statistics
import time
from typing import Callable, Union

import numpy as np

from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.dopri import DEFAULT_RTOL, DopriStepper
from rattle_sim.solve.engines import DEFAULT_SAMPLE_RATE_HZ, EngineOptions
from rattle_sim.solve.simulate import simulate, warm_up
from rattle_sim.solve.trace import contact_side, NO_IMPACT, relative_change
from rattle_sim.tools.reproduce import paper_cells

#: Tolerance of the accuracy reference.
REFERENCE_RTOL = 1e-10

#: Required agreement of the default accuracy with the reference.
ACCURACY_GOAL = 0.01

#: Real-time factor goal of the worst cell.
RTF_GOAL = 10.0

#: Chunk length of the step profile [s].
PROFILE_CHUNK_S = 2e-4

#: Clutch twist rate below which a chunk counts as a stick phase [rad/s].
STICK_RATE = 1e-2


def step_profile(scenario, *, start_s: float = 0.5, length_s: float = 0.2,
                 rtol: float = DEFAULT_RTOL) -> dict:
    """Return the share of steps spent in stick phases, impacts and the rest.

    The run is advanced in short chunks; each chunk is attributed to a
    stick phase if the clutch twist rate falls below :data:`STICK_RATE`, else
    to an impact if a mesh changes contact state, else to the rest.
    """
    integrator = DopriStepper(scenario, EngineOptions(rtol=rtol))
    integrator.advance(start_s)
    layout = integrator.layout
    counts = {'clutch_stick': 0, 'gear_impacts': 0, 'other': 0}
    t = start_s
    while t < start_s + length_s - 1e-12:
        before = integrator.nstep + integrator.nreject
        t += PROFILE_CHUNK_S
        rows = integrator.advance(t)
        steps = integrator.nstep + integrator.nreject - before
        rate = np.abs(rows[:, layout.column('clutch_damper', 'rate')])
        impact = False
        for name in ('engaged_mesh', 'unloaded_mesh'):
            side = contact_side(rows[:, layout.column(name, 'delta')],
                                scenario.half_backlash(name))
            impact = impact or bool(np.any(side[1:] != side[:-1]))
        key = 'clutch_stick' if rate.size and rate.min() < STICK_RATE else (
            'gear_impacts' if impact else 'other')
        counts[key] += steps
    total = max(sum(counts.values()), 1)
    result = {k: v / total for k, v in counts.items()}
    result['steps_per_s'] = total / length_s
    return result


def run_bench(*, duration_s: float = 1.0, rtol: float = DEFAULT_RTOL,
              sample_rate_hz: float = DEFAULT_SAMPLE_RATE_HZ, accuracy: bool = True,
              profile: bool = True, repeat: int = 3,
              progress: Union[Callable[[str], None], None] = None) -> dict:
    """Benchmark every reproduce cell and return a JSON-ready report.

    Each cell runs ``repeat`` times; its real-time factor is the median run
    (the best is reported too).  The goal is checked on the median.

    :param duration_s: simulated duration per cell [s]
    :param repeat: runs per cell
    :param rtol: tolerance under test (the default accuracy)
    :param sample_rate_hz: output sample rate [Hz]
    :param accuracy: also run the rtol 1e-10 reference on no-impact cells
    :param profile: also attribute steps to stick phases, impacts and the rest
    :param progress: optional callback(message)
    """
    say = progress or (lambda message: None)
    jit_s = warm_up()
    say(f'JIT ready in {jit_s:.2f} s')
    cells = []
    for cell in paper_cells():
        scenario = build_scenario(cell.preset, cell.condition, cell.rpm)
        walls = []
        for _ in range(max(repeat, 1)):
            start = time.perf_counter()
            result = simulate(scenario, duration_s=duration_s,
                              options=EngineOptions(sample_rate_hz=sample_rate_hz, rtol=rtol))
            walls.append(time.perf_counter() - start)
        wall = statistics.median(walls)
        entry = {'preset': cell.preset, 'condition': cell.condition, 'rpm': cell.rpm,
                 'real_time_factor': duration_s / wall,
                 'best_real_time_factor': duration_s / min(walls), 'wall_s': wall,
                 'simulated_s': duration_s, **result.solver,
                 'engaged_pp_m_s2': result.engaged.pp_acceleration_m_s2,
                 'unloaded_pp_m_s2': result.unloaded.pp_acceleration_m_s2,
                 'impact': result.unloaded.impact}
        if accuracy and result.unloaded.impact == NO_IMPACT and \
                result.engaged.impact == NO_IMPACT:
            ref = simulate(scenario, duration_s=duration_s,
                           options=EngineOptions(sample_rate_hz=sample_rate_hz,
                                                 rtol=REFERENCE_RTOL))
            entry['accuracy'] = {
                'reference_rtol': REFERENCE_RTOL,
                'engaged_rel_error': relative_change(result.engaged.pp_acceleration_m_s2,
                                                     ref.engaged.pp_acceleration_m_s2),
                'unloaded_rel_error': relative_change(result.unloaded.pp_acceleration_m_s2,
                                                      ref.unloaded.pp_acceleration_m_s2)}
        if profile:
            entry['step_profile'] = step_profile(scenario, rtol=rtol)
        cells.append(entry)
        say(f'{cell.preset:16s} {cell.condition:5s} {cell.rpm:5.0f} rpm  '
            f"RTF {entry['real_time_factor']:5.1f} (best {entry['best_real_time_factor']:5.1f})"
            f"  steps {entry['nstep']:7d}  "
            f"rejected {entry['nreject']:6d}  nfev {entry['nfev']:8d}")
    worst = min(cells, key=lambda c: c['real_time_factor'])
    errors = [max(c['accuracy']['engaged_rel_error'], c['accuracy']['unloaded_rel_error'])
              for c in cells if 'accuracy' in c]
    return {
        'rtol': rtol, 'sample_rate_hz': sample_rate_hz, 'duration_s': duration_s,
        'repeat': repeat,
        'jit_ready_s': jit_s, 'cells': cells,
        'worst_real_time_factor': worst['real_time_factor'],
        'worst_cell': f"{worst['preset']} {worst['condition']} {worst['rpm']:.0f}",
        'rtf_goal': RTF_GOAL, 'rtf_goal_met': worst['real_time_factor'] >= RTF_GOAL,
        'accuracy_goal': ACCURACY_GOAL,
        'worst_accuracy_error': max(errors) if errors else None,
        'accuracy_goal_met': bool(errors) and max(errors) <= ACCURACY_GOAL,
    }


def sample_rate_study(preset: str = 'clutch_a', condition: str = 'wot', rpm: float = 1800.0, *,
                      rates=(12.5e3, 25e3, 50e3, 100e3, 200e3, 400e3),
                      duration_s: float = 1.0) -> list:
    """Return the P-P at rising sample rates, to show convergence of the impact peaks."""
    scenario = build_scenario(preset, condition, rpm)
    rows = []
    for rate in rates:
        r = simulate(scenario, duration_s=duration_s, options=EngineOptions(sample_rate_hz=rate))
        rows.append({'sample_rate_hz': rate,
                     'engaged_pp_m_s2': r.engaged.pp_acceleration_m_s2,
                     'unloaded_pp_m_s2': r.unloaded.pp_acceleration_m_s2})
    return rows
