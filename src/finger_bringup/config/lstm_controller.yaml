# The LSTM inverse-model controller; mode is set per run (open_loop | closed_loop).
# Without model it loads the package's shipped default model (see its model.json provenance).
/**:  # any LSTM node, whatever its name
  ros__parameters:
    use_sim_time: true
    mode: closed_loop
