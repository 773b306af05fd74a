# A URDF robot (the test fixture arm7.urdf): aliases of the child links name
# the transforms, and joint names come from the file.
schema_version: 1
name: arm7 from URDF
robot:
  kinematics: {convention: urdf, file: urdf/arm7.urdf, base: arm7_link0, tip: arm7_hand_tcp}
  tool: {xyz: [0, 0, 10], units: {length: mm}}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg}
  transforms:
    arm7_link2: {dalpha: ±30 arcsec}
workspace:
  limits: {arm7_joint1: [-90 deg, 90 deg]}
spec:
  accuracy: 0.5 mm
