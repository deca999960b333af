# The settings of the full model that p2_8k_contact_sdirk2x2.npz reduces (finger_sim.rom refuses any
# other): quadratic triangles on about 8 000 nodes (within 3 % of the converged static angle with
# contact, docs/simulator.md), wall contact, SDIRK2 with two substeps per 0.05 s, p_max 10 kPa.
# Built with:
#   finger_rom --out p2_8k_contact_sdirk2x2.npz --set mesh_order=2 --set mesh_nodes=8000 \
#     --set contact.enabled=true --set solver.scheme=sdirk2 --set solver.substeps=2 --set limits.p_max=10000.0
# (1 470 s here); run it with these settings plus rom_file pointing at the .npz.
mesh_order: 2
mesh_nodes: 8000
contact:
  enabled: true
solver:
  scheme: sdirk2
  substeps: 2
limits:
  p_max: 10000.0
