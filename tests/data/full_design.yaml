schema_version: 1
name: PUMA-type arm, shoulder/elbow harmonic drives

robot:
  kinematics:
    convention: dh            # dh | mdh | shape | urdf
    units: {length: mm, angle: deg}
    joints:                   # dh: row i = Rz(q_i + offset)·Tz(d)·Tx(a)·Rx(alpha)
      - {name: J1, d: 671.8,  a: 0,     alpha: 90,  limits: [-160, 160]}
      - {name: J2, d: 0,      a: 431.8, alpha: 0,   limits: [-45, 225]}
      - {name: J3, d: 150.05, a: 20.3,  alpha: -90, limits: [-225, 45]}
      - {name: J4, d: 431.8,  a: 0,     alpha: 90,  limits: [-110, 170]}
      - {name: J5, d: 0,      a: 0,     alpha: -90, limits: [-100, 100]}
      - {name: J6, d: 0,      a: 0,     alpha: 0,   limits: [-266, 266]}
      # type: revolute (default) | continuous (limits optional, default ±180 deg)
      # | prismatic (then d is the joint variable's zero and limits are lengths);
      # offset: zero offset added to the joint variable (default 0).
      # mdh: row i = Rx(alpha_{i-1})·Tx(a_{i-1})·Rz(q_i + offset)·Tz(d_i), the row
      # holding alpha_{i-1}, a_{i-1} as Craig writes them.
  # shape: {convention: shape, units: …, links: [{a, b, c, alpha, beta, gamma}, …]  # n + 1
  #         joints: [{name, type, limits}, …]}
  # urdf:  {convention: urdf, file: arm.urdf, base: base_link, tip: tool0}  # path relative to this file
  base: {xyz: [0, 0, 0], rpy: [0, 0, 0], units: {length: mm, angle: deg}}  # rpy as in URDF
  tool: {xyz: [0, 0, 100], units: {length: mm}}   # tool point in the last joint's frame
  gravity: {direction: [0, 0, -1], g: 9.81 m/s^2}  # in the mounting frame (the default)
  masses:                     # for gravity torques (a URDF brings its own), by link name;
    link2: {mass: 17.4 kg, com: [-363.8, 6, 227.5], units: {length: mm}}
    link3: {mass: 4.8 kg, com: [-20.3, -14.1, 70], units: {length: mm}}
    # com in the link's own frame: DH frame i (end of row i) for dh, the frame
    # at joint i for mdh, the URDF link frame for urdf; link{n}: joint n's frame
  payload: {mass: 2 kg, com: [0, 0, 50], units: {length: mm}}   # in joint n's frame

drives:                       # per joint; joints not listed are rigid and ideal
  J2:                         # shoulder
    encoder: {counts_per_rev: 2500, reduction: 100}   # on the motor, before the drive
    stiffness: {model: harmonic_drive, T1: 29 N*m, T2: 108 N*m,
                K1: 6.7e4 N*m/rad, K2: 1.1e5 N*m/rad, K3: 1.2e5 N*m/rad}
  J3:                         # elbow
    encoder: {counts_per_rev: 2500, reduction: 100}
    stiffness: {model: linear, k: 5.0e4 N*m/rad}
  J1:
    encoder: {counts_per_rev: 2500, reduction: 100}   # vertical axis: no gravity torque
base_bearing: {moment_stiffness: 2000 N*m/arcmin}      # tilt about the mounting origin

tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg, distribution: normal, k: 3}
  transforms:                 # base, link1 … link5, tool (n + 1 names for n = 6)
    link1: {dalpha: ±30 arcsec, dbeta: ±30 arcsec}    # a block's distribution applies
    tool: {da: ±0.1 mm, db: ±0.1 mm, dc: +0.2/-0.1 mm, distribution: uniform}  # to what it sets
  features:                   # one drawing feature = one more random input, added to
    shoulder_bore:            # the parameters it moves, with these coefficients
      tolerance: ±20 arcsec
      moves: {link1.dalpha: 1.0, link2.dalpha: -1.0}
  costs:                      # for allocation: cost = a + b / t per tolerance (optional)
    length: {a: 1, b: 0.05 mm}
    angle: {a: 1, b: 0.01 deg}

workspace:
  poses: 256                  # a power of two keeps Sobol sampling balanced
  sampling: sobol             # random | sobol | grid
  limits: {J1: [-90 deg, 90 deg]}   # narrows the joint limits; others use them

spec:
  accuracy: 0.5 mm            # position error the customer is promised
  metric: max                 # robot-level, over the workspace poses: max | rms | p95
  yield: 0.9973               # share of built robots that must meet it
  after_calibration: 0.1 mm   # optional: the promise for calibrated robots
  regression_margin: 5 %      # optional: for batch checks against a baseline

analysis:
  samples: 10000              # simulated robots
  seed: 1                     # one seed; poses, robots, noise draw from streams spawned from it
  sensitivity:
    method: sobol             # sobol | rbd_fast (given data, from the Monte-Carlo sample)
    n: 1024                   # power of two; or converge: {ci: 0.02, top: 5, max_n: 16384}
    output: metric            # metric (the spec's) | rms | pose
    # pose: 17, coordinate: x  # with output: pose (coordinate x | y | z | norm)
    groups: [transform, kind] # each grouping is its own run; the per-input table (parameters
                              # and features) always; a feature is its own group

calibration:                  # present ⇒ calibration studies and the inverse mode run
  measurements: 80
  measure: position           # position | pose
  noise: {position: 0.05 mm, orientation: 0.002 deg}   # instrument σ per axis
  instrument: {known: true, xyz: [2000, 0, 0], rpy: [0, 0, 180], units: {length: mm, angle: deg}}
  # the pose of the robot's mounting frame in the instrument frame, in which measurements
  # are expressed; known: false ⇒ it is identified (and absorbs the base errors)
  poses: {select: optimised, index: O1, candidates: 2000}   # or {select: random}
  limits: {J2: [-120 deg, 0 deg]}   # optional: the region measured in (cut to J2's limits: [-45, 0] deg)
  identify_compliance: false
  validation_poses: 1000
  robots: 1000                # population for calibration in the loop
