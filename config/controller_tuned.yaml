# The gains for a rig: tuned to hold over the stated rig ranges, not one plant (docs/tuning.md).
# Tuned by cdam-tune (cdam_control/tune/); each study whole (spec, every repeat, importances) is
# in config/controller_tuned.json. LADRC and the composite are one study on the rig family whose
# cables are drawn at 2-20 % of critical damping (rig_ranges):
#   cdam-tune --controller proposed,ladrc,fntsmc,composite --family rig --hold 2 --statistic cvar
#   --variants 24 --hold-limit 1 --kick --trials 300 --repeats 2 --workers 2 --out DIR (3804 s on 2 cores)
# The proposed and FNTSMC sets are the same study with every run at both transport delays (0 and
# 1 periods: over CAN a command flows from the next period on, offline one period later;
# docs/simulation.md): the same with --controller proposed (994 s), and fntsmc (538 s),
# --delays 0,1 --base controller_tuned.yaml
# Family: 24 plant variants (seed 0, the stated rig ranges with their disturbances) x scenarios experiment, sim1, 8 s each (the first 2 s holding the start), each also held 4 s with its disturbance ending at 1 s, rig effects of experiment.
# Objective: CVaR90 of per-run max(RMSE) + 5 deg x saturation share + 0.001 deg/(N m/s) x torque TV; a run holding its start more than 1 deg off adds 10 deg per degree over.
# Scores on the family of the study they come from (docs/results.md has them on MuJoCo rigs):
# proposed: score 0.9359 (on the family at both delays)
# ladrc: score 1.8440
# fntsmc: score 1.3007 (on the family at both delays)
# composite: score 2.1154
# controller: fntsmc, the file's choice: it needs no motor_states, the guard stopped it on none
# of the MuJoCo rigs measured, at either transport delay, the arm written by hand included (0.87
# deg worst on 36 drawn rigs), and as the bring-up's step 1 its runs are identified with either
# timing, on that arm over CAN too, where the set before rang at its cable mode and was refused;
# the proposed set and the composite track closer on most drawn rigs (docs/results.md).
controller:
  ros__parameters:
    joints: [joint1, joint2]
    rate_hz: 1000.0
    controller: fntsmc           # proposed | ladrc | fntsmc | composite
    torque_limit: [1.8, 1.8]
    state_timeout: 0.02

    proposed:                       # tuned
      m_bar: [0.0512869, 0.0193539]
      a1: [0.843211, 0.446268]
      a2: [136.006, 21.2182]
      b1: [0.463223, 0.551098]
      b2: [0.375546, 0.487216]
      c1: [0.928067, 0.919728]
      c2: [0.963013, 0.693875]
      eta_max: [0.123505, 41.4612]
      eta_min: [0.0570987, 0.568528]
      theta1: [0.211083, 323.063]
      theta2: [922.141, 376.58]
      theta3: [3.46809, 0.0364935]
      omega_o: [22.676, 23.9605]
      delta: [0.417468, 0.391698]
      eta_init: [0.0570987, 0.568528]
      frac_window: 500
      frac_horizon: 3600.0

    ladrc:                       # tuned
      omega_c: [9.72071, 94.4567]
      omega_o: [33.9904, 155.001]
      m_bar: [0.0348013, 0.00130671]

    fntsmc:                       # tuned
      alpha: [1.62238, 3.53524]
      beta: [1.49888, 1.82224]
      k1: [3.09503, 41.3115]
      k2: [0.00339108, 0.00687274]
      omega: [1502.87, 513.177]
      m_bar: [0.00100113, 0.00102127]
      velocity_cutoff_hz: 17.3327
      boundary_layer: [0.0858422, 0.0802954]
      integral_rate: [1.34615, 2.11012]

    composite:                       # tuned
      m_bar: [0.01514, 0.00150504]
      a1: [61.8208, 1.81203]
      a2: [77.8423, 449.505]
      b1: [0.170091, 0.262582]
      b2: [0.12577, 0.396323]
      c1: [0.971024, 0.610175]
      c2: [0.945122, 0.555617]
      eta_max: [65.6337, 11.6348]
      eta_min: [13.724, 0.0310431]
      theta1: [1.20326, 77.2026]
      theta2: [1.24969, 163.497]
      theta3: [2.48536, 0.0144659]
      omega_o: [20.1859, 50.5477]
      delta: [0.0137211, 0.51783]
      eta_init: [13.724, 0.0310431]
      frac_window: 500
      frac_horizon: 3600.0
      k_v: [0.0570913, 0.139118]
      motor_velocity_cutoff_hz: 200.0
