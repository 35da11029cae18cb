"""The dated benchmark pages: each holds the machine, the command, its bench's figures and spread.

The record and study benches take minutes, so their pages are built here from reports of
the benches' own shape (the engine bench's page is written by a real short run in
``test/system/test_engine_cli.py``).
"""

import datetime

from rattle_sim.bench import page, record, study


def _record_report() -> dict:
    def profile(mb, cpu, lo, hi):
        return {'mb_per_s': mb, 'node_cpu_s_per_s': cpu, 'writer_cpu_s_per_s': 0.044,
                'real_time_factor': 7.25, 'dropped': 0, 'node_cpu_s_per_s_range': [lo, hi]}
    return {'preset': 'clutch_a', 'rpm': 1800.0,
            'node': {'short_s': 3.0, 'long_s': 13.0, 'repeat': 3,
                     'none': profile(0.0, 0.101, 0.097, 0.125),
                     'analysis': profile(2.45, 0.152, 0.149, 0.171),
                     'full': profile(15.75, 0.183, 0.180, 0.2)},
            'writer': {p: {'profile': p, 'simulated_s': 20.0, 'real_time_factor': 17.4,
                           'producer_cpu_s_per_s': 0.021, 'dropped': 0, 'writer_cpu_s': 0.9,
                           'error': None} for p in ('analysis', 'full')},
            'analysis': {'simulated_s': 120.0, 'bag_mb': 294.2, 'record_real_time_factor': 3.1,
                         'analyze_exit_code': 0, 'analyze_peak_rss_mb': 218.4,
                         'analyze_wall_s': 5.93, 'replay_exit_code': 0,
                         'replay_peak_rss_mb': 171.9, 'replay_wall_s': 101.5,
                         'unloaded_pp_m_s2': 5232.0}}


def _study_report() -> dict:
    runs = [{'workers': n, 'cells': 24, 'failed': 0, 'wall_s': 1.8 / n,
             'walls_s': [1.7 / n, 1.8 / n, 2.1 / n], 'cells_per_min': 800.0 * n,
             'best_cells_per_min': 840.0 * n, 'cluster_start_s': 2.1, 'load_average_1min': 0.3,
             'simulated_s_per_cell': 1.0, 'cell_wall_s_median': 0.048} for n in (1, 2)]
    report = {'study': 'bench_24', 'engine': 'exact', 'cells': 24, 'repeat': 3, 'runs': runs,
              'scaling': 2.0, 'ideal_scaling': 2.0, 'efficiency': 1.0, 'map_cells': 1000,
              'map_minutes': 0.6, 'map_workers': 2}
    report['quiet_cells'] = [{'cell': 'clutch_c wot 1800', 'auto_method': 'shooting',
                              'shooting_s': 0.0063, 'simulate_10s_s': 0.162, 'speedup': 25.7}]
    report['map'] = {'study': 'bench_map', 'workers': 2, 'map_cells': 1000, 'map_goal_s': 30.0,
                     'speedup': 6.5, 'runs': [
                         {'method': m, 'cells': 150, 'failed': 0, 'wall_s': w,
                          'load_average_1min': 1.0, 'map_s': w * 1000 / 150,
                          'solved_by': by, 'cell_wall_s_median': {}, 'simulated_s_per_cell': {}}
                         for m, w, by in (('simulate', 12.07, {'simulate': 150}),
                                          ('auto', 1.85, {'shooting': 148, 'simulate': 2}))]}
    return report


def test_a_page_names_the_date_the_command_and_the_machine(tmp_path):
    path = page.write_page(tmp_path / 'pages', 'record', 'Record bench', ['body'],
                           load_start=(1.0, 2.0, 3.0), load_end=(0.5, 0.25, 0.125),
                           argv=['rattle-sim', 'bench', '--record', '--markdown', 'docs/x y'],
                           speed_start=0.2, speed_end=0.3125)
    assert path == tmp_path / 'pages' / f'record-{datetime.date.today().isoformat()}.md'
    lines = path.read_text().splitlines()
    assert lines[0] == f'# Record bench ({datetime.date.today().isoformat()})'
    assert "Command: `rattle-sim bench --record --markdown 'docs/x y'`" in lines
    assert '- Load average (1, 5, 15 min) at the start: 1.00, 2.00, 3.00; at the end: 0.50, '\
        '0.25, 0.12' in lines
    assert any(line.startswith('- Processor: ') and 'logical cores' in line for line in lines)
    assert '- Speed probe (a 3,000,000-step Python loop, best of 3; lower is faster): 0.200 s '\
        'at the start, 0.312 s at the end' in lines
    assert lines[-1] == 'body'


def test_the_speed_probe_times_its_loop():
    assert 0.0 < page.speed_probe_s(rounds=1) < 60.0


def test_the_record_page_holds_every_figure_with_the_node_cpu_spread():
    text = '\n'.join(record.page_lines(_record_report()))
    assert '| analysis | 2.45 | 0.152 | 0.149-0.171 | 0.044 | 7.25 | 0 |' in text
    assert '| no recording | - | 0.101 | 0.097-0.125 |' in text
    assert '| full | 20 | 17.4 | 0.021 | 0 |' in text
    assert 'A 120-s free-running recording (294 MB), one run each:' in text
    assert '`rattle-analyze`: peak resident memory 218 MB in 5.9 s (exit code 0)' in text
    assert '`rattle-replay --rate 1000 --delay 0`: peak resident memory 172 MB in 101.5 s' in text
    assert 'the median' in text and '3 times' in text


def test_the_study_page_holds_the_rates_their_spread_and_the_printed_summary():
    report = _study_report()
    text = '\n'.join(study.page_lines(report))
    assert '| 1 | 1.80 | 1.70-2.10 | 800 | 840 | 2.1 | 0.048 | 0.3 |' in text
    assert '| 2 | 0.90 | 0.85-1.05 | 1600 | 1680 |' in text
    assert study.format_study_bench(report) in text
    assert '| clutch_c wot 1800 | 6.3 | 162.0 | 25.7 | shooting |' in text
    assert '| auto | 150 | 1.85 | shooting 148, simulate 2 | 12.3 | 1.0 |' in text
    assert study.format_map_bench(report['map'], report['quiet_cells']) in text


def _gearbox_cell(loose: int, seconds: float, rpm: float = 1800.0) -> dict:
    return {'preset': f'gearbox_{loose}', 'condition': 'wot', 'rpm': rpm,
            'loose_pairs': loose, 'exact_s_per_simulated_s': seconds}


def test_the_gearbox_scaling_holds_the_ratio_to_the_fewest_loose_pairs():
    """Cost ratios against the one-pair cell; linear where t(n)/t(1) <= n, per speed."""
    from rattle_sim.bench.engines import gearbox_scaling, scaling_line

    within = gearbox_scaling([_gearbox_cell(4, 0.06), _gearbox_cell(1, 0.016),
                              _gearbox_cell(2, 0.02)])
    assert len(within) == 1 and within[0]['at_most_linear']
    assert [r['loose_pairs'] for r in within[0]['rows']] == [1, 2, 4]
    assert [round(r['ratio'], 3) for r in within[0]['rows']] == [1.0, 1.25, 3.75]
    assert 'at most linear in the loose pairs: met' in scaling_line(within[0])
    beyond = gearbox_scaling([_gearbox_cell(1, 0.01), _gearbox_cell(4, 0.041),
                              _gearbox_cell(1, 0.01, rpm=3000.0)])
    assert [g['at_most_linear'] for g in beyond] == [False, True]  # 4.1x > 4x; alone
    assert 'NOT met' in scaling_line(beyond[0])


def test_the_gearbox_scaling_gives_the_cost_per_event():
    from rattle_sim.bench.engines import gearbox_scaling

    cells = [dict(_gearbox_cell(1, 0.01), exact={'solver': {'events_per_s': {
                 'contact': 700.0, 'separation': 700.0, 'stick': 100.0}}}),
             dict(_gearbox_cell(4, 0.05), exact={'solver': {'events_per_s': {
                 'contact': 4000.0, 'separation': 4000.0, 'stick': 100.0}}})]
    rows = gearbox_scaling(cells)[0]['rows']
    assert [r['events_per_s'] for r in rows] == [1500.0, 8100.0]
    assert [round(r['us_per_event'], 3) for r in rows] == [6.667, 6.173]
