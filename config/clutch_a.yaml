/rattle_sim:
  ros__parameters:
    preset: clutch_a
    engine_rpm: 1800.0
    throttle: 1.0
