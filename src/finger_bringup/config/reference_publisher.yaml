/**/reference_publisher:
  ros__parameters:
    use_sim_time: true
    trajectory: test          # test | a YAML/JSON mapping, e.g. "{kind: sine, amplitude: 0.3, ...}" | "{kind: csv, path: ...}"
    preview_steps: 1          # points after the current one (the LSTM needs theta_r(t + dt))
    dt: 0.05                  # [s], the simulator's solver.dt
