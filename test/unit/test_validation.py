"""Validation at the boundary: bad parameters name field and value; bad files fail cleanly."""

from pathlib import Path

import pytest

from rattle_sim.cli import main
from rattle_sim.errors import ConfigError, ParameterError, UnknownPresetError
from rattle_sim.model.driveline import Inertia
from rattle_sim.model.presets import load_preset, Preset


def _error(overrides: dict, preset: str = 'clutch_a') -> ParameterError:
    with pytest.raises(ParameterError) as info:
        load_preset(preset, overrides=overrides)
    return info.value


def test_missing_inertia_is_named() -> None:
    """A preset without the hub inertia fails naming inertias_kg_m2.hub."""
    good = load_preset('clutch_a')
    data = dict(good.data)
    data['inertias_kg_m2'] = {k: v for k, v in data['inertias_kg_m2'].items() if k != 'hub'}
    with pytest.raises(ParameterError) as info:
        Preset(good.name, good.description, good.inertia_reading, data)
    assert info.value.field.endswith('hub')
    assert 'missing' in str(info.value)


def test_null_inertia_is_rejected_naming_the_field() -> None:
    """An inertia given as YAML null fails naming the hub and the value None."""
    exc = _error({'inertias_kg_m2': {'hub': None}})
    assert exc.field.endswith('hub')
    assert exc.value is None


@pytest.mark.parametrize('value', [-1.0, 0.0])
def test_non_positive_inertia_is_rejected_naming_field_and_value(value: float) -> None:
    """Zero and negative inertias fail with the field and the value as given."""
    exc = _error({'inertias_kg_m2': {'hub': value}})
    assert exc.field.endswith('hub')
    assert exc.value == value
    with pytest.raises(ParameterError):
        Inertia('hub', value)


@pytest.mark.parametrize('value', [float('nan'), float('inf'), float('-inf')])
def test_non_finite_inertia_is_rejected(value: float) -> None:
    """Non-finite inertias (NaN, inf) fail naming the field."""
    exc = _error({'inertias_kg_m2': {'flywheel': value}})
    assert exc.field.endswith('flywheel')
    assert str(exc.value) == str(value)


def test_negative_clutch_stiffness_is_rejected_naming_stage() -> None:
    """A negative stage-2 stiffness fails naming clutch stiffness [1] and a negative value."""
    exc = _error({'clutch': {'stiffness_kgfm_per_deg': [0.018, -0.11, 1.06, 3.27]}})
    assert exc.field.startswith('clutch.') and 'stiffness' in exc.field
    assert exc.field.endswith('[1]')
    assert exc.value < 0.0


def test_negative_hysteresis_is_rejected_naming_stage() -> None:
    """A negative loop width fails naming clutch hysteresis [2]."""
    exc = _error({'clutch': {'hysteresis_kgfm': [0.1, 0.2, -2.0, 2.7]}})
    assert exc.field.startswith('clutch.') and 'hysteresis' in exc.field
    assert exc.field.endswith('[2]')
    assert exc.value < 0.0


@pytest.mark.parametrize('side,angles,index', [
    ('positive_angles_deg', [3.0, 9.0, 5.0, 22.5], 2),
    ('negative_angles_deg', [-2.0, -1.0, -5.0, -8.5], 1)])
def test_non_monotonic_transition_angles_are_rejected(side: str, angles: list,
                                                      index: int) -> None:
    """Stage ends that go backwards fail naming the side and the offending index."""
    exc = _error({'clutch': {side: angles}})
    assert exc.field.startswith('clutch.') and side.split('_')[0] in exc.field
    assert exc.field.endswith(f'[{index}]')
    assert 'decrease' in exc.reason


@pytest.mark.parametrize('overrides,field_end', [
    ({'clutch': {'stiffness_kgfm_per_deg': [0.018, float('nan'), 1.06, 3.27]}},
     'stiffness_kgfm_per_deg[1]'),
    ({'gear_radii_mm': {'engaged_input': float('nan')}}, 'gear_radii_mm.engaged_input'),
    ({'drive_shaft_stiffness_n_m_per_rad': float('inf')}, 'drive_shaft_stiffness_n_m_per_rad'),
    ({'engine': {'wot': {1800: {'mean': float('nan')}}}}, 'engine.wot.1800.mean'),
])
def test_nan_or_inf_preset_value_is_rejected_naming_the_field(overrides: dict,
                                                              field_end: str) -> None:
    """Non-finite values (NaN, inf) anywhere in a preset fail naming the field."""
    exc = _error(overrides)
    assert exc.field.endswith(field_end)
    assert 'finite' in exc.reason


def test_nan_clutch_stiffness_field_names_the_clutch_once() -> None:
    """The dotted field of a bad clutch value carries the 'clutch.' prefix once."""
    exc = _error({'clutch': {'stiffness_kgfm_per_deg': [0.018, float('nan'), 1.06, 3.27]}})
    assert exc.field == 'clutch.stiffness_kgfm_per_deg[1]'


@pytest.mark.parametrize('overrides,key', [
    ({'gear_mesh': {'stiffness_n_per_m': -1.0}}, 'gear_mesh'),
    ({'gear_mesh': {'backlash_mm': -0.1}}, 'gear_mesh'),
    ({'input_shaft_stiffness_n_m_per_rad': -1.0}, 'input_shaft'),
])
def test_bad_mesh_or_shaft_value_names_its_preset_key(overrides: dict, key: str) -> None:
    """A negative mesh stiffness, backlash or shaft stiffness names which one is wrong."""
    exc = _error(overrides)
    assert key in exc.field


@pytest.mark.parametrize('overrides,written', [
    ({'clutch': {'stiffness_kgfm_per_deg': [0.018, -0.11, 1.06, 3.27]}}, -0.11),
    ({'clutch': {'positive_angles_deg': [3.0, 9.0, 5.0, 22.5]}}, 5.0),
])
def test_clutch_error_reports_the_value_as_written(overrides: dict, written: float) -> None:
    """The rejected value in the error is the one the user wrote (paper units)."""
    assert _error(overrides).value == pytest.approx(written)


def test_unknown_preset_name_raises_unknown_preset_error() -> None:
    """An unknown name raises UnknownPresetError that names it and lists the presets."""
    with pytest.raises(UnknownPresetError) as info:
        load_preset('nope')
    message = str(info.value)
    assert "'nope'" in message and 'clutch_a' in message and 'dmf' in message
    assert isinstance(info.value, ConfigError)


def test_malformed_yaml_file_raises_a_one_line_config_error(tmp_path: Path) -> None:
    """A broken YAML file gives a ConfigError with the path and the line, on one line."""
    path = tmp_path / 'broken.yaml'
    path.write_text('clutch:\n  stiffness_kgfm_per_deg: [0.1, 0.2\n  hysteresis_kgfm: {a: 1\n',
                    encoding='utf-8')
    with pytest.raises(ConfigError) as info:
        load_preset(str(path))
    message = str(info.value)
    assert '\n' not in message
    assert str(path) in message and 'line' in message and 'malformed YAML' in message
    assert not isinstance(info.value, UnknownPresetError)


def test_yaml_file_that_is_not_a_mapping_raises_config_error(tmp_path: Path) -> None:
    """A YAML list at the top level is rejected with a ConfigError."""
    path = tmp_path / 'list.yaml'
    path.write_text('- a\n- b\n', encoding='utf-8')
    with pytest.raises(ConfigError, match='mapping'):
        load_preset(str(path))


def test_preset_file_round_trip_with_an_override(tmp_path: Path) -> None:
    """A user preset file overrides the shared data; overrides= is merged on top of it."""
    path = tmp_path / 'mine.yaml'
    path.write_text('description: mine\nflywheel: single_mass\nclutch:\n'
                    '  stiffness_kgfm_per_deg: [1.0]\n  hysteresis_kgfm: [0.5]\n'
                    '  positive_angles_deg: [20.0]\n  negative_angles_deg: [-20.0]\n',
                    encoding='utf-8')
    preset = load_preset(str(path), overrides={'inertias_kg_m2': {'hub': 6.0e-3}})
    law = preset.driveline('wot').coupling('clutch_damper').law
    assert law.n_stages == 1
    assert law.hysteresis[0] == pytest.approx(0.5 * 9.80665, rel=1e-12)
    inertias = {i.name: i.value for i in preset.driveline('wot').inertias}
    assert inertias['hub'] == 6.0e-3 and inertias['flywheel'] == 0.138


def test_cli_unknown_preset_exits_2_with_a_one_line_error(
        capsys: pytest.CaptureFixture) -> None:
    """`rattle-sim params --preset nope` returns 2 and prints one error line on stderr."""
    assert main(['params', '--preset', 'nope']) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert 'nope' in lines[0] and 'error' in lines[0]


def test_cli_malformed_preset_file_exits_2_without_traceback(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """A malformed preset file on the command line gives exit 2 and no traceback."""
    path = tmp_path / 'bad.yaml'
    path.write_text('a: [1, 2\n', encoding='utf-8')
    assert main(['params', '--preset', str(path)]) == 2
    err = capsys.readouterr().err
    assert 'Traceback' not in err and len(err.strip().splitlines()) == 1
