schema: fmc_weights/1
memory_units: 4
weights:
- -4.758527183093879
- 0.551732192794661
- 0.5074797345205823
- -0.6642385954304224
- -0.1890202702984116
bias: 0.0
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
  converted: '2026-12-23: bias -0.0015223595296707491 set to 0 (the paper''s FMC has
    none; a bias in an increment law is a constant ramp of the pressure); weights
    as trained'
manifest:
  content: 2fc47dbbedc7c0bfccd51a7334b1a91f47ea7992f363b4b5002cd448c3019db2
  files: {}
