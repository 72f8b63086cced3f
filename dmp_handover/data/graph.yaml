# The node graph of dmp_handover (docs/ros_graph.md), built from Python by
# dmp_handover.orchestration.build_graph (all nodes in one process and one executor, or one
# process per node) and run over a recording by `dmp-handover demo`.
#
# nodes: <node name>:
#   executable   the console script / `ros2 run dmp_handover <executable>`
#   params_file  ROS 2 parameter file(s) in config/ (applied first, in order)
#   parameters   ROS parameters; ROS types are strict: write floats with a decimal point
#   remappings   {from: to} topic remappings
#   nice         niceness of the node's process when the graph runs one process per node
#                (-20..19; negative needs root or CAP_SYS_NICE, else it is left at 0)
# use_sim_time: every node runs on /clock (published by bag_replay).
use_sim_time: true

nodes:
  bag_replay:
    executable: bag_replay
    params_file: bag_replay.yaml   # run_demo sets the recording and the deterministic stepping
  skeleton_adapter:
    executable: skeleton_adapter
    params_file: skeleton_adapter.yaml  # run_demo sets the camera pose (in lwr_base)
  # The control loop and the robot's driver before the replay, the recorder and the camera's
  # adapter, as a robot's control loop has priority in a lab (an FRI client runs real time):
  # on two shared cores without it dmp_node held 40-140 of its 500 cycles per second.
  dmp_node:
    executable: dmp_node
    params_file: [dmp_node.yaml, safety.yaml]
    nice: -10
  lwr_driver:
    executable: lwr_driver
    params_file: lwr_driver.yaml  # run_demo sets the initial posture
    nice: -10
  robot_recorder:
    executable: robot_recorder
    parameters:
      topics: [joint_states, lwr/ee_pose, lwr/joint_trajectory, dmp/cartesian_setpoint, human/hand]

# `dmp-handover demo` (dmp_handover.orchestration.run_demo)
demo:
  # Simulated time advanced per step (s): the control period of dmp_node at 500 Hz, so that
  # every control cycle runs exactly once per step whatever the machine's speed.
  clock_step_s: 0.002
  # When the robot starts moving:
  #   receiver_onset  dmp/start is called when the recorded receiver started moving (detected
  #                   from the mocap, as `dmp-handover evaluate` starts its DMPs)
  #   auto            dmp_node's own onset detection of the giver's hand moving toward it
  start: receiver_onset
  # `demo --realtime`: the clock the node processes run on
  #   system     the system clock, as in a lab: no /clock; bag_replay plays the skeleton and
  #              the recording's metadata with their header stamps on the system clock
  #              (restamp), as a live camera stamps its data
  #   recording  the recording's /clock (use_sim_time), published every clock_step_s
  realtime_clock: system
  # Camera pose (depth_camera_link in lwr_base) when the recording carries no camera_in_mocap.
  camera_in_lwr_base:
    position: [0.0, 0.0, 0.4]
    orientation: [-0.5, 0.5, -0.5, 0.5]
  # Wall-clock bound for the in-process nodes to discover each other before replay starts (s).
  discovery_timeout_s: 10.0
