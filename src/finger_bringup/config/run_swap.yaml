# README "Swap a controller": two controllers answer every state, each on its own output topic; the
# simulator's input is remapped to the LSTM's (closed loop), the PI answers beside it unheard.
# `finger run --spec src/finger_bringup/config/run_swap.yaml`; remap finger_sim to pressure_cmd to hear the PI.
run:
  name: swap
  namespace: /finger
  ends_with: finger_sim
nodes:
  - name: pi_controller
    package: fmc_controller
    executable: pi_controller
    parameters: [pi_controller.yaml]
  - name: lstm_controller
    package: lstm_controller
    executable: lstm_controller
    parameters: [lstm_controller.yaml, {mode: closed_loop}]
    remappings: {pressure_cmd: lstm/pressure_cmd}
  - name: reference_publisher
    package: finger_sim
    executable: reference_publisher
    parameters: [reference_publisher.yaml]
  - name: finger_sim
    package: finger_sim
    executable: finger_sim
    parameters: [finger_sim.yaml, {max_steps: 400, start_after_subscribers: 3}]  # both controllers and the recorder
    remappings: {pressure_cmd: lstm/pressure_cmd}
