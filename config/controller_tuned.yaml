# The gains for a rig: tuned to hold over the stated rig ranges, not one plant (docs/tuning.md).
# Tuned by cdam-tune (cdam_control/tune.py), two studies on the same family; the whole of both
# (spec, every repeat, importances) is config/controller_tuned.json.
# proposed, fntsmc: cdam-tune --family rig --hold 2 --statistic cvar --variants 24 --hold-limit 1
#   --trials 400 --repeats 2 --workers 2 --out DIR (all four controllers, 2376 s on 2 cores). Its
#   ladrc and composite sets cycle at the hanging start of MuJoCo rigs 6 and 9 (docs/results.md)
#   once its disturbance ends, so those two are from the study before it:
# ladrc, composite: the same without --hold-limit and with --trials 150 (1983 s).
# Family: 24 plant variants (seed 0, the stated rig ranges with their disturbances) x scenarios experiment, sim1, 8 s each (the first 2 s holding the start), rig effects of experiment.
# Objective: CVaR90 of per-run max(RMSE) + 5 deg x saturation share + 0.001 deg/(N m/s) x torque TV; with the hold rule, a run holding its start more than 1 deg off adds 10 deg per degree over.
# Scores: the objective with the hold rule on the family (cdam-tune --evaluate, --hold-limit 1).
# proposed: score 0.8197
# ladrc: score 0.8070 (0.7590 without the rule)
# fntsmc: score 1.0972
# composite: score 1.6670 (1.0530 without the rule)
# controller: ladrc, the best-scoring set tuned here (the base file runs proposed).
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
