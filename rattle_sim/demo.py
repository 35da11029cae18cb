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
import os
from pathlib import Path
import random
import subprocess
import sys
import time

#: Simulated seconds of WOT before the tip-out, and of coast after it.
WOT_S = 3.0
COAST_S = 3.0


def _say(message: str) -> None:
    print(message, flush=True)


def run_demo(*, preset: str = 'clutch_a', rpm: float = 1800.0,
             runs_dir: Path = Path('runs')) -> int:
    """Run the live demo; return the exit code."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    from rattle_sim.analyze import analyze_bag, format_table, plot_segments

    runs_dir.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now().strftime('%Y%m%d_%H%M%S')
    bag = runs_dir / f'demo_{preset}_{stamp}'
    domain = random.randint(1, 100)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               RCUTILS_LOGGING_BUFFERED_STREAM='0')
    node_exe = Path(sys.executable).parent / 'sim_node'
    command = [str(node_exe), '--ros-args', '-p', f'preset:={preset}', '-p',
               f'engine_rpm:={rpm}', '-p', f'duration_s:={WOT_S + COAST_S}', '-p',
               f'record_path:={bag}']
    _say(f'[demo] starting sim_node ({preset}, {rpm:g} rpm, WOT) on ROS domain {domain}, '
         f'recording to {bag}')
    node = subprocess.Popen(command, env=env)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    probe = rclpy.create_node('rattle_demo', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    sim_time = [0.0]
    probe.create_subscription(Clock, '/clock', lambda m: sim_time.__setitem__(
        0, m.clock.sec + 1e-9 * m.clock.nanosec), 10)
    throttle = probe.create_publisher(Float64, '/throttle', 10)
    tipped = False
    last_report = -1
    try:
        deadline = time.monotonic() + 120.0
        while node.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            if int(sim_time[0]) != last_report:
                last_report = int(sim_time[0])
                _say(f'[demo] simulated {sim_time[0]:.1f} s of {WOT_S + COAST_S:g} s '
                     f'({"coast" if tipped else "WOT"})')
            if not tipped and sim_time[0] >= WOT_S:
                throttle.publish(Float64(data=0.0))
                tipped = True
                _say(f'[demo] tip-out at t = {sim_time[0]:.3f} s: /throttle <- 0.0')
        code = node.wait(timeout=30.0)
    except KeyboardInterrupt:
        node.send_signal(2)
        node.wait(timeout=30.0)
        raise
    finally:
        executor.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
        if node.poll() is None:
            node.terminate()
            node.wait(timeout=30.0)
    if code != 0:
        _say(f'[demo] sim_node exited with code {code}')
        return 1
    if not tipped:
        _say('[demo] warning: the run ended before the tip-out could be sent')
    _say(f'[demo] analysing {bag}')
    report = analyze_bag(bag)
    print(format_table(report))
    plots = plot_segments(report, runs_dir / f'{bag.name}_plots')
    for path in plots:
        _say(f'[demo] plot: {path}')
    _say(f'[demo] bag: {bag} (open it with ros2 bag info / play, or rattle-replay)')
    return 0
