# UR5-class arm from its maker's published standard DH parameters. Joints 2–4
# are parallel: plain DH has no parameter for a tilt about y between them, the
# six-parameter error model does (dbeta of link1 … link3).
schema_version: 1
name: UR5-class arm — cast aluminium links, ±0.1 mm / ±0.02° machining

robot:
  kinematics:
    convention: dh
    units: {length: mm, angle: deg}
    joints:
      - {name: shoulder_pan,  d: 89.159, a: 0,      alpha: 90,  limits: [-360, 360]}
      - {name: shoulder_lift, d: 0,      a: -425,   alpha: 0,   limits: [-360, 360]}
      - {name: elbow,         d: 0,      a: -392.25, alpha: 0,  limits: [-360, 360]}
      - {name: wrist_1,       d: 109.15, a: 0,      alpha: 90,  limits: [-360, 360]}
      - {name: wrist_2,       d: 94.65,  a: 0,      alpha: -90, limits: [-360, 360]}
      - {name: wrist_3,       d: 82.3,   a: 0,      alpha: 0,   limits: [-360, 360]}
  tool: {xyz: [0, 0, 150], units: {length: mm}}     # gripper tip 150 mm from the flange

tolerances:
  default: {length: ±0.1 mm, angle: ±0.02 deg, distribution: normal, k: 3}
  transforms:
    base: {da: ±0.3 mm, db: ±0.3 mm, dc: ±0.3 mm, dgamma: ±0.05 deg}   # mounting on the table
    tool: {da: ±0.2 mm, db: ±0.2 mm, dc: ±0.2 mm, distribution: uniform}  # gripper fixture

workspace:
  poses: 256
  sampling: sobol
  limits: {shoulder_pan: [-180 deg, 180 deg], shoulder_lift: [-180 deg, 0 deg],
           elbow: [-150 deg, 150 deg], wrist_1: [-180 deg, 180 deg],
           wrist_2: [-180 deg, 180 deg], wrist_3: [-180 deg, 180 deg]}

spec:
  accuracy: 2.0 mm
  metric: max
  yield: 0.99

analysis:
  samples: 10000
  seed: 7
