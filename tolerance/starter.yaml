# Starter design written by `tolerance init`: a PUMA-560-type arm. Edit it,
# then run `tolerance validate design.yaml` (it lists the transform names) and
# `tolerance analyse design.yaml` (with the calibration section below, the
# simulated calibration and the inverse mode too; --no-calibration skips them).
#
# Units: every value carries its unit ("0.05 mm", "30 arcsec", "0.01 deg"), or a
#   `units:` block in the same mapping says which unit bare numbers are in.
# Tolerances: "±t" (normal with σ = t/k, k = 3 by default, or uniform on [−t, t]),
#   or a one-sided/offset range "+0.2/-0.1 mm". 0 removes a parameter.
# Error parameters of each transform: dalpha dbeta dgamma (rotations about x, y,
#   z of the transform's end frame) and da db dc (translations along x, y, z),
#   acting as As·Trans(da,db,dc)·Rx(dalpha)·Ry(dbeta)·Rz(dgamma).
# Transforms: base (mounting frame → joint 1), link1 … link5 (between joints),
#   tool (joint 6 → tool point). dgamma of link i is the zero offset of joint i+1.
#
# The seed's PUMA-type arm (standard DH as in Corke's toolbox),
# with manufacturing tolerances of its machined links and looser assembly
# tolerances where parts are mounted on each other (base plate, tool flange,
# encoder zero references).
schema_version: 1
name: PUMA 560 — machining ±0.05 mm / ±0.01°, assembly ±0.2 mm / ±0.03°

robot:
  kinematics:
    convention: dh                  # row i = Rz(q_i)·Tz(d_i)·Tx(a_i)·Rx(alpha_i)
    units: {length: mm, angle: deg}
    joints:
      - {name: J1, d: 671.8,  a: 0,     alpha: 90,  limits: [-160, 160]}
      - {name: J2, d: 0,      a: 431.8, alpha: 0,   limits: [-45, 225]}
      - {name: J3, d: 150.05, a: 20.3,  alpha: -90, limits: [-225, 45]}
      - {name: J4, d: 431.8,  a: 0,     alpha: 90,  limits: [-110, 170]}
      - {name: J5, d: 0,      a: 0,     alpha: -90, limits: [-100, 100]}
      - {name: J6, d: 0,      a: 0,     alpha: 0,   limits: [-266, 266]}
  base: {xyz: [0, 0, 0], rpy: [0, 0, 0], units: {length: mm, angle: deg}}
  tool: {xyz: [0, 0, 100], units: {length: mm}}   # tool point 100 mm out on the flange axis
  gravity: {direction: [0, 0, -1], g: 9.81 m/s^2}
  masses:                 # Armstrong, Khatib & Burdick (1986), as in Corke's Robotics Toolbox
    link2: {mass: 17.4 kg, com: [-363.8, 6, 227.5], units: {length: mm}}
    link3: {mass: 4.8 kg, com: [-20.3, -14.1, 70], units: {length: mm}}
    link4: {mass: 0.82 kg, com: [0, 19, 0], units: {length: mm}}
    link5: {mass: 0.34 kg, com: [0, 0, 0], units: {length: mm}}
    link6: {mass: 0.09 kg, com: [0, 0, 32], units: {length: mm}}
  payload: {mass: 2 kg, com: [0, 0, 50], units: {length: mm}}

drives:
  J1: {encoder: {counts_per_rev: 2500, reduction: 100}}
  J2:                                   # shoulder: harmonic drive, size 32
    encoder: {counts_per_rev: 2500, reduction: 100}
    stiffness: {model: harmonic_drive, T1: 29 N*m, T2: 108 N*m,
                K1: 6.7e4 N*m/rad, K2: 1.1e5 N*m/rad, K3: 1.2e5 N*m/rad}
  J3:                                   # elbow: harmonic drive, size 25
    encoder: {counts_per_rev: 2500, reduction: 100}
    stiffness: {model: harmonic_drive, T1: 14 N*m, T2: 48 N*m,
                K1: 3.1e4 N*m/rad, K2: 5.0e4 N*m/rad, K3: 5.7e4 N*m/rad}
base_bearing: {moment_stiffness: 2000 N*m/arcmin}

tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg, distribution: normal, k: 3}   # machined links
  transforms:
    base: {da: ±0.2 mm, db: ±0.2 mm, dc: ±0.2 mm,                               # base plate assembly
           dalpha: ±0.03 deg, dbeta: ±0.03 deg, dgamma: ±0.03 deg}
    link1: {dgamma: ±0.03 deg}          # encoder zero references (rotation about the next axis)
    link2: {dgamma: ±0.03 deg}
    link3: {dgamma: ±0.03 deg}
    link4: {dgamma: ±0.03 deg}
    link5: {dgamma: ±0.03 deg}
    tool: {da: ±0.1 mm, db: ±0.1 mm, dc: +0.2/-0.1 mm, distribution: uniform}  # flange + tool mount
  features:
    shoulder_bore:                      # one bore carries the shoulder and the elbow axes
      tolerance: ±20 arcsec
      moves: {link1.dalpha: 1.0, link2.dalpha: -1.0}

workspace:
  poses: 256
  sampling: sobol

spec:
  accuracy: 1.2 mm
  metric: max
  yield: 0.9973
  after_calibration: 0.2 mm

analysis:
  samples: 10000
  seed: 1

# Simulated end-of-line calibration: each simulated robot is measured in
# `measurements` poses by an instrument (a laser tracker here), its errors are
# identified, and its accuracy after calibration is judged against
# spec.after_calibration. `tolerance calibrate design.yaml` adds the studies.
calibration:
  measurements: 80            # poses measured per robot
  measure: position           # position (tracker, 3 values a pose) or pose (6; needs noise.orientation)
  noise: {position: 0.05 mm}  # instrument noise, σ per axis; pose: add orientation: 5 arcsec
  instrument:                 # where the instrument stands: the mounting frame in its frame
    known: true               # false: its placement is identified with the robot's errors
    xyz: [2000, 0, 0]
    rpy: [0, 0, 180]
    units: {length: mm, angle: deg}
  poses: {select: optimised, index: O1, candidates: 2000}   # or select: random
  identify_compliance: true   # also identify one compliance per drive
  validation_poses: 1000      # poses where the calibrated accuracy is judged
  robots: 200                 # simulated robots calibrated
