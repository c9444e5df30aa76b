# driver_node parameters. On the rig: socketcan on can0 (see README, "The rig").
# ros2 run cdam_control driver_node --ros-args --params-file config/driver.yaml
driver:
  ros__parameters:
    interface: socketcan          # socketcan | virtual | inprocess (test buses within one process)
    channel: can0
    joints: [joint1, joint2]
    esc_ids: [1, 2]               # C610 IDs (set with the ESC's button), one per joint
    gm6020_ids: [0]               # GM6020 motors on the same bus (0: none); IDs 5-8 would collide
    torque_constant: 0.18         # N m/A at the M2006 P36 output shaft
    transmission_ratio: [1.0, 1.0] # cable reduction joint/motor output per joint
    direction: [1, 1]             # +1/-1: makes positive torque move the joint positively
    current_limit: 10.0           # A; the C610 cannot do more
    command_timeout: 0.05         # s; older torque commands -> zero current
    feedback_timeout: 0.1         # s; a silent ESC is offline -> zero current to it
    send_rate_hz: 1000.0
    enabled: true
