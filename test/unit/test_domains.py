"""Private ROS domains: a claimed id is held against every other process, until released."""

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from rattle_sim.errors import InputError, NodeError
from rattle_sim.ros import domains


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(domains, 'LOCK_DIR', tmp_path / 'locks')
    return tmp_path / 'locks'


def _holder(lock_dir, first: int, last: int) -> subprocess.Popen:
    """Start a process that claims an id of ``first..last``, prints it and sleeps."""
    code = textwrap.dedent(f"""
        import sys, time
        from pathlib import Path
        from rattle_sim.ros import domains
        domains.LOCK_DIR = Path({str(lock_dir)!r})
        claim = domains.claim({first}, {last})
        print(claim.domain_id, flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    return proc


def test_claims_in_one_process_differ_while_held_and_return_once_released(lock_dir):
    a, b = domains.claim(1, 2), domains.claim(1, 2)
    assert {a.domain_id, b.domain_id} == {1, 2}
    with pytest.raises(NodeError, match='every ROS domain 1..2 is held'):
        domains.claim(1, 2)
    a.release()
    a.release()  # idempotent
    assert domains.claim(1, 2).domain_id == a.domain_id


def test_an_id_another_process_holds_is_skipped_until_that_process_is_killed(lock_dir):
    holder = _holder(lock_dir, 5, 6)
    try:
        held = int(holder.stdout.readline())
        assert held in (5, 6)
        for _ in range(3):
            with domains.claim(5, 6) as mine:
                assert mine != held
        os.killpg(holder.pid, signal.SIGKILL)  # the kernel drops its lock
        holder.wait(10)
        got = {domains.claim(5, 6).domain_id for _ in range(2)}  # dropped at once: both free
        assert held in got
    finally:
        if holder.poll() is None:
            os.killpg(holder.pid, signal.SIGKILL)
        holder.stdout.close()


def test_the_next_claim_starts_after_the_last_so_a_domain_just_left_waits(lock_dir):
    first = domains.claim(10, 14)
    first.release()
    assert domains.claim(10, 14).domain_id != first.domain_id


def test_without_a_writable_lock_folder_ids_come_in_turn(tmp_path, monkeypatch):
    blocker = tmp_path / 'file'
    blocker.write_text('')
    monkeypatch.setattr(domains, 'LOCK_DIR', blocker / 'locks')  # under a file: cannot exist
    ids = [domains.claim(20, 22).domain_id for _ in range(3)]
    assert sorted(ids) == [20, 21, 22]


@pytest.mark.parametrize('value', ['', ' ', '0', '42', '232'])
def test_a_domain_variable_fast_dds_takes_passes(value):
    domains.check_domain_variable({'ROS_DOMAIN_ID': value})
    domains.check_domain_variable({})


@pytest.mark.parametrize('value', ['233', '1000', '-1', 'abc', '4.5'])
def test_a_domain_variable_fast_dds_cannot_take_is_one_line(value):
    with pytest.raises(InputError, match=r'ROS_DOMAIN_ID=.*must be a whole number from 0 to 232'):
        domains.check_domain_variable({'ROS_DOMAIN_ID': value})
