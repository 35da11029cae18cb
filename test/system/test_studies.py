"""Studies on Dask: distributed equals serial, dead workers, failed cells, kill and resume.

One 2-worker LocalCluster serves the in-process tests of this module; the kill and
resume tests run the installed ``rattle-sim`` in its own process group.  Cells are
short fixed-duration runs (windows of 5 firing cycles) to keep the module quick.
"""

from dataclasses import replace
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

from rattle_sim.errors import EXIT_INTERRUPTED
from rattle_sim.model.presets import load_preset
from rattle_sim.model.scenario import build_scenario
from rattle_sim.solve.engines import DEFAULT_ENGINE
from rattle_sim.solve.simulate import simulate, SteadyState
from rattle_sim.studies.expand import expand
from rattle_sim.studies.runner import dask_client, run_study
from rattle_sim.studies.spec import load_study

RATTLE_SIM = Path(sys.executable).with_name('rattle-sim')

DURATION_S = 0.1
CYCLES = 5

#: Clutch A's hysteresis as data/clutch_a.yaml writes it (Table 1) [kgf m].
A_HYSTERESIS = [0.1, 0.2, 2.0, 2.7]

#: The metrics compared between the distributed and the serial run (timings excluded).
METRIC_KEYS = ('pp_acceleration_m_s2', 'impact', 'out_of_contact_fraction',
               'impacts_per_cycle', 'displacement_min_m', 'displacement_max_m')


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / 'study.yaml'
    path.write_text(text, encoding='utf-8')
    return path


def _eight_cells(tmp_path: Path) -> Path:
    return _write(tmp_path, 'name: eight\nbase: clutch_a\nconditions: [wot, coast]\n'
                  'rpm: [1800, 3000]\naxes:\n  clutch.hysteresis_kgfm[3]: [2.0, 4.0]\n'
                  f'options: {{duration_s: {DURATION_S}, steady: {{cycles: {CYCLES}}}}}\n')


@pytest.fixture(scope='module')
def client():
    """Yield a client of one 2-worker LocalCluster shared by this module's tests."""
    with dask_client(workers=2) as connected:
        yield connected


def test_a_study_on_two_workers_gives_the_rows_of_a_serial_run(client, tmp_path: Path) -> None:
    """8 cells on the cluster equal the same scenarios simulated here, built by hand."""
    spec = load_study(str(_eight_cells(tmp_path)))
    cells = expand(spec)
    assert len(cells) == 8
    outcome = run_study(cells, name=spec.name, out=tmp_path / 'out', client=client,
                        stream=None)
    assert (outcome.computed, outcome.reused, outcome.failed) == (8, 0, 0)
    seen = set()
    for record in outcome.records:
        inputs = record['inputs']
        h4 = inputs['clutch.hysteresis_kgfm[3]']
        seen.add((inputs['condition'], inputs['rpm'], h4))
        preset = load_preset('clutch_a', overrides={
            'clutch': {'hysteresis_kgfm': A_HYSTERESIS[:3] + [h4]}})
        serial = simulate(build_scenario(preset, inputs['condition'], inputs['rpm']),
                          duration_s=DURATION_S, steady=SteadyState(cycles=CYCLES)).to_dict()
        for gear in ('engaged', 'unloaded'):
            for key in METRIC_KEYS:
                assert record[gear][key] == serial[gear][key], (inputs, gear, key)
        assert record['clutch'] == serial['clutch']
        assert record['simulated_s'] == serial['simulated_s']
        assert record['converged'] == serial['converged']
        assert record['error'] is None and record['engine'] == DEFAULT_ENGINE
    assert seen == {(c, r, h) for c in ('wot', 'coast') for r in (1800.0, 3000.0)
                    for h in (2.0, 4.0)}
    import pandas as pd
    table = pd.read_parquet(tmp_path / 'out' / 'results.parquet')
    assert list(table['index']) == list(range(8))
    assert list(table['unloaded.pp_acceleration_m_s2']) == [
        r['unloaded']['pp_acceleration_m_s2'] for r in outcome.records]


def test_a_worker_killed_mid_cell_is_retried_and_the_study_completes(
        client, tmp_path: Path) -> None:
    """A cell whose worker process dies on its first attempt runs again and succeeds."""
    spec = load_study(str(_eight_cells(tmp_path)))
    cells = expand(spec)[:3]
    marker = tmp_path / 'crashed'
    cells[1] = replace(cells[1], crash_marker=str(marker))
    outcome = run_study(cells, name=spec.name, out=tmp_path / 'out', client=client,
                        stream=None)
    assert marker.exists(), 'the worker did not crash'
    dead = int(marker.read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(dead, 0)  # the worker that ran the first attempt is gone
    assert (outcome.computed, outcome.failed) == (3, 0)
    assert all(r['error'] is None for r in outcome.records)
    assert outcome.records[1]['unloaded']['pp_acceleration_m_s2'] > 0.0


def test_a_cell_that_fails_twice_becomes_a_row_with_its_error(client, tmp_path: Path) -> None:
    """A cell raising on every attempt is a row with the error; the other cells finish."""
    spec = load_study(str(_eight_cells(tmp_path)))
    cells = expand(spec)[:3]
    # A marker that cannot be written makes every attempt of that cell raise.
    cells[0] = replace(cells[0], crash_marker=str(tmp_path / 'missing' / 'marker'))
    outcome = run_study(cells, name=spec.name, out=tmp_path / 'out', client=client,
                        stream=None)
    assert (outcome.computed, outcome.failed) == (3, 1)
    assert outcome.records[0]['error'].startswith('FileNotFoundError')
    assert outcome.records[0]['inputs'] == cells[0].inputs
    assert [r['error'] for r in outcome.records[1:]] == [None, None]
    import pandas as pd
    csv = pd.read_csv(tmp_path / 'out' / 'results.csv')
    assert csv['error'].notna().tolist() == [True, False, False]


def _journal_lines(out: Path) -> int:
    path = out / 'journal.jsonl'
    return len(path.read_text().splitlines()) if path.exists() else 0


#: Runs argv[1:] with SIGINT at its default, as a terminal starts a command: a suite run
#: as a background job (``make test &``) ignores SIGINT, its children inherit that, and
#: Python then installs no Ctrl-C handler (the study would finish instead of stopping).
AS_FROM_A_TERMINAL = ('import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); '
                      'os.execv(sys.argv[1], sys.argv[1:])')


def _start(study: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, '-c', AS_FROM_A_TERMINAL, str(RATTLE_SIM), 'study',
                             str(study), '--out', str(out), '--workers', '1', '--no-plots',
                             '--json', *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _kill_after(proc: subprocess.Popen, out: Path, cells: int, sig: int) -> None:
    """Send ``sig`` to the process group once the journal holds ``cells`` records."""
    deadline = time.monotonic() + 120.0
    while _journal_lines(out) < cells:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, 'the study did not progress'
        time.sleep(0.01)
    os.killpg(proc.pid, sig)


def _assert_group_gone(pgid: int) -> None:
    deadline = time.monotonic() + 10.0
    while True:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        assert time.monotonic() < deadline, 'worker processes outlived the study'
        time.sleep(0.05)


def _done(out: Path) -> int:
    from rattle_sim.studies.store import ResultStore
    return len(ResultStore(out).done())


def test_a_killed_study_resumes_computing_only_the_missing_cells(tmp_path: Path) -> None:
    """Ctrl-C (exit 130) and SIGKILL mid-study keep every finished cell; --resume does the rest.

    Its --json counts say so, and each cell has the run --json keys plus inputs.
    """
    total = 12
    study = _write(tmp_path, 'name: killed\nbase: clutch_c\nconditions: [wot, coast]\n'
                   'rpm: {from: 1800, to: 3000, step: 240}\n'
                   # cells of ~0.5 s wall (dopri5, 3 s): the kill lands mid-study
                   'options: {duration_s: 3.0, engine: dopri5, steady: {cycles: 5}}\n')
    out = tmp_path / 'out'
    proc = _start(study, out)
    _kill_after(proc, out, 2, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == EXIT_INTERRUPTED, err
    assert 'Traceback' not in err and 'rerun with --resume' in err
    _assert_group_gone(proc.pid)  # the cluster's worker processes were shut down too
    first = _done(out)
    assert 2 <= first < total
    proc = _start(study, out, '--resume')
    _kill_after(proc, out, 2, signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    second = _done(out)
    assert first + 2 <= second < total
    proc = _start(study, out, '--resume')
    stdout, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    data = json.loads(stdout)
    assert (data['computed'], data['reused'], data['failed']) == (total - second, second, 0)
    assert data['out'] == str(out) and len(data['cells']) == total
    for cell in data['cells']:
        for key in ('engaged', 'unloaded', 'converged', 'simulated_s', 'wall_s', 'inputs'):
            assert key in cell
        assert set(cell['inputs']) >= {'base', 'condition', 'rpm'}
    assert sorted((c['inputs']['condition'], c['inputs']['rpm']) for c in data['cells']) == \
        sorted((c, r) for c in ('wot', 'coast') for r in (1800.0, 2040.0, 2280.0, 2520.0,
                                                          2760.0, 3000.0))
    assert not (out / 'journal.jsonl').exists()
    assert _done(out) == total


def test_a_second_run_into_the_same_folder_needs_resume(tmp_path: Path) -> None:
    """Without --resume, a folder that holds results is refused (exit 2), not overwritten."""
    (tmp_path / 'out').mkdir()
    (tmp_path / 'out' / 'journal.jsonl').write_text('')
    proc = subprocess.run([str(RATTLE_SIM), 'study', str(_eight_cells(tmp_path)), '--out',
                           str(tmp_path / 'out')], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'pass --resume' in proc.stderr


def test_the_guideline_report_runs_on_a_small_built_in_study(tmp_path: Path) -> None:
    """`study fig18c_stopper --guidelines` judges guideline 3 from the stored cells."""
    out = tmp_path / 'stopper'
    proc = subprocess.run([str(RATTLE_SIM), 'study', 'fig18c_stopper', '--guidelines',
                           '--duration', '0.2', '--workers', '1', '--out', str(out),
                           '--json', '--quiet'], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    findings = {f['number']: f for f in report['guidelines']}
    assert sorted(findings) == [1, 2, 3, 4, 5]
    assert all(findings[n]['verdict'] == 'not run' for n in (1, 2, 4, 5))
    third = findings[3]
    assert third['verdict'] in ('confirmed', 'mixed', 'not confirmed')
    import pandas as pd
    table = pd.read_parquet(out / 'results.parquet')
    coast = table[table['condition'] == 'coast']
    fraction = coast['clutch.stopper_contact_fraction']
    touched = coast[fraction > 0]['unloaded.pp_acceleration_m_s2']
    free = coast[fraction == 0]['unloaded.pp_acceleration_m_s2']
    comparisons = {c['point']: c for c in third['comparisons']}
    if len(touched) and len(free):
        c = comparisons['coast 3000 rpm']
        assert c['pp_recommended_m_s2'] == pytest.approx(free.median())
        assert c['pp_other_m_s2'] == pytest.approx(touched.median())
    assert 'wot 1800 rpm' not in comparisons  # WOT never reaches the stopper
    assert (out / 'one_factor_coast_stopper_negative_angle_deg.png').read_bytes()[:4] == \
        b'\x89PNG'


def test_a_study_varies_a_gearbox_pairs_own_damping_ratio(tmp_path: Path) -> None:
    """``damping.coupling_ratios.fifth_mesh``, a coupling of five_speed's own, is created."""
    study = _write(tmp_path, 'name: fifth\nbase: five_speed\nconditions: [wot]\nrpm: [3000]\n'
                   'axes:\n  damping.coupling_ratios.fifth_mesh: [0.02, 0.2]\n'
                   f'options: {{duration_s: {DURATION_S}, steady: {{cycles: {CYCLES}}}}}\n')
    proc = subprocess.run([str(RATTLE_SIM), 'study', str(study), '--workers', '1', '--out',
                           str(tmp_path / 'out'), '--json', '--quiet', '--no-plots'],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    low, high = json.loads(proc.stdout)['cells']
    path = 'damping.coupling_ratios.fifth_mesh'
    assert [c['inputs'][path] for c in (low, high)] == [0.02, 0.2]
    assert not low['error'] and not high['error']
    for name, c in low['damping'].items():  # zeta_j x 10 on the fifth mesh, the rest alike
        assert high['damping'][name] == pytest.approx(c * (10.0 if name == 'fifth_mesh' else
                                                           1.0), rel=1e-9), name
    bad = _write(tmp_path, 'name: paper_name\nbase: five_speed\nconditions: [wot]\n'
                 'rpm: [3000]\naxes:\n  damping.coupling_ratios.unloaded_mesh: [0.02]\n')
    proc = subprocess.run([str(RATTLE_SIM), 'study', str(bad), '--workers', '1', '--out',
                           str(tmp_path / 'bad')], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert 'unknown coupling; choose from clutch_damper, input_shaft, first_mesh' in proc.stderr


def test_design_check_of_the_dmf_exits_0_as_rattle_free(tmp_path: Path) -> None:
    """The dual-mass flywheel (Table 6: no impact) passes the check: exit 0, no violation."""
    proc = subprocess.run([str(RATTLE_SIM), 'design-check', 'dmf', '--duration', '0.3',
                           '--workers', '1', '--out', str(tmp_path / 'check'), '--quiet',
                           '--no-plots'], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith('design check of dmf: rattle-free (26 cells)')
    assert 'guidelines violated: none' in proc.stdout


def test_design_check_of_clutch_a_exits_3_and_names_the_violated_guidelines(
        tmp_path: Path) -> None:
    """Clutch A rattles (exit 3); it touches its coast stopper and is asymmetric."""
    proc = subprocess.run([str(RATTLE_SIM), 'design-check', 'clutch_a', '--duration', '0.3',
                           '--workers', '1', '--out', str(tmp_path / 'check'), '--json',
                           '--quiet', '--no-plots'],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 3, proc.stderr
    check = json.loads(proc.stdout)
    assert check['rattle_free'] is False and check['cells'] == 26 and check['rattles']
    assert {(s['condition'], s['rpm']) for s in check['standard']} == {('wot', 1800.0),
                                                                       ('coast', 3000.0)}
    numbers = {v['guideline'] for v in check['violations']}
    assert {3, 5} <= numbers


def test_a_study_runs_on_an_existing_cluster_given_by_scheduler(tmp_path: Path) -> None:
    """`--scheduler tcp://...` runs the cells on a `dask scheduler` + `dask worker` cluster."""
    dask = Path(sys.executable).with_name('dask')
    scheduler_file = tmp_path / 'scheduler.json'
    scheduler = subprocess.Popen([str(dask), 'scheduler', '--host', '127.0.0.1', '--port', '0',
                                  '--no-dashboard', '--scheduler-file', str(scheduler_file)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                 start_new_session=True)
    worker = None
    try:
        deadline = time.monotonic() + 60.0
        while not scheduler_file.exists() or not scheduler_file.read_text():
            assert time.monotonic() < deadline and scheduler.poll() is None
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())['address']
        worker = subprocess.Popen([str(dask), 'worker', address, '--nworkers', '1',
                                   '--nthreads', '1', '--no-dashboard'],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)
        import distributed
        with distributed.Client(address, timeout='30s') as probe:
            probe.wait_for_workers(1, timeout=60)
        proc = subprocess.run([str(RATTLE_SIM), 'study', str(_eight_cells(tmp_path)),
                               '--scheduler', address, '--out', str(tmp_path / 'out'),
                               '--json', '--no-plots'],
                              capture_output=True, text=True, timeout=180)
        assert proc.returncode == 0, proc.stderr
        data = json.loads(proc.stdout)
        assert (data['computed'], data['failed']) == (8, 0)
        assert f'{address}, 1 worker' in proc.stderr
    finally:
        for process in (worker, scheduler):
            if process is not None and process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
                process.wait(timeout=30)


def test_an_unreachable_scheduler_is_a_one_line_error(tmp_path: Path) -> None:
    """A scheduler that does not answer fails in one line (exit 1), with no traceback."""
    env = dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT='2s')
    proc = subprocess.run([str(RATTLE_SIM), 'study', str(_eight_cells(tmp_path)),
                           '--scheduler', 'tcp://127.0.0.1:9', '--out', str(tmp_path / 'o')],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 1
    assert 'Traceback' not in proc.stderr
    assert 'cannot reach the Dask scheduler at tcp://127.0.0.1:9' in proc.stderr
    assert not (tmp_path / 'o' / 'journal.jsonl').exists()  # a rerun needs no --resume
