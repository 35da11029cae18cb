"""The first warm-up: its marker, per install, and its second process, only beside, ended."""

import os

import pytest

from rattle_sim.solve import warming


def test_no_second_process_without_a_cold_exact_engine_or_a_second_core(monkeypatch):
    monkeypatch.setattr(warming, 'is_warm', lambda engine: engine == 'exact')
    assert warming.start_side_compile(['exact', 'dopri5']) is None  # the kernel is warm
    monkeypatch.setattr(warming, 'is_warm', lambda engine: False)
    assert warming.start_side_compile(['dopri5']) is None           # no kernel to go beside
    monkeypatch.setattr(warming.os, 'cpu_count', lambda: 1)
    assert warming.start_side_compile(['exact', 'dopri5']) is None  # one core


def test_the_second_process_compiles_beside_and_ends_cleanly(monkeypatch):
    monkeypatch.setattr(warming, 'is_warm', lambda engine: False)
    monkeypatch.setattr(warming.os, 'cpu_count', lambda: 2)
    process = warming.start_side_compile(['exact'])  # the cache is warm here: it loads
    assert process is not None and process.wait(120) == 0


class _Process:
    def __init__(self) -> None:
        self.waited = self.killed = False

    def wait(self):
        self.waited = True

    def kill(self):
        self.killed = True


def test_a_warm_up_beside_waits_for_its_second_process(monkeypatch):
    process = _Process()
    monkeypatch.setattr(warming, 'start_side_compile', lambda engines: process)
    monkeypatch.setattr(warming, 'warm_up', lambda engine, log=None: 1.5)
    assert warming.warm_up_beside('exact') == 1.5
    assert process.waited and not process.killed


def test_a_warm_up_that_fails_kills_its_second_process(monkeypatch):
    process = _Process()

    def fail(engine, log=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(warming, 'start_side_compile', lambda engines: process)
    monkeypatch.setattr(warming, 'warm_up', fail)
    with pytest.raises(KeyboardInterrupt):
        warming.warm_up_beside('exact')
    assert process.killed and not process.waited


def test_the_warm_marker_names_the_install(monkeypatch, tmp_path):
    # numba keys its cache entries by each source file's path: the same sources installed
    # in a second place compile afresh, so a marker shared by both would keep that silent
    marker = warming._marker('exact')
    if marker is None:
        pytest.skip('without numba there is nothing to compile')
    other = tmp_path / 'elsewhere' / 'rattle_sim' / 'solve' / 'warming.py'
    monkeypatch.setattr(warming, '__file__', str(other))
    elsewhere = warming._marker('exact')
    assert elsewhere.parent == marker.parent and elsewhere != marker
    assert elsewhere.name.startswith('warm-exact-') and marker.name.startswith('warm-exact-')


def test_the_warm_marker_follows_the_sources_stamps(monkeypatch, tmp_path):
    # numba recompiles a function whose file has another time or size (a checkout)
    marker = warming._marker('exact')
    if marker is None:
        pytest.skip('without numba there is nothing to compile')
    package = tmp_path / 'rattle_sim'
    for name in warming.COMPILED_MODULES:
        (package / name).parent.mkdir(parents=True, exist_ok=True)
        (package / name).write_text('# a kernel\n')
    monkeypatch.setattr(warming, '__file__', str(package / 'solve' / 'warming.py'))
    before = warming._marker('exact')
    os.utime(package / warming.COMPILED_MODULES[-1], (1.0e9, 1.0e9))
    assert warming._marker('exact') != before
