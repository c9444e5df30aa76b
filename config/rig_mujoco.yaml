# The arm as a MuJoCo rig (cdam_control/mujoco_plant.py; docs/simulation.md, "MuJoCo truth"):
# geometry you can measure on the bench, not model.py's lumped parameters. MuJoCo computes the
# links' centres of mass and inertias from the shapes below, and integrates its own equations.
# SI units; the arm moves in the vertical plane, q = 0 is the link horizontal, q1 positive upwards.
# Export the MJCF it builds, to edit or view it: python -m cdam_control.mujoco_plant rig_mujoco.yaml

# Links, joint axis to joint axis (link 2: to its tip). 515 mm in all (paper, section 2.1).
l1: 0.280
l2: 0.235
# Each link is a uniform bar along its length: mass [kg] and cross-section, width in the arm's
# plane x thickness [m] (nylon, 20 x 6 mm).
link_mass: [0.120, 0.0845]
link_section: [0.020, 0.006]
# Joint-2 hardware at the elbow, a disc of 12 mm radius each [kg]: the part fixed to link 1
# (bearing housing) and the part turning with link 2 (shaft, pulley).
elbow_mass: [0.0, 0.0115]
# The end effector (suction nozzle) at the tip of link 2 [kg]; 221 g moving mass in all, as
# config/plant.yaml (whose lumped estimates these shapes replace).
tip_mass: 0.005
# Payload [kg] and where it sits in link 2's frame, from joint 2: along the link, and across
# it (positive: above the link when it is horizontal) [m].
payload: 0.0
payload_position: [0.235, 0.0]
gravity: 9.81

# Cables, per joint, as fixed tendons from the rotor (referred to the joint) to the link:
# stiffness [N m/rad], damping [N m s/rad] and slack, the half-width of the dead band [rad].
cable_stiffness: [300.0, 300.0]
cable_damping: [0.08, 0.08]
cable_slack: [0.0, 0.0]
# M2006 P36 rotors through the 36:1 gearbox, referred to the joint: inertia [kg m^2],
# viscous damping [N m s/rad] and dry (Coulomb) friction [N m], MuJoCo's frictionloss.
rotor_inertia: [6.0e-4, 6.0e-4]
rotor_damping: [5.0e-4, 5.0e-4]
rotor_friction: [0.03, 0.03]

# Longest integration step [s]: each control period is split into equal steps no longer
# than this (RK4). 0.2 ms keeps the stiffest cable drawn here (600 N m/rad) well resolved.
timestep: 0.0002
