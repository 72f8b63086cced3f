# Parameters of bag_replay (ROS 2 parameter file):
#   ros2 run dmp_handover bag_replay --ros-args --params-file config/bag_replay.yaml
# Plays a rosbag2 recording's topics under relative names (/body_tracking_data is published on
# body_tracking_data, so namespaces and remappings apply: `-r body_tracking_data:=/kinect/bodies`)
# and publishes /clock with the bag's log time: run the other nodes with use_sim_time:=true.
# A /clock topic inside the bag is not replayed. When loop is true, simulated time jumps back
# to the start at the end of the bag (the package's nodes reset their filters and timeouts).
# ROS parameters are typed: floats need a decimal point.
/**/bag_replay:
  ros__parameters:
    bag: ""                 # rosbag2 directory; empty: the bundled demonstration recording
    rate: 1.0               # times real time (run time: yes)
    start_offset: 0.0       # s after the bag's first message
    loop: false             # (run time: yes)
    topics: [""]            # bag topics to play, with or without the leading "/"; [""]: all
    publish_clock: true     # (run time: yes)
    clock_period_s: 0.01    # real-time mode: wall period of publishing due messages and /clock
    delay_s: 0.5            # wall-clock wait before the first message (subscriber discovery)
    # A graph on the system clock (no /clock, use_sim_time false; as in a lab): publish_clock
    # false and restamp true give each played header the system time it plays at, as a live
    # camera stamps its data; start_at_s (s since the epoch) plays the recording's start then.
    restamp: false
    start_at_s: 0.0         # 0: once delay_s and the discovery wait are over
    # Deterministic mode: simulated time advances by clock_step per step, as fast as the graph
    # keeps up, independent of the machine's speed (tests, batch runs).
    deterministic: false
    clock_step: 0.01        # s per step; at most the fastest topic's period (mocap: 0.01 s)
    sync_topic: ""          # e.g. joint_states: step again only once it has had a message
    sync_type: ""           # its type (e.g. sensor_msgs/msg/JointState); "": discover it
    sync_timeout_s: 1.0     # wall s: step anyway when sync_topic stays silent this long
    autoplay: true          # false: an in-process caller drives it (BagReplay.step / play)
