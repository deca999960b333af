schema: fmc_weights/1
memory_units: 4
weights:
- -4.708295452010255
- 0.888491090789924
- 0.8937502502495492
- -0.3653824976532682
- -0.17763275069526277
bias: 0.0
activation: tanh
scale: 8000.0
offset: 0.0
dt: 0.05
p_max: 10000.0
provenance:
  algorithm: L-BFGS-B (scipy) on the closed loop's exact gradient through the plant
    (mean e^2 + chatter), scored by the validation objective, from the tuned PI
  validation_excess_deg: 0.4784799173235169
  start_validation_excess_deg: 0.4910378493507848
  validation_seeds:
  - 1000
  - 1001
  - 1002
  - 1003
  - 1004
  - 1005
  evaluations: 49
  training_samples: 122400
  wall_time_s: 2237.11
  seed: 0
  sigma0: 0.2
  date: '2026-12-24'
manifest:
  content: 6b771fac3c4fa8cf0367d9d50454cf287994225be9f9931806028a42cd0fb75e
  files: {}
