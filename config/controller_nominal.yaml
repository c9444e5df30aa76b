# The gains tuned for the package's own plant: the best on config/plant.yaml and the family
# around it, not robust off it (docs/results.md). For a rig, config/controller_tuned.yaml.
# Tuned by cdam-tune (cdam_control/tune.py): cdam-tune --trials 300 --repeats 3 --out DIR (869 s on
# 2 cores). The whole study (spec, every repeat, importances) is config/controller_nominal.json.
# Budget: 300 trials x 3 repeats per controller; seed 0.
# Family: 16 plant variants (seed 0) x scenarios experiment, sim1, 8 s each, rig effects of experiment.
# Objective: P90 of per-run max(RMSE) + 5 deg x saturation share + 0.001 deg/(N m/s) x torque TV.
# proposed: score 0.5190
# ladrc: score 0.2995
# fntsmc: score 1.6714
controller:
  ros__parameters:
    joints: [joint1, joint2]
    rate_hz: 1000.0
    controller: proposed            # proposed | ladrc | fntsmc | composite
    torque_limit: [1.8, 1.8]
    state_timeout: 0.02

    proposed:                       # tuned
      m_bar: [0.0112315, 0.00203264]
      a1: [6.49057, 2.51675]
      a2: [227.747, 443.149]
      b1: [0.302583, 0.463797]
      b2: [0.623989, 0.340087]
      c1: [0.8859, 0.935597]
      c2: [0.757791, 0.616099]
      eta_max: [76.6009, 0.337032]
      eta_min: [10.5659, 0.142778]
      theta1: [0.210338, 18.8018]
      theta2: [18.0654, 33.3915]
      theta3: [3.75458, 0.0520551]
      omega_o: [43.9981, 97.2007]
      delta: [0.00259772, 0.86944]
      eta_init: [10.5659, 0.142778]
      frac_window: 500
      frac_horizon: 3600.0

    ladrc:                       # tuned
      omega_c: [50.185, 298.169]
      omega_o: [33.069, 80.7839]
      m_bar: [0.0387282, 0.00143812]

    fntsmc:                       # tuned
      alpha: [2.58303, 3.19229]
      beta: [1.61632, 1.25239]
      k1: [0.764936, 34.8279]
      k2: [0.0776167, 0.0118538]
      omega: [132.746, 227.991]
      m_bar: [0.00995955, 0.00218993]
      velocity_cutoff_hz: 20.4652
      boundary_layer: [0.0, 0.0]    # not in the paper: sat(s/phi) for sgn(s) [rad]; 0 is the paper's sgn
      integral_rate: [0.0, 0.0]     # not in the paper: the layer's conditional integrator [1/s]; 0 is none

    composite:                      # not tuned: the tuned proposed law plus motor-side damping (Spong 1987),
                                    # u += k_v (dq_hat - dtheta): needs motor_states (driver_node)
      m_bar: [0.0112315, 0.00203264]
      a1: [6.49057, 2.51675]
      a2: [227.747, 443.149]
      b1: [0.302583, 0.463797]
      b2: [0.623989, 0.340087]
      c1: [0.8859, 0.935597]
      c2: [0.757791, 0.616099]
      eta_max: [76.6009, 0.337032]
      eta_min: [10.5659, 0.142778]
      theta1: [0.210338, 18.8018]
      theta2: [18.0654, 33.3915]
      theta3: [3.75458, 0.0520551]
      omega_o: [43.9981, 97.2007]
      delta: [0.00259772, 0.86944]
      eta_init: [10.5659, 0.142778]
      frac_window: 500
      frac_horizon: 3600.0
      k_v: [0.2, 0.2]               # N m s/rad; keep k_v*h/J_m below ~0.3 (one-sample delay)
      motor_velocity_cutoff_hz: 200.0
