# Parameters of lwr_driver, the mock KUKA LWR 4+ (ROS 2 parameter file):
#   ros2 run dmp_handover lwr_driver --ros-args --params-file config/lwr_driver.yaml
# Subscribes lwr/joint_trajectory (JointTrajectory, LWR joint names: a single point is a
# setpoint, several are interpolated by time_from_start), publishes joint_states (name,
# position, velocity) and lwr/ee_pose (the tool pose in frame_id) once per cycle. Commands with
# unknown/missing joint names, NaN/inf or positions outside the joint limits are refused (error
# log, throttled); the arm keeps its last valid command. Run time changes (`ros2 param set`):
# bandwidth_hz, damping_ratio, velocity_feedforward, frame_id, max_catch_up_s.
# Setpoints with velocities (as dmp_node sends) are followed as states for their
# time_from_start, then held: a stream that stops leaves no stale velocity.
# ROS parameters are typed: floats need a decimal point.
/**/lwr_driver:
  ros__parameters:
    cycle_period: 0.001         # s, 0.001-0.1 (FRI: 1 ms); read-only
    # joint_states and lwr/ee_pose at most this often (s; 0: every cycle), as ros2_control's
    # state publish rate: a consumer that closes no loop on them needs fewer; read-only
    state_period: 0.0
    # Second-order response of each joint to its command (dmp_handover.kinematics.mock_lwr):
    # bandwidth 10 Hz, critically damped: a small step settles to 0.1 % in 9.2 / omega = 0.15 s;
    # large moves are shaped by the LWR's speed limits (110-204 deg/s) and the acceleration
    # limits (speed limit / 0.1 s) without overshoot.
    bandwidth_hz: 10.0          # Hz, 0.1-100
    damping_ratio: 1.0          # 0.1-5; 1 = critical damping
    # Joint acceleration limit of the simulated arm as a multiple of the planning limit
    # (LwrKinematics.acceleration_limit = speed limit / 0.1 s, which dmp_node's safety envelope
    # plans with): the torque reserve of a real arm, so that a lag can be caught up while the
    # command itself accelerates at the planning limit. Read-only.
    acceleration_scale: 2.0
    # true: the command's velocity and acceleration are followed too (trajectory slopes; a
    # setpoint with velocities is a state, its acceleration taken from the previous setpoint of
    # the stream): no lag beyond one cycle of command motion; false: position only, a ramp at v
    # lags by 2 damping_ratio v / (2 pi bandwidth_hz) (3.2 mrad at 0.1 rad/s).
    velocity_feedforward: true
    # Start posture, rad, joint order A1 A2 E1 A3 A4 A5 A6; default the ready posture (tool
    # 0.30 m in front of and 0.51 m below the shoulder, palm toward the partner); read-only.
    initial_posture: [0.0, -0.6, 0.0, -1.7, 0.0, 0.47079632679489647, 0.0]
    tool_offset: [0.0, 0.0, 0.1]  # m, tool (the hand) in the flange frame; read-only
    frame_id: lwr_base
    max_catch_up_s: 1.0         # s of simulated time integrated at most per callback
