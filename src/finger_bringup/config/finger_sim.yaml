# The simulator node. Every setting of finger_sim.FingerConfig is a parameter under the same
# dotted name (solver.dt, limits.p_max, ...); out-of-range values are refused at start-up with
# the parameter's name. Units: SI.
/**/finger_sim:
  ros__parameters:
    mode: lockstep            # lockstep | realtime
    lockstep_timeout: 1.0     # [s wall] before timeout_policy applies
    timeout_policy: hold      # hold | stop
    max_steps: 0              # 0: run until stopped
    mesh_every: 10            # publish the mesh Marker every N steps
    mesh_nodes: 500
    material:
      law: neo_hookean
      young: 550000.0
      poisson: 0.45
    solver:
      dt: 0.05
      substeps: 1
      mode: newton
    limits:
      p_max: 25000.0
