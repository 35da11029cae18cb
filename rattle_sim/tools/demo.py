"""The main job: a live tip-in / tip-out run of the node, recorded and analysed.

1. start ``sim_node`` (clutch_a, 1800 rpm, WOT) recording to a new bag under ``runs/``;
2. after about 3 s of WOT, tip out to coast on ``/throttle``;
3. stop after about 3 s of coast (the node's ``duration_s``), which finalises the bag;
4. analyse the bag offline and print the table and where the plots are.

Only the virtual environment is needed: the node runs from its console script
and the tip-out is published by a small rclpy node here.  Discovery stays on
localhost.
"""

from datetime import datetime
from pathlib import Path
import random
import subprocess
import time

#: Simulated seconds of WOT before the tip-out, and of coast after it.
WOT_S = 3.0
COAST_S = 3.0


def _say(message: str) -> None:
    print(message, flush=True)


def run_demo(*, preset: str = 'clutch_a', rpm: float = 1800.0,
             runs_dir: Path = Path('runs')) -> int:
    """Run the live demo; return the exit code."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64

    from rattle_sim.tools.analyze import analyze_bag, format_table
    from rattle_sim.tools.ros_session import ros_environment, Session, sim_node_command

    runs_dir.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now().strftime('%Y%m%d_%H%M%S')
    bag = runs_dir / f'demo_{preset}_{stamp}'
    domain = random.randint(1, 100)
    command = sim_node_command({'preset': preset, 'engine_rpm': rpm,
                                'duration_s': WOT_S + COAST_S, 'record_path': bag})
    _say(f'[demo] starting sim_node ({preset}, {rpm:g} rpm, WOT) on ROS domain {domain}, '
         f'recording to {bag}')
    node = subprocess.Popen(command, env=ros_environment(domain))
    session = Session('rattle_demo', domain)
    # Simulated time from the 1 Hz diagnostics, advanced by the wall clock in between
    # (the node runs at real_time_factor 1): cheaper than following the 1 kHz /clock.
    anchor = {}

    def on_diagnostics(msg) -> None:
        values = {kv.key: kv.value for kv in msg.status[0].values}
        anchor['sim'], anchor['wall'] = float(values['sim_time_s']), time.monotonic()
        _say(f"[demo] simulated {anchor['sim']:.1f} s of {WOT_S + COAST_S:g} s "
             f"({values['condition']}): unloaded mesh {values.get('unloaded_impact', '...')}")

    session.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    throttle = session.node.create_publisher(Float64, '/throttle', 10)
    tipped = False
    try:
        deadline = time.monotonic() + 120.0
        while node.poll() is None and time.monotonic() < deadline:
            session.spin_once(0.005)
            if tipped or not anchor:
                continue
            sim_time = anchor['sim'] + time.monotonic() - anchor['wall']
            if sim_time >= WOT_S:
                throttle.publish(Float64(data=0.0))
                tipped = True
                _say(f'[demo] tip-out at t = {sim_time:.3f} s: /throttle <- 0.0')
        code = node.wait(timeout=30.0)
    except KeyboardInterrupt:
        node.send_signal(2)
        node.wait(timeout=30.0)
        raise
    finally:
        session.close()
        if node.poll() is None:
            node.terminate()
            node.wait(timeout=30.0)
    if code != 0:
        _say(f'[demo] sim_node exited with code {code}')
        return 1
    if not tipped:
        _say('[demo] warning: the run ended before the tip-out could be sent')
    _say(f'[demo] analysing {bag}')
    report = analyze_bag(bag, plot_dir=runs_dir / f'{bag.name}_plots')
    print(format_table(report))
    for path in report['plots']:
        _say(f'[demo] plot: {path}')
    _say(f'[demo] bag: {bag} (open it with ros2 bag info / play, or rattle-replay)')
    return 0
