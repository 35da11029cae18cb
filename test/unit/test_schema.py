"""One schema at the boundary: every bad preset file or value is one line naming it, exit 2.

The preset cases run through ``rattle_sim.cli.main`` in this process (what the
installed ``rattle-sim`` runs), a handful also through the installed script in a
subprocess.  Each must exit 2 with exactly one line on stderr that names the field path
and the value as written, and no traceback.
"""

from dataclasses import dataclass
import math
from pathlib import Path
import subprocess
import sys
from typing import Sequence, Tuple, Union

import pytest

from rattle_sim.cli import main
from rattle_sim.errors import ParameterError
from rattle_sim.live.simulation import parse_torque_profile
from rattle_sim.model import operating_point as op
from rattle_sim.model.driveline import Coupling, Driveline, Inertia
from rattle_sim.model.laws import ClutchDamper
from rattle_sim.model.presets import load_preset
from rattle_sim.model.schema import (
    TORQUE_MAX_NM, torque_profile_values, validate_preset, WINDOW_CYCLES_MAX)

#: Clutch A's section of Table 1, key by key, as a preset file writes it.
CLUTCH_A = {
    'stiffness_kgfm_per_deg': '[0.018, 0.11, 1.06, 3.27]',
    'hysteresis_kgfm': '[0.1, 0.2, 2.0, 2.7]',
    'positive_angles_deg': '[3.0, 9.0, 17.0, 22.5]',
    'negative_angles_deg': '[-2.0, -3.0, -5.0, -8.5]',
}
STOPPER_A = 'coast_stopper: {stiffness_kgfm_per_deg: 13.08, negative_angle_deg: -8.51}\n'
DMF = ('flywheel: dual_mass\n'
       'dmf_spring: {stiffness_kgfm_per_deg: [1.0], hysteresis_kgfm: [2.0],\n'
       '             positive_angles_deg: [27.0], negative_angles_deg: [-27.0]}\n'
       'clutch_stiffness_n_m_per_rad: 1.0e4\n')


def preset(extra: str = '', *, stopper: str = STOPPER_A, **clutch: Union[str, None]) -> str:
    """Return clutch A as a preset file, with clutch keys replaced and ``extra`` lines added.

    :param extra: top-level YAML lines appended (merged over data/driveline.yaml)
    :param stopper: the coast_stopper line
    :param clutch: clutch keys replaced by the YAML text given (None drops the key)
    """
    keys = dict(CLUTCH_A, **clutch)
    lines = ''.join(f'  {k}: {v}\n' for k, v in keys.items() if v is not None)
    return f'flywheel: single_mass\nclutch:\n{lines}{stopper}{extra}'


@dataclass(frozen=True)
class Case:
    """A bad preset file and what its one-line error must contain.

    :param name: test id
    :param content: the file's text or bytes; None makes a directory
    :param expect: substrings of the error line (field path and value as written)
    :param args: extra ``params`` arguments
    """

    name: str
    content: Union[str, bytes, None]
    expect: Tuple[str, ...]
    args: Tuple[str, ...] = ()


FILE_CASES = [
    # Unreadable files.
    Case('non_utf8', b'description: caf\xe9\n', ('not a UTF-8 text file',)),
    Case('directory', None, ('is a directory',)),
    Case('empty', '', ('empty preset file',)),
    Case('comments_only', '# nothing here\n', ('empty preset file',)),
    Case('top_level_list', '- clutch\n- 3.27\n', ('expected a mapping at the top level',)),
    Case('malformed_yaml', 'clutch: [1, 2\n', ('malformed YAML', 'line')),
    Case('nul_byte', 'description: a\x00b\n', ('malformed YAML',)),
    # Wrong types.
    Case('clutch_scalar', 'flywheel: single_mass\nclutch: 3.27\n',
         ('clutch = 3.27', 'must be a mapping')),
    Case('stopper_scalar', preset(stopper='coast_stopper: 13.08\n'),
         ('coast_stopper = 13.08', 'must be a mapping')),
    Case('stiffness_scalar', preset(stiffness_kgfm_per_deg='3.27'),
         ('clutch.stiffness_kgfm_per_deg = 3.27', 'must be a list')),
    Case('stiffness_text', preset(stiffness_kgfm_per_deg='[0.018, soft, 1.06, 3.27]'),
         ("clutch.stiffness_kgfm_per_deg[1] = 'soft'", 'must be a number')),
    Case('hysteresis_bool', preset(hysteresis_kgfm='[0.1, true, 2.0, 2.7]'),
         ('clutch.hysteresis_kgfm[1] = True', 'not a boolean')),
    Case('backlash_list', preset('gear_mesh: {backlash_mm: [0.1]}\n'),
         ('gear_mesh.backlash_mm = [0.1]', 'must be a number')),
    Case('engine_table_null', preset('engine: {wot: null}\n'),
         ('engine.wot = None', 'must be a mapping')),
    Case('description_list', preset('description: [a, b]\n'),
         ("description = ['a', 'b']", 'must be a string')),
    Case('flywheel_kind', preset('flywheel: triple_mass\n'),
         ("flywheel = 'triple_mass'", 'single_mass')),
    # Unknown keys: a typo would otherwise be silently ignored.
    Case('typo_clutch_key', preset(stiffness_kgfm_per_deg=None,
                                   stifness_kgfm_per_deg='[0.018, 0.11, 1.06, 3.27]'),
         ('clutch.stifness_kgfm_per_deg = [0.018', "did you mean 'stiffness_kgfm_per_deg'")),
    Case('typo_top_key', preset('gear_radius_mm: {engaged_input: 35.5}\n'),
         ("gear_radius_mm = {'engaged_input': 35.5}", "did you mean 'gear_radii_mm'")),
    Case('drag_name_typo', preset('drag_torques: {1800: {vehicel: 189.0}}\n'),
         ("drag_torques.1800.vehicel = 'vehicel'", 'drag sign')),
    # NaN and inf.
    Case('nan_inertia', preset('inertias_kg_m2: {hub: .nan}\n'),
         ('inertias_kg_m2.hub = nan', 'must be finite')),
    Case('inf_mesh_stiffness', preset('gear_mesh: {stiffness_n_per_m: .inf}\n'),
         ('gear_mesh.stiffness_n_per_m = inf', 'must be finite')),
    Case('nan_phase', preset('engine: {idle: {phases: [-1.9, .nan, 2.25, 0.64, -0.38, -1.37]}}\n'),
         ('engine.idle.phases[1] = nan', 'must be finite')),
    # Zero where a division follows, and magnitudes outside physical sense.
    Case('zero_gear_radius', preset('gear_radii_mm: {engaged_input: 0}\n'),
         ('gear_radii_mm.engaged_input = 0:', '[1, 1000] mm')),
    Case('zero_inertia', preset('inertias_kg_m2: {hub: 0}\n'), ('inertias_kg_m2.hub = 0:',)),
    Case('huge_inertia', preset('inertias_kg_m2: {vehicle: 1.0e9}\n'),
         ('inertias_kg_m2.vehicle = 1000000000.0', 'kg m^2')),
    Case('zero_cylinders', preset('engine: {cylinders: 0}\n'), ('engine.cylinders = 0:',)),
    Case('forty_cylinders', preset('engine: {cylinders: 40}\n'), ('engine.cylinders = 40:',)),
    Case('fractional_cylinders', preset('engine: {cylinders: 4.5}\n'),
         ('engine.cylinders = 4.5', 'must be an integer')),
    Case('three_strokes', preset('engine: {strokes: 3}\n'), ('engine.strokes = 3', '[2, 4]')),
    Case('zero_mesh_stiffness', preset('gear_mesh: {stiffness_n_per_m: 0}\n'),
         ('gear_mesh.stiffness_n_per_m = 0:',)),
    Case('huge_backlash', preset('gear_mesh: {backlash_mm: 50}\n'),
         ('gear_mesh.backlash_mm = 50:', 'mm')),
    Case('zero_shaft_stiffness', preset('input_shaft_stiffness_n_m_per_rad: 0\n'),
         ('input_shaft_stiffness_n_m_per_rad = 0:',)),
    Case('zero_clutch_smoothing', preset('clutch_smoothing: 0\n'), ('clutch_smoothing = 0:',)),
    Case('negative_damping_ratio', preset('damping: {ratio: -0.1}\n'),
         ('damping.ratio = -0.1', '[0, 1]')),
    Case('dmf_primary_fraction_one', DMF + 'dual_mass_flywheel: {primary_fraction: 1.0}\n',
         ('dual_mass_flywheel.primary_fraction = 1.0',)),
    Case('torque_1e12', preset('engine: {wot: {1800: {mean: 1.0e12}}}\n'),
         ('engine.wot.1800.mean = 1000000000000.0', '100000 N m')),
    Case('amplitude_1e7',
         preset('engine: {idle: {amplitudes: [41.5, 1.0e7, 4.3, 2.7, 1.8, 1]}}\n'),
         ('engine.idle.amplitudes[1] = 10000000.0',)),
    Case('negative_amplitude',
         preset('engine: {wot: {3000: {amplitudes: [589.6, -143.3, 53.3, 24.2, 14.1]}}}\n'),
         ('engine.wot.3000.amplitudes[1] = -143.3',)),
    Case('phase_in_degrees',
         preset('engine: {wot: {1800: {phases: [-110.0, -2.58, 2.16, 0.72, -0.09]}}}\n'),
         ('engine.wot.1800.phases[0] = -110.0', 'not degrees')),
    Case('negative_drag', preset('drag_torques: {1800: {vehicle: -189.0}}\n'),
         ('drag_torques.1800.vehicle = -189.0',)),
    Case('drag_sign_two', preset('drag_signs: {vehicle: 2}\n'), ('drag_signs.vehicle = 2', '+1')),
    Case('clutch_angle_400', preset(positive_angles_deg='[3.0, 9.0, 17.0, 400]'),
         ('clutch.positive_angles_deg[3] = 400', '90')),
    Case('speed_key_text',
         preset('engine: {wot: {fast: {mean: 1, amplitudes: [], phases: []}}}\n'),
         ("engine.wot.fast = 'fast'", 'engine speeds')),
    Case('speed_key_1e6', preset('drag_torques: {1.0e6: {input_shaft: 1, output_shaft: 1, '
                                 'unloaded_gear: 1, vehicle: 1}}\n'),
         ('drag_torques.1000000.0 = 1000000.0', 'rpm')),
    Case('quoted_number', preset('gear_mesh: {backlash_mm: "0.1"}\n'),
         ("gear_mesh.backlash_mm = '0.1'", 'must be a number')),
    Case('speed_key_negative', preset('engine: {coast_reference: {-3000: {mean: 1, '
                                      'amplitudes: [], phases: []}}}\n'),
         ('engine.coast_reference.-3000 = -3000', 'rpm')),
    # Rules across values.
    Case('phases_shorter', preset('engine: {wot: {1800: {phases: [-1.93, -2.58]}}}\n'),
         ('engine.wot.1800.phases = [-1.93, -2.58]', 'one phase per amplitude (5)')),
    Case('angles_unsorted', preset(positive_angles_deg='[3.0, 9.0, 5.0, 22.5]'),
         ('clutch.positive_angles_deg[2] = 5.0', 'must not decrease')),
    Case('negative_angles_unsorted', preset(negative_angles_deg='[-2.0, -1.0, -5.0, -8.5]'),
         ('clutch.negative_angles_deg[1] = -1.0', 'must not decrease')),
    Case('negative_angles_positive', preset(negative_angles_deg='[2.0, 3.0, 5.0, 8.5]'),
         ('clutch.negative_angles_deg[0] = 2.0', 'negative degrees')),
    Case('hysteresis_short', preset(hysteresis_kgfm='[0.1, 0.2, 2.0]'),
         ('clutch.hysteresis_kgfm = [0.1, 0.2, 2.0]', 'one value per stage (4')),
    Case('stopper_before_last_transition',
         preset(stopper='coast_stopper: {stiffness_kgfm_per_deg: 13.08,\n'
                        '                negative_angle_deg: -3}\n'),
         ('coast_stopper.negative_angle_deg = -3:', 'last transition', '-5 deg')),
    Case('stopper_without_side',
         preset(stopper='coast_stopper: {stiffness_kgfm_per_deg: 13.08}\n'),
         ('coast_stopper = ', 'negative_angle_deg')),
    Case('last_stage_zero', preset(stiffness_kgfm_per_deg='[0.018, 0.11, 1.06, 0.0]'),
         ('clutch.stiffness_kgfm_per_deg[3] = 0.0', 'static twist')),
    Case('preload_reversed', preset(preload='{positive_kgfm: -0.78, negative_kgfm: 0.17}'),
         ('clutch.preload.positive_kgfm = -0.78', 'rise with the twist')),
    Case('drag_rows_differ', preset('drag_torques: {2400: {input_shaft: 20.0}}\n'),
         ('drag_torques.2400 = ', 'same inertias'), ('--rpm', '2700')),
    Case('as_printed_swap_one', preset('as_printed_swap: [hub, hub]\n'),
         ("as_printed_swap = ['hub', 'hub']", 'two different')),
    Case('dmf_with_clutch',
         DMF + 'clutch: {stiffness_kgfm_per_deg: [1.0], hysteresis_kgfm: [1.0],\n'
               '         positive_angles_deg: [20.0], negative_angles_deg: [-20.0]}\n',
         ('clutch = ', 'belongs to flywheel: single_mass')),
    Case('smf_without_clutch', 'flywheel: single_mass\ndescription: no clutch\n',
         ('clutch = None', 'is missing')),
]


def _write(case: Case, tmp_path: Path) -> Path:
    path = tmp_path / f'{case.name}.yaml'
    if case.content is None:
        path.mkdir()
    elif isinstance(case.content, bytes):
        path.write_bytes(case.content)
    else:
        path.write_text(case.content, encoding='utf-8')
    return path


def _main(argv: Sequence[str], capsys: pytest.CaptureFixture) -> Tuple[int, str, str]:
    """Run ``rattle-sim argv`` in this process; return (exit code, stdout, stderr)."""
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _assert_one_line_error(code: int, err: str, expect: Sequence[str]) -> str:
    assert code == 2, err
    assert 'Traceback' not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    for fragment in expect:
        assert fragment in lines[0], lines[0]
    return lines[0]


def test_at_least_thirty_bad_files_are_covered() -> None:
    """The table holds at least 30 distinct malformed or impossible preset files."""
    assert len({case.name for case in FILE_CASES}) == len(FILE_CASES) >= 30


@pytest.mark.parametrize('case', FILE_CASES, ids=lambda case: case.name)
def test_bad_preset_file_is_one_line_naming_field_and_value(
        case: Case, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """`rattle-sim params --preset FILE` exits 2 with one line naming the file, field, value."""
    path = _write(case, tmp_path)
    code, out, err = _main(['params', '--preset', str(path), *case.args], capsys)
    line = _assert_one_line_error(code, err, case.expect)
    assert out == ''
    assert line.startswith(f'rattle-sim: error: {path}')


#: The cases also run through the installed console script, in a subprocess each.
SUBPROCESS_CASES = ('non_utf8', 'zero_cylinders', 'torque_1e12', 'last_stage_zero',
                    'zero_gear_radius')


@pytest.mark.parametrize('name', SUBPROCESS_CASES)
def test_installed_cli_rejects_a_bad_preset_file_in_one_line(name: str, tmp_path: Path) -> None:
    """The installed `rattle-sim` exits 2 with one stderr line and no traceback."""
    case = next(c for c in FILE_CASES if c.name == name)
    path = _write(case, tmp_path)
    run = subprocess.run([_installed('rattle-sim'), 'params', '--preset', str(path)],
                         capture_output=True, text=True, timeout=120)
    _assert_one_line_error(run.returncode, run.stderr, case.expect + (str(path),))
    assert run.stdout == ''


def _installed(name: str) -> str:
    path = Path(sys.executable).parent / name
    assert path.is_file(), f'{name} is not installed next to {sys.executable}'
    return str(path)


def test_accepted_spellings_give_the_same_si_values(tmp_path: Path) -> None:
    """An int where a float is declared and PyYAML's string '1e4' both read as numbers."""
    path = tmp_path / 'spellings.yaml'
    path.write_text(preset('gear_radii_mm: {engaged_input: 36}\n'
                           'input_shaft_stiffness_n_m_per_rad: 1e4\n'), encoding='utf-8')
    driveline = load_preset(str(path)).driveline('wot')
    assert driveline.coupling('engaged_mesh').row['input_shaft'] == 36 * 1e-3
    assert driveline.coupling('input_shaft').law.stiffness == 1.0e4


# Resolved SI values of the shipped presets, against hand conversions from their YAML.
KGF = 9.80665
DEG = math.pi / 180.0


def test_shipped_presets_resolve_to_the_hand_converted_si_values() -> None:
    """k_C4 of clutch A is 3.27 kgf m/deg = 3.27 * 9.80665 * 180 / pi N m/rad, and so on."""
    a = load_preset('clutch_a').driveline('coast')
    clutch = a.coupling('clutch_damper').law
    assert clutch.stiffness[3] == pytest.approx(3.27 * KGF * 180.0 / math.pi, rel=1e-15)
    assert clutch.hysteresis == pytest.approx(tuple(h * KGF for h in (0.1, 0.2, 2.0, 2.7)),
                                              rel=1e-15)
    assert clutch.negative_angles[3] == pytest.approx(8.5 * DEG, rel=1e-15)
    assert clutch.stopper_negative == pytest.approx(8.51 * DEG, rel=1e-15)
    assert clutch.stopper_stiffness == pytest.approx(13.08 * KGF / DEG, rel=1e-15)
    mesh = a.coupling('unloaded_mesh')
    assert mesh.law.backlash == pytest.approx(0.1e-3, rel=1e-15)
    assert mesh.row == {'input_shaft': pytest.approx(45.9e-3, rel=1e-15),
                        'unloaded_gear': pytest.approx(35.6e-3, rel=1e-15)}
    assert {i.name: i.value for i in a.inertias}['unloaded_gear'] == 5.23e-4
    b = load_preset('clutch_b').driveline('wot').coupling('clutch_damper').law
    assert (b.preload_positive, b.preload_negative) == pytest.approx((0.78 * KGF, -0.17 * KGF),
                                                                     rel=1e-15)
    dmf = load_preset('dmf').driveline('wot')
    masses = {i.name: i.value for i in dmf.inertias}
    assert masses['flywheel_primary'] == pytest.approx(0.7 * 0.138, rel=1e-15)
    assert dmf.coupling('dmf_spring').law.stiffness[0] == pytest.approx(KGF / DEG, rel=1e-15)
    wot = load_preset('clutch_c').engine_map().wot_profile(3000.0)
    assert (wot.mean, wot.amplitudes[0], wot.phases[0]) == (192.32, 589.6, -1.71)


def test_every_shipped_preset_passes_the_schema() -> None:
    """The shipped presets, merged over data/driveline.yaml, pass validate_preset."""
    for name in ('clutch_a', 'clutch_b', 'clutch_c', 'clutch_modified', 'dmf'):
        data = load_preset(name).data
        assert validate_preset(data).flywheel == ('dual_mass' if name == 'dmf'
                                                  else 'single_mass')


def test_overrides_are_validated_with_the_preset() -> None:
    """overrides= passes the same schema: a zero radius fails naming it."""
    with pytest.raises(ParameterError) as info:
        load_preset('clutch_a', overrides={'gear_radii_mm': {'unloaded_output': 0.0}})
    assert info.value.field == 'gear_radii_mm.unloaded_output'
    assert info.value.value == 0.0


def test_an_unfindable_static_point_names_the_coupling_and_the_force() -> None:
    """A clutch whose torque saturates below the load gives a ParameterError, not a ValueError."""
    law = ClutchDamper(stiffness=(100.0, 0.0), hysteresis=(0.0, 0.0), positive_angles=(0.1, 0.2),
                       negative_angles=(0.1, 0.2))
    driveline = Driveline('two', (Inertia('a', 1.0), Inertia('b', 1.0)),
                          (Coupling('clutch_damper', law, {'a': 1.0, 'b': -1.0}),), 'a')
    with pytest.raises(ParameterError) as info:
        op.static_deflections(driveline, [50.0])
    assert info.value.field.endswith('clutch_damper')
    assert '50' in str(info.value.value)
    assert 'no deflection' in info.value.reason


# Command-line values ----------------------------------------------------------------------

CLI_CASES = [
    (['run', '--preset', 'clutch_c', '--cycles', '0'], ('--cycles', "'0'", '[1, 1000]')),
    (['run', '--preset', 'clutch_c', '--cycles', '2.5'], ('--cycles', "'2.5'", 'integer')),
    (['run', '--preset', 'clutch_c', '--cycles', '5000'], ('--cycles', "'5000'")),
    (['run', '--preset', 'clutch_c', '--tolerance', '0'], ('--tolerance', "'0'", '(0, 1)')),
    (['run', '--preset', 'clutch_c', '--tolerance', '1'], ('--tolerance', "'1'", '(0, 1)')),
    (['run', '--preset', 'clutch_c', '--max-duration', 'nan'], ('--max-duration', "'nan'")),
    (['run', '--preset', 'clutch_c', '--max-duration', '0'], ('--max-duration', "'0'")),
    (['run', '--preset', 'clutch_c', '--duration', '1e9'], ('--duration', "'1e9'", '3600] s')),
    (['run', '--preset', 'clutch_c', '--rtol', '0'], ('--rtol', "'0'")),
    (['run', '--preset', 'clutch_c', '--rtol', '0.5'], ('--rtol', "'0.5'")),
    (['run', '--preset', 'clutch_c', '--sample-rate', '0'], ('--sample-rate', "'0'", 'Hz')),
    (['run', '--preset', 'clutch_c', '--sample-rate', '1e12'], ('--sample-rate', "'1e12'")),
    (['run', '--preset', 'clutch_c', '--rpm', '0'], ('--rpm', "'0'", 'rpm')),
    (['run', '--preset', 'clutch_c', '--rpm', 'fast'], ('--rpm', "'fast'", 'number')),
    (['params', '--preset', 'clutch_c', '--rpm', 'inf'], ('--rpm', "'inf'", 'finite')),
    (['modes', '--preset', 'clutch_c', '--damping-ratio', '-0.1'], ('--damping-ratio', "'-0.1'")),
    (['params', '--preset', 'clutch_c', '--damping-ratio', '3'], ('--damping-ratio', "'3'")),
    (['params', '--preset', 'clutch_c', '--condition', 'idle'], ('--condition', "'idle'")),
    (['params'], ('--preset', 'required')),
    (['reproduce', '--cycles', '-3'], ('--cycles', "'-3'")),
    (['bench', '--repeat', '0'], ('--repeat', "'0'")),
    (['bench', '--duration', '-1'], ('--duration', "'-1'")),
    (['demo', '--rpm', '0'], ('--rpm', "'0'")),
    (['modes', '--preset', 'clutch_c', '--plot', 'modes.txt'], ('--plot', "'modes.txt'", 'png')),
    (['run', '--preset', 'clutch_c', '--plot', f'{__file__}/run.png'],
     ('--plot', f"'{__file__}/run.png'", 'folder is a file')),
    (['run', '--preset', 'clutch_c', '--band-hz', '0'], ('--band-hz', "'0'", 'Hz')),
    (['run', '--preset', 'clutch_c', '--band-hz', '60000'], ('--band-hz = 60000.0', 'Nyquist')),
    (['run', '--preset', 'clutch_c', '--cycles', '1000', '--sample-rate', '1e7'],
     ('--cycles = 1000', 'samples')),
]


@pytest.mark.parametrize('argv,expect', CLI_CASES, ids=lambda v: ' '.join(v)
                         if isinstance(v, list) else '')
def test_bad_command_line_value_is_one_line_naming_option_and_value(
        argv: list, expect: tuple, capsys: pytest.CaptureFixture) -> None:
    """Each bad value exits 2 with one stderr line naming the option and the value."""
    code, out, err = _main(argv, capsys)
    _assert_one_line_error(code, err, expect)
    assert out == ''


def test_installed_cli_run_with_zero_cycles_is_one_line() -> None:
    """`rattle-sim run --preset clutch_c --cycles 0` (a traceback before) is one line, exit 2."""
    run = subprocess.run([_installed('rattle-sim'), 'run', '--preset', 'clutch_c', '--cycles',
                          '0'], capture_output=True, text=True, timeout=120)
    _assert_one_line_error(run.returncode, run.stderr, ('--cycles', "'0'"))


def test_window_cycles_bound_is_the_one_of_the_schema(capsys: pytest.CaptureFixture) -> None:
    """--cycles accepts the schema's WINDOW_CYCLES_MAX and refuses one more."""
    code, _, err = _main(['reproduce', '--cycles', str(WINDOW_CYCLES_MAX + 1)], capsys)
    _assert_one_line_error(code, err, (f"'{WINDOW_CYCLES_MAX + 1}'",))


# The /engine_torque_profile topic -----------------------------------------------------------

def test_a_sixty_harmonic_profile_with_sane_values_is_accepted() -> None:
    """[T_M, T_1..T_60, phi_1..phi_60] with amplitudes falling off is accepted unchanged."""
    n = 60
    amplitudes = [500.0 / k for k in range(1, n + 1)]
    phases = [math.remainder(0.7 * k, 2.0 * math.pi) for k in range(1, n + 1)]
    profile = parse_torque_profile([180.0] + amplitudes + phases)
    assert profile.n_harmonics == n
    assert profile.mean == 180.0
    assert profile.amplitudes == tuple(amplitudes) and profile.phases == tuple(phases)


@pytest.mark.parametrize('index,value,fragment', [
    (0, 1e12, '|T| must not exceed'),
    (3, 1e12, 'T_3'),
    (2, -5.0, 'T_2'),
    (7, 100.0, 'phi_2'),
    (6, float('nan'), 'must be finite'),
])
def test_a_topic_profile_out_of_bounds_names_the_element_and_value(
        index: int, value: float, fragment: str) -> None:
    """A bad element of [T_M, T_1..T_5, phi_1..phi_5] is named with its index and value."""
    values = [168.9, 251.5, 106.9, 29.8, 24.2, 18.0, -1.93, -2.58, 2.16, 0.72, -0.09]
    values[index] = value
    with pytest.raises(ParameterError) as info:
        parse_torque_profile(values)
    assert info.value.field == f'engine_torque_profile[{index}]'
    assert str(info.value.value) == str(value)
    assert fragment in info.value.reason
    assert '\n' not in str(info.value)


def test_a_topic_profile_of_even_length_names_the_values_not_the_length() -> None:
    """An even-length profile is refused naming the values and saying how many there are."""
    with pytest.raises(ParameterError) as info:
        torque_profile_values([100.0, 1.0, 2.0, 3.0])
    assert info.value.value == [100.0, 1.0, 2.0, 3.0]
    assert 'odd length' in info.value.reason and 'got 4 values' in info.value.reason


def test_topic_and_preset_share_the_torque_bound(tmp_path: Path) -> None:
    """TORQUE_MAX_NM is accepted on the topic and in a preset; just beyond it, refused."""
    assert parse_torque_profile([TORQUE_MAX_NM]).mean == TORQUE_MAX_NM
    with pytest.raises(ParameterError):
        parse_torque_profile([TORQUE_MAX_NM * (1.0 + 1e-12)])
    with pytest.raises(ParameterError) as info:
        load_preset('clutch_a', overrides={'engine': {'idle': {'mean': -2.0 * TORQUE_MAX_NM}}})
    assert info.value.field == 'engine.idle.mean'
