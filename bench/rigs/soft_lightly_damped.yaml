# A rig written by hand, not drawn from rig_ranges: an arm with soft, lightly damped cables, the
# case the stated ranges once hid. MuJoCo geometry (cdam_control/mujoco_plant.RigGeometry); SI units.
# Every value below was chosen, not drawn; where it lies outside what draw_rig would give, it says so.

# A longer upper arm and a shorter forearm than the package's 280 / 235 mm.
l1: 0.310
l2: 0.220
# Heavier upper link (an aluminium insert), a light carbon forearm.
link_mass: [0.135, 0.070]
link_section: [0.020, 0.006]
elbow_mass: [0.010, 0.014]
tip_mass: 0.012
# A 60 g payload 20 mm short of the tip and 5 mm above the link's axis (off-axis: draw_rig never
# places one there).
payload: 0.060
payload_position: [0.200, 0.005]
gravity: 9.81
# 1 mm Dyneema on 12 mm pulleys: soft cables, 42 and 33 N m/rad, damped at 3 % and 2 % of
# critical for their cable modes (K_d = 2 zeta sqrt(K_s J M / (J + M)), M the link inertia at the
# default pose: 0.0099 and 0.0050 N m s/rad), with 0.2 and 0.29 deg of slack.
cable_stiffness: [42.0, 33.0]
cable_damping: [0.0099, 0.0050]
cable_slack: [0.0035, 0.0050]
# Rotors: one a little heavier and stickier than the M2006 estimate, one lighter and freer.
rotor_inertia: [6.6e-4, 5.4e-4]
rotor_damping: [8.0e-4, 3.0e-4]
rotor_friction: [0.045, 0.020]
timestep: 0.0002
