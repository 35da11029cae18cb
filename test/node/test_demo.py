"""``make demo``: the paper's tip-out on the node, for clutch A and clutch C (Fig. 13)."""

import re
import subprocess

import pytest

from ros_harness import executable, next_domain_id, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_the_demo_tips_out_clutch_a_into_rattle_and_leaves_clutch_c_quiet(tmp_path):
    """Both clutches at WOT 3000 rpm, tipped out at 2 s: the paper's impact types (Tables 4, 6).

    The side-by-side table's rows: A at WOT no-impact, A coasting double-sided, C quiet in
    both; each row's own impact type equals the paper's column.  The bags are finalised
    and the tip-out plot is drawn.
    """
    command = [executable('rattle-sim'), 'demo', '--runs-dir', str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300,
                            env=ros_env(next_domain_id()))
    assert result.returncode == 0, result.stdout + result.stderr
    table = result.stdout[result.stdout.index("[demo] the paper's tip-out"):]
    rows = {}
    for line in table.splitlines():
        match = re.match(r'(clutch_\w)\s+(wot|coast)\s+([\d.]+)\s+([\d.]+)\s+\S+\s+(\S+)\s+\S+'
                         r'\s+(\S+)\s+(\S+)$', line)
        if match:
            preset, condition, start, end, engaged, unloaded, paper = match.groups()
            rows[preset, condition] = (float(start), float(end), unloaded, paper)
    assert rows[('clutch_a', 'wot')][2:] == ('no-impact', 'no-impact')
    assert rows[('clutch_a', 'coast')][2:] == ('double-sided', 'double-sided')
    assert rows[('clutch_c', 'wot')][2:] == ('no-impact', 'no-impact')
    assert rows[('clutch_c', 'coast')][2:] == ('no-impact', 'no-impact')
    assert rows[('clutch_a', 'coast')][:2] == (2.0, 5.0)  # the tip-out at exactly 2 s
    assert result.stdout.count('(finalized; the session stopped (SIGINT))') == 2
    assert list(tmp_path.glob('demo_*_tip_out.png'))
