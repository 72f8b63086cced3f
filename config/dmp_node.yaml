# Parameters of dmp_node (ROS 2 parameter file):
#   ros2 run dmp_handover dmp_node --ros-args --params-file config/dmp_node.yaml
# The DMP gains (formulation, K, D, alpha, mu, sigma, kv) are not set here: they default to the
# values stored in dmp_file (the learned DMP). Set them here, on the command line or at run time
# (`ros2 param set /dmp_node K 200.0`, between motions) to override the file.
# The safety envelope's limits (safety.*) are in config/safety.yaml.
# ROS parameters are typed: floats need a decimal point.
/**/dmp_node:
  ros__parameters:
    dmp_file: ""                  # empty: the bundled config/dmp_default.yaml
    rate_hz: 500.0                # control loop (Hz), on /clock under use_sim_time
    setpoint_hold_s: 0.01         # output lwr: time_from_start, how long the driver may follow
                                  # a setpoint's state when the next one is late (s)
    preview_s: 0.2                # output lwr / joint_trajectory_controller: the setpoint's
                                  # preview, where the arm goes next if no new hand came (s;
                                  # 0 = none): a driver whose next setpoint is late follows it
    preview_step_s: 0.05          # between the preview's points (s)
    base_frame: lwr_base
    goal_timeout_s: 0.5           # hand silent longer (s): decelerate and hold
    joint_state_timeout_s: 0.2    # joint_states older (s): no motion
    goal_velocity_cutoff_hz: 5.0  # causal goal-velocity estimate fed to eq 11 (Hz)
    auto_start: true              # start when the hand starts moving toward the robot
    onset_speed_mps: 0.15         # onset: speed toward the robot (m/s) ...
    onset_duration_s: 0.1         # ... held for this long (s)
    goal_model: ""                # observed | predicted; empty: the DMP file's (none: observed)
    timing: ""                    # fixed | coupled; empty: the DMP file's (none: fixed)
    marker_rate_hz: 10.0
