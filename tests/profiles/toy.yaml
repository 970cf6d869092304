# A toy third end effector for tests/test_toy_effector.py: a rigid flat tool with two electrodes
# side by side across the limb, held at a set pressure by one proportional gain.
name: toy
effector: toy

electrodes:
  - {index: 1, name: left, role: grid}
  - {index: 2, name: right, role: grid}

capacitance:
  board: teensy-lc
  port: /dev/ttyACM0
  baud: 115200
  line_format: skingrip-v1
  rate_hz: 10

control:
  rate_hz: 10
  window: 5
  step_m: 0.003                   # approach step per tick
  approach_max_m: 0.12
  gains:
    K_z: 0.002                    # m per unit of normalized error: above the threshold the tool rises

safety:
  backoff_m: 0.08
  max_press_m: 0.015
