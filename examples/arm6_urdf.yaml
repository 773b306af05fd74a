# A six-joint arm described by a URDF file (examples/arm6.urdf). Tolerances
# are named by the transforms (base, link1 … link5, tool) or by the URDF's
# child link names, which are aliases of them.
schema_version: 1
name: arm6 from URDF — machining ±0.03 mm / ±0.01°, flange assembly ±0.1 mm

robot:
  kinematics:
    convention: urdf
    file: arm6.urdf          # relative to this file
    base: base_link
    tip: tool0
  tool: {xyz: [0, 0, 80], units: {length: mm}}   # tool point 80 mm beyond tool0

tolerances:
  default: {length: ±0.03 mm, angle: ±0.01 deg}
  transforms:
    base: {da: ±0.1 mm, db: ±0.1 mm, dc: ±0.1 mm}
    tool: {da: ±0.1 mm, db: ±0.1 mm, dc: ±0.1 mm, dalpha: ±0.03 deg, dbeta: ±0.03 deg}

workspace:
  poses: 256
  sampling: sobol

spec:
  accuracy: 0.8 mm
  metric: max
  yield: 0.9973

analysis:
  samples: 10000
  seed: 3
