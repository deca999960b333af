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
    # the physical finger (docs/simulator.md): quadratic triangles on about 8 000 nodes, wall
    # contact, SDIRK2 with error-controlled substeps, p_max 10 kPa, run by its shipped reduced model
    mesh_order: 2
    mesh_nodes: 8000
    rom_file: auto            # auto: the shipped reduced model when one fits these settings; "": the full model
    material:
      law: neo_hookean
      young: 550000.0
      poisson: 0.45
    contact:
      enabled: true
    solver:
      dt: 0.05
      scheme: sdirk2
      substeps: 2             # the first period's substeps with error control; every period's with tolerance 0
      tolerance: 0.001        # [rad] > 0: error-controlled substeps (docs/simulator.md, "Time stepping"); 0: fixed
      mode: newton
    limits:
      p_max: 10000.0
