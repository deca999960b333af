# The settings of the full model that p2_8k_contact_sdirk2x2.npz reduces (finger_sim.rom refuses any
# other): quadratic triangles on about 8 000 nodes (within 3 % of the converged static angle with
# contact, docs/simulator.md), wall contact (the barrier per unit wall length, d-hat 0.02 mm),
# SDIRK2 (error-controlled, two substeps the first period), p_max 10 kPa.
# Built with:
#   finger_rom --out p2_8k_contact_sdirk2x2.npz --set mesh_order=2 --set mesh_nodes=8000 \
#     --set contact.enabled=true --set solver.scheme=sdirk2 --set solver.substeps=2 --set limits.p_max=10000.0 \
#     --tolerance 3e-4 --fitted-snapshots 400
# (2026-12-24, AMD EPYC: the snapshots 1 485 s of one core, collected in two processes; the basis and
# 476 cubature points 105 s; the defaults, 1e-3 and 200, gave 304 points and 0.73 deg mean off the
# full model on the PI's commands against 0.11 deg: docs/simulator.md); run it with these settings
# plus rom_file pointing at the .npz.
mesh_order: 2
mesh_nodes: 8000
contact:
  enabled: true
solver:
  scheme: sdirk2
  substeps: 2
limits:
  p_max: 10000.0
