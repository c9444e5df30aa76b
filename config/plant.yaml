# Plant model of the 2-DOF cable-driven arm (cdam_control/model.py, eqs (1)-(2)).
# SI units; motor-side quantities are referred to the joint through gearbox and cable.
# The paper gives only the totals (515 mm fully extended, 221 g moving mass); the rest are
# our estimates, each with its source. q = 0 is the link horizontal, q1 positive upwards.

# Links: 515 mm in all (paper, section 2.1), split 280/235 mm.
l1: 0.280
l2: 0.235
# Moving mass 221 g (paper, section 2.1), split roughly by length: 120 g + 101 g.
m1: 0.120
m2: 0.101
# Centres of mass: mid-link for link 1 (uniform nylon), a little inboard on link 2
# (end effector is a light suction nozzle, the joint shaft and pulley are heavier).
lc1: 0.140
lc2: 0.110
# Inertias about the centres of mass: uniform rods, m*l^2/12.
i1: 7.84e-4
i2: 4.65e-4
g: 9.81

# Cable stiffness K_s ~ 2 r^2 EA / L (docs/design.md, section 5): 1.5 mm pretensioned steel rope
# (EA ~ 180 kN with a 0.5 fill factor), 15 mm pulleys, 0.3 m runs: ~300 N m/rad. (A softer
# 1 mm rope on 12 mm pulleys gives 40-75 N m/rad, a 10-20 Hz mode that none of the controllers
# tolerates at their published observer bandwidths.)
k_s: [300.0, 300.0]
# Cable damping: about 10 % of critical for the cable mode, 2*0.1*sqrt(K_s*J_eff), J_eff ~ 5e-4.
k_d: [0.08, 0.08]
# M2006 P36 rotor inertia is not published: a ~8 g inner rotor of ~6 mm radius plus the first
# gear stage, ~4e-7 kg m^2, times 36^2 = 1296, plus the pulley: ~6e-4 kg m^2 at the output.
j_m: [6.0e-4, 6.0e-4]
# Gearbox losses split from the no-load point (500 rpm = 52 rad/s at the output, ~0.3 A
# no-load current = 0.054 N m): viscous 5e-4 N m s/rad (0.026 N m at 52 rad/s) ...
d_m: [5.0e-4, 5.0e-4]
# ... and Coulomb 0.03 N m, smoothed by tanh over 0.01 rad/s.
coulomb: [0.03, 0.03]
coulomb_velocity: 0.01
# Cable slack at reversal, half-width of the dead band [rad]. Zero here (the paper's
# simulations use an elastic joint); the `experiment` scenario sets 0.25 deg.
slack: [0.0, 0.0]
# Point mass at the end effector [kg]; the `sim2` scenario carries 50 g.
payload: 0.0
