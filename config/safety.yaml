# Safety envelope of dmp_node (dmp_handover.safety.SafetyLimits.from_yaml reads the `safety`
# section; a plain mapping of the same keys works too). Frame: lwr_base (origin at the
# receiver's shoulder = the robot's A2 axis, z up, x toward the partner; the arm hangs from a
# mount whose flange is 0.31 m above the origin). Handover targets are typically
# x 0.2..0.7, y -0.4..0.4, z -0.6..-0.1 m.
#
# Joint range, speed and acceleration limits come from the robot model
# (dmp_handover.kinematics.LwrKinematics: KUKA LBR 4+ data sheet; acceleration = speed / 0.1 s)
# unless set here as 7 values (lower, upper in rad; velocity in rad/s; acceleration in rad/s^2).
# ROS parameters are typed: floats need a decimal point.
/**/dmp_node:
  ros__parameters:
    safety:
      # Workspace box (m): every handover target and the hanging rest pose (tool ~1 m below the
      # shoulder); at most 0.15 m behind the shoulder plane; nothing above the mount flange.
      workspace_min: [-0.15, -0.6, -1.05]
      workspace_max: [0.95, 0.6, 0.25]
      # Keep-out sphere around the robot's base and shoulder (m): the A1/A2 housings (~0.07 m)
      # plus the object in the hand (~0.1 m). 0.0 disables it.
      keep_out_center: [0.0, 0.0, 0.1]
      keep_out_radius: 0.2
      # Cartesian tool speed limit (m/s). ISO/TS 15066 Annex A permits ~1.37 m/s in transient
      # contact with the hand (F = 280 N, k = 75 N/mm, m_hand = 0.6 kg, m_robot = 8.5 kg); use
      # 0.25 (ISO 10218-1 reduced speed) when teaching.
      max_tool_speed: 1.2
      # Fractions (0, 1] of the robot model's joint speed and acceleration limits.
      velocity_scale: 1.0
      acceleration_scale: 1.0
      # Joint jerk limit (rad/s^3, one value or 7); 0.0: acceleration-limited motion.
      jerk: [0.0]
      # Margins: targets stay this far inside the joint range (rad); the tool's predicted
      # stopping path this far inside the workspace (m); this fraction of max_tool_speed is
      # kept in reserve during normal motion.
      joint_margin: 0.02
      workspace_margin: 0.02
      tool_speed_margin: 0.05
