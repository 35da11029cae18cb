"""The first warm-up's second process: started only where it can go beside, and ended."""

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
