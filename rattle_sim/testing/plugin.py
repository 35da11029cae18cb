"""The pytest plugin of rattle_sim: the ``rattle_sim`` and ``rattle_sim_session`` fixtures.

``rattle_sim`` is a :class:`~rattle_sim.ros.handle.SimHandle` with the
defaults (clutch A at 1800 rpm, lock-step), or what the test's marker asks::

    @pytest.mark.rattle_sim(preset='clutch_c', parameters={'engine_rpm': 3000.0})
    def test_my_controller(rattle_sim):
        rattle_sim.step(0.5)
        ...

``rattle_sim_session`` is a factory for tests that need several nodes or settings
chosen at run time: ``rattle_sim_session(preset='dmf', lockstep=False)``.  A
``record=True`` session records into the test's ``tmp_path``.

Every session is stopped at the end of the test with SIGINT to the node's process
group, as a terminal's Ctrl-C; the test fails if the node exits with another code
than 0 or leaves its bag unfinished.  A failed test's report holds the node's log.
rclpy is imported only when a fixture is used.
"""

import pytest

__all__ = ['rattle_sim', 'rattle_sim_session']

#: The marker that configures the ``rattle_sim`` fixture.
MARKER = 'rattle_sim'


def pytest_configure(config) -> None:
    """Register the marker."""
    config.addinivalue_line('markers', f'{MARKER}(**options): options of the rattle_sim '
                                       'fixture (preset, lockstep, parameters, params_file, '
                                       'record, domain_id)')


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Attach each session's node log to the report of a failed test."""
    outcome = yield
    report = outcome.get_result()
    if report.failed:
        for index, handle in enumerate(getattr(item, '_rattle_sim_handles', ())):
            report.sections.append((f'sim_node log (session {index}, domain '
                                    f'{handle.domain_id})', handle.log()))


@pytest.fixture
def rattle_sim_session(request, tmp_path):
    """Return a factory of sessions, each stopped after the test.

    Its arguments: ``(preset='clutch_a', *, lockstep=True, parameters=None,
    params_file=None, record=False, domain_id=None)``.
    """
    from rattle_sim.ros.bag_reader import BagReader
    from rattle_sim.ros.handle import SimHandle

    handles = []
    request.node._rattle_sim_handles = handles

    def start(preset: str = 'clutch_a', *, record: bool = False, **options) -> SimHandle:
        bag = tmp_path / f'rattle_sim_bag_{len(handles)}' if record else None
        handle = SimHandle(preset, record=bag, **options)
        handles.append(handle)
        return handle

    yield start
    problems = []
    for handle in handles:
        code = handle.stop()
        if code != 0:
            problems.append(f'sim_node (domain {handle.domain_id}) exited with {code}')
        elif handle.bag is not None and not BagReader(handle.bag).status().finalized:
            problems.append(f'the bag {handle.bag} is not finalised')
    if problems:
        pytest.fail('; '.join(problems) + '\n' + '\n'.join(h.log() for h in handles),
                    pytrace=False)


@pytest.fixture
def rattle_sim(request, rattle_sim_session):
    """Return a running session with the defaults or the test's ``rattle_sim`` marker."""
    marker = request.node.get_closest_marker(MARKER)
    options = dict(marker.kwargs) if marker else {}
    return rattle_sim_session(**options)
