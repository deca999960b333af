schema: fmc_weights/1
memory_units: 4
weights:
- -8.403313192025
- 0.8580896693761335
- 0.3211079819768962
- 0.5000337756358284
- 0.7513784661093987
bias: 0.0014501471333086614
activation: tanh
scale: 20000.0
offset: 0.0
dt: 0.05
p_max: 25000.0
provenance:
  algorithm: CMA-ES (cma 4.6.0) on the validation objective, from the tuned PI
  validation_deg: 1.8435235912524575
  start_validation_deg: 1.92856469229343
  validation_seeds:
  - 1000
  - 1001
  - 1002
  - 1003
  - 1004
  - 1005
  evaluations: 160
  training_samples: 384000
  wall_time_s: 387.8
  seed: 0
  sigma0: 0.2
  date: '2026-12-15'
