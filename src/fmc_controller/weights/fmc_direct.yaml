schema: fmc_weights/1
memory_units: 4
weights:
- -4.771453381685415
- -0.008781827540061973
- 0.14449247388967124
- -0.44315894360433117
- -0.5078285270394864
bias: 0.0
activation: tanh
scale: 8000.0
offset: 0.0
dt: 0.05
p_max: 10000.0
provenance:
  algorithm: L-BFGS-B (scipy) on the closed loop's exact gradient through the plant
    (the validation objective itself), scored by the validation objective, from the
    tuned PI
  validation_excess_deg: 0.40392566006889685
  start_validation_excess_deg: 0.4910378493507848
  validation_seeds:
  - 1000
  - 1001
  - 1002
  - 1003
  - 1004
  - 1005
  evaluations: 35
  training_samples: 88800
  wall_time_s: 1302.84
  seed: 0
  sigma0: 0.2
  date: '2026-12-25'
manifest:
  content: c0dfaebdd8a2a3a1c49353e478db9bae699ca442f32c8781110c03de9f38749b
  files: {}
