"""Launch the rattle_sim simulator node.

    ros2 launch rattle_sim sim.launch.py preset:=clutch_c
    ros2 launch rattle_sim sim.launch.py params_file:=config/dmf.yaml record_path:=runs/dmf
    ros2 launch rattle_sim sim.launch.py namespace:=car2 clock_topic:=/car2/clock

Arguments (``ros2 launch rattle_sim sim.launch.py --show-args`` lists them):

* ``preset``: a preset name or a preset YAML file; empty keeps the params file's (or the
  node's default, clutch_a);
* ``params_file``: a ``/rattle_sim: ros__parameters:`` file (``config/*.yaml``); the
  arguments here override it;
* ``record_path``: directory of a new bag to record; empty records nothing;
* ``namespace``: the node's namespace; it moves every topic but ``/clock`` and
  ``/diagnostics``;
* ``use_sim_time``: the node's own ROS clock (log stamps) follows ``/clock``;
* ``clock_topic``: where the node publishes its clock (``/clock``); give a second
  simulator on the same ROS domain its own, and remap its use_sim_time clients to it.

On Ctrl-C the terminal's SIGINT reaches the node, which finishes its bag before it exits;
launch gives it 20 s, then sends SIGTERM and gives it another 20 s before it kills it.
"""

#: Seconds launch waits after SIGINT before SIGTERM, and after SIGTERM before SIGKILL.
SHUTDOWN_TIMEOUT_S = '20'

#: name: (default, description)
ARGUMENTS = {
    'preset': ('', 'preset name (clutch_a, clutch_b, clutch_c, clutch_modified, dmf) or '
                   'YAML file; empty: from params_file, else clutch_a'),
    'params_file': ('', 'a /rattle_sim ros__parameters file; the other arguments override it'),
    'record_path': ('', 'directory of a new bag to record; empty records nothing'),
    'namespace': ('', 'namespace of the node and its topics (not /clock and /diagnostics)'),
    'use_sim_time': ('false', "the node's own ROS clock follows /clock (true or false)"),
    'clock_topic': ('/clock', 'topic of the simulated clock (remap for a second simulator)'),
}


def node_options(value: dict) -> dict:
    """Return the keyword arguments of the simulator's Node action.

    :param value: ``{argument name: value}``, the values as launch gives them (strings)
    """
    parameters = [value['params_file']] if value['params_file'] else []
    overrides = {name: value[name] for name in ('preset', 'record_path') if value[name]}
    overrides['use_sim_time'] = value['use_sim_time'].strip().lower() in ('true', '1', 'yes')
    return {'package': 'rattle_sim', 'executable': 'sim_node', 'name': 'rattle_sim',
            'namespace': value['namespace'], 'parameters': parameters + [overrides],
            'remappings': [('/clock', value['clock_topic'])], 'output': 'screen',
            'emulate_tty': True, 'sigterm_timeout': SHUTDOWN_TIMEOUT_S,
            'sigkill_timeout': SHUTDOWN_TIMEOUT_S}


def _node(context) -> list:
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    value = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    return [Node(**node_options(value))]


def generate_launch_description():
    """Return the launch description: the arguments and the simulator node."""
    # Imported here, so that the file loads without launch (the tests of a pip install).
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    arguments = [DeclareLaunchArgument(name, default_value=default, description=description)
                 for name, (default, description) in ARGUMENTS.items()]
    return LaunchDescription(arguments + [OpaqueFunction(function=_node)])
