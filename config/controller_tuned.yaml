# The gains for a rig: tuned to hold over the stated rig ranges, not one plant (docs/tuning.md).
# Tuned by cdam-tune (cdam_control/tune.py): cdam-tune --family rig --hold 2 --statistic cvar
# --variants 24 --trials 150 --repeats 2 --workers 2 --out DIR (1983 s on 2 cores). The whole
# study (spec, every repeat, importances) is config/controller_tuned.json.
# Budget: 150 trials x 2 repeats per controller; seed 0.
# Family: 24 plant variants (seed 0, the stated rig ranges with their disturbances) x scenarios experiment, sim1, 8 s each (the first 2 s holding the start), rig effects of experiment.
# Objective: CVaR90 of per-run max(RMSE) + 5 deg x saturation share + 0.001 deg/(N m/s) x torque TV.
# Scores: the objective above on the family (first written as its P90; rescored with cdam-tune --evaluate).
# proposed: score 1.0672
# ladrc: score 0.7590
# fntsmc: score 1.2268 (studied again with its boundary layer, up to 0.1 rad, and conditional
#   integrator in the search, the same budget and family; 2.7307 with the paper's sgn)
# composite: score 1.0530
# controller: ladrc, the best-scoring set tuned here (the base file runs proposed).
controller:
  ros__parameters:
    joints: [joint1, joint2]
    rate_hz: 1000.0
    controller: ladrc            # proposed | ladrc | fntsmc | composite
    torque_limit: [1.8, 1.8]
    state_timeout: 0.02

    proposed:                       # tuned
      m_bar: [0.0651159, 0.00425843]
      a1: [5.82346, 3.43581]
      a2: [33.8671, 298.818]
      b1: [0.0542312, 0.539447]
      b2: [0.272113, 0.508678]
      c1: [0.893373, 0.9268]
      c2: [0.805776, 0.761545]
      eta_max: [136.947, 3.42041]
      eta_min: [0.805752, 0.274674]
      theta1: [0.562618, 117.98]
      theta2: [334.795, 913.362]
      theta3: [1.66469, 0.0119028]
      omega_o: [36.864, 28.5362]
      delta: [0.0100372, 0.463608]
      eta_init: [0.805752, 0.274674]
      frac_window: 500
      frac_horizon: 3600.0

    ladrc:                       # tuned
      omega_c: [31.2696, 62.6647]
      omega_o: [29.7118, 352.499]
      m_bar: [0.0430056, 0.00105682]

    fntsmc:                       # tuned
      alpha: [2.10054, 2.35275]
      beta: [1.52548, 1.67375]
      k1: [12.0075, 71.1828]
      k2: [0.0134162, 0.0155742]
      omega: [608.182, 566.865]
      m_bar: [0.00288219, 0.00112625]
      velocity_cutoff_hz: 24.4567
      boundary_layer: [0.0566041, 0.0370309]    # not in the paper: sat(s/phi) for sgn(s) [rad]; 0 is the paper's sgn
      integral_rate: [1.2481, 2.45744]     # not in the paper: the layer's conditional integrator [1/s]; 0 is none

    composite:                       # tuned
      m_bar: [0.00814139, 0.00295699]
      a1: [94.11, 7.46756]
      a2: [206.762, 51.9786]
      b1: [0.244417, 0.311561]
      b2: [0.570272, 0.328424]
      c1: [0.933725, 0.730396]
      c2: [0.921026, 0.511065]
      eta_max: [9.06851, 0.436972]
      eta_min: [5.3387, 0.0535492]
      theta1: [0.275751, 219.623]
      theta2: [7.15695, 40.7694]
      theta3: [0.957446, 0.109335]
      omega_o: [36.6465, 103.396]
      delta: [0.00258221, 0.357812]
      eta_init: [5.3387, 0.0535492]
      frac_window: 500
      frac_horizon: 3600.0
      k_v: [0.174646, 0.223401]
      motor_velocity_cutoff_hz: 200.0
