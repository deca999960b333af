schema: fmc_weights/1
memory_units: 4
weights:
- -170000.0
- 10000.0
- 0.0
- 0.0
- 0.0
bias: 0.0
activation: linear
scale: 1.0
offset: 0.0
dt: 0.05
p_max: 25000.0
provenance:
  algorithm: none (not trained)
  note: 'the tuned PI (scripts/tune_pi.py: kp 1e4 Pa/rad, ki 3.2e6 Pa/(rad s)) written
    as a linear FMC with k = 4 memory units: w = [-(kp + ki dt), kp, 0, 0, 0]; a placeholder
    until the trainer''s FMC-DDPG replaces it'
  seed: null
  training_samples: 0
  episodes: 0
  date: '2026-12-12'
  config:
    kp: 10000.0
    ki: 3200000.0
    dt: 0.05
