# Controller parameters: Table 1 of the paper, exactly as printed, plus the values the paper
# leaves open (docs/design.md, section 4, item 5), each marked "not in the paper".
# Load with: ros2 run cdam_control controller_node --ros-args --params-file config/controller.yaml
# Per-joint lists are in the order of `joints`.
controller:
  ros__parameters:
    joints: [joint1, joint2]
    rate_hz: 1000.0
    controller: proposed            # proposed | ladrc | fntsmc | composite
    torque_limit: [1.8, 1.8]        # N m at the joint: C610 +-10 A x 0.18 N m/A (M2006 P36)
    state_timeout: 0.02             # s

    proposed:                       # LESO + AST-FONTSMC, eqs (9), (10), (14)-(19)
      m_bar: [0.01, 0.04]
      a1: [1.5, 1.3]
      a2: [1.5, 1.0]
      b1: [0.05, 0.5]
      b2: [0.99, 0.7]
      c1: [0.85, 0.7]
      c2: [0.99, 0.7]
      eta_max: [100.0, 80.0]
      eta_min: [1.0, 1.0]           # Table 1 prints "eta22min" for joint 2: it means eta12min
      theta1: [60.0, 80.0]          # Table 1 has theta1 > theta2 although the text asks
      theta2: [30.0, 30.0]          # theta2 > theta1; loaded as printed, with a warning
      theta3: [0.5, 0.5]
      omega_o: [1800.0, 1300.0]     # rad/s; LESO gains from a triple pole (xi = 3, 3 w, w^2)
      # Not in the paper:
      delta: [0.05, 0.05]           # rad/s, |s| band of eq (16): ~3 deg/s of surface error
      eta_init: [1.0, 1.0]          # start at eta_min and let eq (16) raise the gain
      frac_window: 500              # samples of exact Grunwald-Letnikov weights (0.5 s; bench/bench_fractional.py)
      frac_horizon: 3600.0          # s over which the exponential tail stays accurate

    ladrc:                          # ref [48]
      omega_c: [26.0, 78.0]
      omega_o: [380.0, 160.0]
      m_bar: [0.01, 0.04]           # not in the paper: b0 = 1/m_bar, the proposed one's m_bar

    fntsmc:                         # ref [49]
      alpha: [3.5, 4.0]
      beta: [1.6, 1.6]
      k1: [2.0, 2.0]
      k2: [1.0, 1.0]
      omega: [200.0, 100.0]         # switching gain, rad/s^2 (torque m_bar*omega)
      m_bar: [0.01, 0.04]           # not in the paper: the proposed one's m_bar
      velocity_cutoff_hz: 50.0      # not in the paper: filtered difference for de/dt
      boundary_layer: [0.0, 0.0]    # not in the paper: sat(s/phi) for sgn(s) [rad]; 0 is the paper's sgn
      integral_rate: [0.0, 0.0]     # not in the paper: the layer's conditional integrator [1/s]; 0 is none

    composite:                      # not in the paper: the proposed law of Table 1 plus motor-side damping (Spong 1987),
                                    # u += k_v (dq_hat - dtheta): needs motor_states (driver_node)
      m_bar: [0.01, 0.04]
      a1: [1.5, 1.3]
      a2: [1.5, 1.0]
      b1: [0.05, 0.5]
      b2: [0.99, 0.7]
      c1: [0.85, 0.7]
      c2: [0.99, 0.7]
      eta_max: [100.0, 80.0]
      eta_min: [1.0, 1.0]
      theta1: [60.0, 80.0]
      theta2: [30.0, 30.0]
      theta3: [0.5, 0.5]
      omega_o: [1800.0, 1300.0]
      delta: [0.05, 0.05]
      eta_init: [1.0, 1.0]
      frac_window: 500
      frac_horizon: 3600.0
      k_v: [0.2, 0.2]               # N m s/rad; keep k_v*h/J_m below ~0.3 (one-sample delay)
      motor_velocity_cutoff_hz: 200.0
