# Dimensions of the HBS 2.0 hand: the one source of the description (hbs2_hand_macro.urdf.xacro
# reads it with xacro.load_yaml) and of any physics model. Schema: doc/description.md.
#
# SI units throughout: m, kg, rad, N, rad/s. The palm frame <prefix>palm has its origin at the
# middle of the wrist face, +z from the wrist towards the fingertips, +y out of the palm's
# grasping side (the side the fingers close towards), +x towards the thumb.
#
# APPROXIMATE: the published papers on HBS 2.0 give no drawing of the hand. Every length,
# radius, placement, mass and travel below is an estimate for a 3D-printed hand of adult human
# size; each value marked "approx." should be replaced by a measurement of the real hand.
# Only the layout is the hand's own: five fingers, one TCP muscle and one tendon per finger
# (one degree of freedom each), and one load cell per muscle.

palm:
  # A box from the wrist face (z = 0) to the knuckles (z = size[2]).
  size: [0.085, 0.030, 0.100]      # x width, y thickness, z length; approx.
  mass: 0.250                      # with the tendon guides; approx.

grip:
  # The one actuated synergy joint <prefix>hand_grip: 0 = every finger released (open),
  # 1 = closed. Every finger joint is a mimic of it with multiplier = travel / (upper - lower).
  lower: 0.0
  upper: 1.0
  # The grip's effort is the sum of the five measured forces: five times the controllers'
  # largest accepted setpoint, max_force_n (0.2 N, config/hbs2_hand.yaml).
  effort_limit_n: 1.0
  # Fastest grip change, 1/s: the muscles close a finger in about a second at full voltage.
  velocity_limit: 1.0              # approx.

# Every finger joint: its effort limit (N m) and velocity limit (rad/s).
finger_joint:
  effort_limit_nm: 0.05            # approx. (0.2 N of tendon on a ~5 mm moment arm, x50 margin)
  velocity_limit: 2.0              # approx.

# A load cell (Omega LCEB-5) per muscle, fixed to the palm where its muscle's tendon is
# anchored; the tendon pulls along the cell frame's +z, so force.z of <ns>/<finger>/force is
# a tension along +z of <prefix><finger>_load_cell.
load_cell:
  size: [0.012, 0.008, 0.016]      # x, y, z box; approx. (LCEB-5 body ~ 12 x 8 x 16 mm)
  mass: 0.010                      # approx.

# Fingers, thumb first as everywhere in the package (hand_names.FINGERS). Each finger:
#   base_xyz, base_rpy: the first joint's frame in the palm frame. The finger's phalanges lie
#     along +z of their own frames; each joint turns about -x of its frame, so a positive
#     angle flexes the finger towards the palm's +y side.
#   phalanges: proximal to distal; each one's length (m, from its joint to the next), radius
#     (m, a cylinder), mass (kg) and its joint's travel (rad: the joint's upper limit, lower 0,
#     and its mimic multiplier). The travels share one tendon: at grip 1 each joint is at its
#     travel.
#   load_cell_xyz, load_cell_rpy: the load cell's frame in the palm frame.
fingers:
  thumb:
    # On the palm's grasping side near the wrist, on the thumb's side: the thumb stands out of
    # the palm (+y) and flexes towards the fingertips (+z), in opposition to the fingers,
    # which flex towards the wrist.
    base_xyz: [0.025, 0.012, 0.030]                        # approx.
    base_rpy: [1.57079632679490, 0.0, 3.14159265358979]    # approx.
    phalanges:
      - {name: proximal, length: 0.042, radius: 0.0100, mass: 0.012, travel: 0.90}  # approx.
      - {name: distal, length: 0.032, radius: 0.0095, mass: 0.008, travel: 1.10}    # approx.
    load_cell_xyz: [0.030, 0.0, 0.012]       # approx.
    load_cell_rpy: [3.14159265358979, 0.0, 0.0]
  index:
    base_xyz: [0.029, 0.0, 0.100]            # approx.
    base_rpy: [0.0, 0.0, 0.0]
    phalanges:
      - {name: proximal, length: 0.045, radius: 0.0090, mass: 0.010, travel: 1.30}  # approx.
      - {name: middle, length: 0.026, radius: 0.0085, mass: 0.006, travel: 1.50}    # approx.
      - {name: distal, length: 0.021, radius: 0.0080, mass: 0.004, travel: 1.00}    # approx.
    load_cell_xyz: [0.029, 0.0, 0.020]       # approx.
    load_cell_rpy: [3.14159265358979, 0.0, 0.0]
  middle:
    base_xyz: [0.009, 0.0, 0.100]            # approx.
    base_rpy: [0.0, 0.0, 0.0]
    phalanges:
      - {name: proximal, length: 0.050, radius: 0.0090, mass: 0.011, travel: 1.30}  # approx.
      - {name: middle, length: 0.030, radius: 0.0085, mass: 0.007, travel: 1.50}    # approx.
      - {name: distal, length: 0.022, radius: 0.0080, mass: 0.004, travel: 1.00}    # approx.
    load_cell_xyz: [0.009, 0.0, 0.020]       # approx.
    load_cell_rpy: [3.14159265358979, 0.0, 0.0]
  ring:
    base_xyz: [-0.011, 0.0, 0.098]           # approx.
    base_rpy: [0.0, 0.0, 0.0]
    phalanges:
      - {name: proximal, length: 0.047, radius: 0.0088, mass: 0.010, travel: 1.30}  # approx.
      - {name: middle, length: 0.028, radius: 0.0083, mass: 0.006, travel: 1.50}    # approx.
      - {name: distal, length: 0.021, radius: 0.0078, mass: 0.004, travel: 1.00}    # approx.
    load_cell_xyz: [-0.011, 0.0, 0.020]      # approx.
    load_cell_rpy: [3.14159265358979, 0.0, 0.0]
  little:
    base_xyz: [-0.030, 0.0, 0.094]           # approx.
    base_rpy: [0.0, 0.0, 0.0]
    phalanges:
      - {name: proximal, length: 0.037, radius: 0.0078, mass: 0.007, travel: 1.30}  # approx.
      - {name: middle, length: 0.021, radius: 0.0073, mass: 0.004, travel: 1.50}    # approx.
      - {name: distal, length: 0.018, radius: 0.0068, mass: 0.003, travel: 1.00}    # approx.
    load_cell_xyz: [-0.030, 0.0, 0.020]      # approx.
    load_cell_rpy: [3.14159265358979, 0.0, 0.0]

# For physics models (the URDF has no tendon): each finger's one tendon runs over every joint
# of the finger at the same moment arm, from its muscle (anchored at the finger's load cell)
# to the distal phalanx; return springs at the joints open the finger when the tendon slackens.
tendon:
  moment_arm: 0.005                # m at every finger joint; approx.
  # The tendon force (above the pretension the return springs balance when open) at which a
  # free finger reaches every joint's travel: each joint's return spring is
  # moment_arm * close_force_n / travel, so a free finger closes in the mimic rule's shape.
  close_force_n: 0.030             # approx.
  joint_damping: 2.0e-4            # N m s/rad at every finger joint; approx.
# Surfaces: the finger pads' and the palm's sliding friction (an object's own friction, set
# by the simulation's scenario, takes over where it touches them).
contact:
  friction: 0.5                    # approx.
