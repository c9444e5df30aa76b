# The gains for a rig: tuned to hold over the stated rig ranges, not one plant (docs/tuning.md).
# Tuned by cdam-tune (cdam_control/tune.py), three studies on the same family; the whole of each
# (spec, every repeat, importances) is config/controller_tuned.json. Per controller, the set of
# the three that holds MuJoCo rigs 0-11 still, also once their disturbance ends (docs/results.md):
# proposed, fntsmc: cdam-tune --family rig --hold 2 --statistic cvar --variants 24 --hold-limit 1
#   --trials 400 --repeats 2 --workers 2 --out DIR (all four controllers, 2376 s on 2 cores);
# composite: the same with --kick (ladrc and composite, 2593 s);
# ladrc: the same without --hold-limit and with --trials 150 (1983 s).
# Family: 24 plant variants (seed 0, the stated rig ranges with their disturbances) x scenarios experiment, sim1, 8 s each (the first 2 s holding the start), rig effects of experiment.
# Objective: CVaR90 of per-run max(RMSE) + 5 deg x saturation share + 0.001 deg/(N m/s) x torque TV; with the hold rule, a run holding its start more than 1 deg off adds 10 deg per degree over.
# Scores: the objective with the hold rule on the family (cdam-tune --evaluate, --hold-limit 1).
# proposed: score 0.8197
# ladrc: score 0.8070 (0.7590 without the rule)
# fntsmc: score 1.0972
# composite: score 0.7871
# controller: ladrc, the file's choice: it needs no motor_states (the composite scores best here).
controller:
  ros__parameters:
    joints: [joint1, joint2]
    rate_hz: 1000.0
    controller: ladrc            # proposed | ladrc | fntsmc | composite
    torque_limit: [1.8, 1.8]
    state_timeout: 0.02

    proposed:                       # tuned
      m_bar: [0.0650059, 0.00332877]
      a1: [3.27581, 2.32854]
      a2: [121.18, 258.051]
      b1: [0.139855, 0.667969]
      b2: [0.302243, 0.496982]
      c1: [0.98774, 0.965978]
      c2: [0.874849, 0.69926]
      eta_max: [136.579, 2.16162]
      eta_min: [0.517991, 0.105038]
      theta1: [0.224321, 112.592]
      theta2: [646.336, 481.785]
      theta3: [3.71457, 0.0204699]
      omega_o: [28.7295, 60.3969]
      delta: [0.073289, 0.362301]
      eta_init: [0.517991, 0.105038]
      frac_window: 500
      frac_horizon: 3600.0

    ladrc:                       # tuned
      omega_c: [31.2696, 62.6647]
      omega_o: [29.7118, 352.499]
      m_bar: [0.0430056, 0.00105682]

    fntsmc:                       # tuned
      alpha: [1.90556, 2.46582]
      beta: [1.56557, 1.85473]
      k1: [17.9557, 40.958]
      k2: [0.0101115, 0.00795641]
      omega: [517.27, 528.805]
      m_bar: [0.00294558, 0.0011088]
      velocity_cutoff_hz: 39.0599
      boundary_layer: [0.0525549, 0.0824973]    # not in the paper: sat(s/phi) for sgn(s) [rad]; 0 is the paper's sgn
      integral_rate: [3.90399, 2.27533]     # not in the paper: the layer's conditional integrator [1/s]; 0 is none

    composite:                       # tuned
      m_bar: [0.0189181, 0.00102678]
      a1: [244.027, 5.81134]
      a2: [46.309, 769.467]
      b1: [0.0528052, 0.252835]
      b2: [0.0544593, 0.36544]
      c1: [0.983502, 0.614138]
      c2: [0.964381, 0.63134]
      eta_max: [20.9754, 4.61177]
      eta_min: [3.5358, 0.0148355]
      theta1: [0.890628, 275.698]
      theta2: [2.61881, 49.1542]
      theta3: [2.49891, 0.0131807]
      omega_o: [20.6722, 76.573]
      delta: [0.0140636, 0.272749]
      eta_init: [3.5358, 0.0148355]
      frac_window: 500
      frac_horizon: 3600.0
      k_v: [0.168277, 0.0674816]
      motor_velocity_cutoff_hz: 200.0
