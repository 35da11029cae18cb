# Parameters of the rattle_sim node for the five_speed preset (illustrative, not from the paper).
# Use: ros2 run rattle_sim sim_node --ros-args --params-file config/five_speed.yaml
/**/rattle_sim:  # any namespace (a /rattle_sim key would apply only in the root one)
  ros__parameters:
    preset: five_speed
    engine_rpm: 1800.0
    throttle: 1.0
    throttle_ramp_s: 0.0
    damping_ratio: 0.124
    real_time_factor: 1.0
    publish_rate_hz: 1000.0
    duration_s: 0.0
    diagnostics_window_cycles: 20
    record_path: ''
    record_rate_hz: 100000.0
