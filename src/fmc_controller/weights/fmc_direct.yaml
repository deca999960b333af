schema: fmc_weights/1
memory_units: 4
weights:
- -10.110630752848158
- 1.5477413046863107
- 1.1962989323522935
- 0.9429254287902837
- 0.4827328154850079
bias: 0.00022221669572238483
activation: tanh
scale: 20000.0
offset: 0.0
dt: 0.05
p_max: 25000.0
provenance:
  algorithm: CMA-ES (cma 4.6.0) on the validation objective, from the tuned PI
  validation_excess_deg: 0.5262324373282221
  start_validation_excess_deg: 0.6298686450783787
  validation_seeds:
  - 1000
  - 1001
  - 1002
  - 1003
  - 1004
  - 1005
  evaluations: 160
  training_samples: 384000
  wall_time_s: 785.0
  seed: 0
  sigma0: 0.2
  date: '2026-12-15'
