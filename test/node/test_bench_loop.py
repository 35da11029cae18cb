"""The node bench's loop_pieces case: where the integration thread's CPU goes, per chunk."""

import pytest

from rattle_sim.bench.node import format_case
from rattle_sim.bench.node_loop import loop_pieces, PIECES

pytestmark = pytest.mark.ros


def test_loop_pieces_time_every_step_of_a_chunk_at_each_loop_period():
    figures = loop_pieces(preset='clutch_c', loop_periods_s=(0.002,), chunks=20)
    assert set(figures) == {'2 ms loop', '2 ms loop, recording'}
    for f in figures.values():
        assert f['periods_per_chunk'] == 2  # 1 ms publish periods, 2 ms chunks at real time
        assert all(f[piece] > 0.0 for piece in PIECES)
        assert f['total'] == pytest.approx(sum(f[piece] for piece in PIECES))
        # 20 chunks of 2 ms: the CPU per simulated second is the chunk's total over 2 ms
        assert f['per_simulated_s'] == pytest.approx(f['total'] * 1e-6 / 2e-3, rel=1e-6)
    line = format_case('loop_pieces', figures)
    assert '2 ms loop, recording: stamps' in line and 'us per chunk of 2 periods' in line


def test_the_page_names_each_install_once_in_its_thread_table():
    from rattle_sim.bench.node import page_lines
    figures = {'cpu_s_per_simulated_s': {'rattle_loop': 0.12}, 'total_cpu_s_per_s': 0.12,
               'node_cpu_s_per_s': 0.12}
    report = {'preset': 'clutch_a', 'rpm': 1800.0, 'executable': 'this install',
              'cases': {'real_time_subscribed': figures}}
    baseline = dict(report, executable='/old/bin/sim_node')
    headings = [line for line in page_lines(report, baseline) if 'by thread' in line]
    assert headings == ['## CPU s per simulated s, by thread (this install)',
                        '## CPU s per simulated s, by thread (baseline: /old/bin/sim_node)']
