# `finger run` default: the finger tracking the test trajectory with the PI, lockstep over DDS.
run:
  name: pi_test
  namespace: /finger
  ends_with: finger_sim
nodes:
  - name: finger_sim
    package: finger_sim
    executable: finger_sim
    parameters:
      - finger_sim.yaml
      - {max_steps: 400}
  - name: reference_publisher
    package: finger_sim
    executable: reference_publisher
    parameters:
      - reference_publisher.yaml
  - name: pi_controller
    package: fmc_controller
    executable: pi_controller
    parameters:
      - pi_controller.yaml
