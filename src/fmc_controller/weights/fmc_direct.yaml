schema: fmc_weights/1
memory_units: 4
weights:
- -4.758527183093879
- 0.551732192794661
- 0.5074797345205823
- -0.6642385954304224
- -0.1890202702984116
bias: -0.0015223595296707491
activation: tanh
scale: 8000.0
offset: 0.0
dt: 0.05
p_max: 10000.0
provenance:
  algorithm: CMA-ES (cma 4.6.0) on the validation objective, from the tuned PI
  validation_excess_deg: 0.6265452455301257
  start_validation_excess_deg: 0.6628453020727496
  validation_seeds:
  - 1000
  - 1001
  - 1002
  - 1003
  - 1004
  - 1005
  evaluations: 64
  training_samples: 153600
  wall_time_s: 2525.83
  seed: 0
  sigma0: 0.2
  date: '2026-12-18'
manifest:
  content: c23d55338c746c3134b15492e9f8f6711664b04022c9ad4969abead4ef287be0
  files: {}
