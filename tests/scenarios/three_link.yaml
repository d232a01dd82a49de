# The three-link chain of tests/models/three_link.xml under computed-torque PD with its
# own MuJoCo nominal model: an arm other than the paper's, end to end.
name: three_link_pd
duration: 2.0
timestep: 0.001
plant:
  model: ../models/three_link.xml
reference:
  kind: sinusoid
  amplitude: [0.5, 0.4, 0.3]
  frequency: 0.5
controller:
  kind: pd
  kp: [400.0, 400.0, 400.0]
  kd: 40.0
  model:
    kind: mujoco
faults:
  - {kind: gain, joint: joint3, value: 0.5, start: 1.0}
