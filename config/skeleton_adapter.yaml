# Parameters of skeleton_adapter (ROS 2 parameter file):
#   ros2 run dmp_handover skeleton_adapter --ros-args --params-file config/skeleton_adapter.yaml
# Subscribes body_tracking_data (Azure Kinect MarkerArray, sensor-data QoS), publishes
# human/hand (PoseStamped in output_frame). All values can be changed at run time
# (`ros2 param set /skeleton_adapter hand left`); a change of camera pose, hand, body or frame
# restarts the filter. ROS parameters are typed: floats need a decimal point.
/**/skeleton_adapter:
  ros__parameters:
    # Pose of depth_camera_link (x right, y down, z forward) in output_frame: the static
    # transform (no tf2). Default: 0.4 m above the robot base, looking along the robot's +x
    # (toward the giver). `dmp-handover demo` computes it from the recording's camera_in_mocap.
    camera_position: [0.0, 0.0, 0.4]            # m
    camera_orientation: [-0.5, 0.5, -0.5, 0.5]  # quaternion [qx, qy, qz, qw]
    camera_frame: depth_camera_link   # markers in another frame are dropped
    output_frame: lwr_base
    hand: right                       # right | left hand of the partner
    body_id: -1                       # -1: the body nearest the robot base; else a fixed id
    switch_margin_m: 0.2              # nearest-body hysteresis (m): keep the partner unless
                                      # another body is nearer by more than this
    # One Euro filter (Casiez, Roussel, Vogel, CHI 2012): cutoff = min_cutoff + beta * speed.
    # At rest, 1 Hz at 30 Hz frames keeps about a third of the joint jitter (white-noise std
    # ratio sqrt(alpha / (2 - alpha)) = 0.31, alpha = 0.17); at a reaching speed of 1 m/s the
    # cutoff rises to 11 Hz, a lag of 1 / (2 pi 11 Hz) = 14 ms (14 mm at 1 m/s). On synthetic
    # recordings (make-bags --seed 3, 8 bags) against the mocap hand: raw Kinect hand RMS 20.3 mm
    # and 13.8 mm frame-to-frame jitter at rest; beta 10: 21.6 mm, 3.2 mm; beta 5: 24.9 mm, 2.6 mm.
    min_cutoff: 1.0                   # Hz
    beta: 10.0                        # Hz per m/s
    d_cutoff: 1.0                     # Hz, cutoff of the speed estimate
    timeout_s: 0.5                    # hand unseen longer (s): lost, nothing published
    use_marker_orientation: false     # true: the hand marker's orientation; false: identity
