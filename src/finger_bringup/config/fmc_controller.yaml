# The finite memory controller node: its weights come from a file (schema fmc_weights/1).
# Without weights_file it loads the package's shipped default (see its provenance).
/**:  # any FMC node, whatever its name
  ros__parameters:
    use_sim_time: true
