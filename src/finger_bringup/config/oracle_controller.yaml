# The feasibility oracle (finger_sim's oracle_controller): the model-based floor of every table.
# `plant` is the simulator's params file whose plant it models, or a plant's name (physical or
# linear; '' = the default plant, which is config/finger_sim.yaml); `finger run --controller oracle
# --controller-file SIM.yaml` sets the file, `finger run --plant linear` the name.
/**:
  ros__parameters:
    use_sim_time: true
    plant: ""
