# Baseline rigid flat tool: 2x3 grid of capacitive electrodes on a Teensy LC (paper Fig. 2g).
name: baseline
effector: baseline

electrodes:                       # numbering as in the paper's Fig. 2(g): rows 1-3 (left), 4-6 (right)
  - {index: 1, name: left_top, role: grid}
  - {index: 2, name: left_middle, role: grid}
  - {index: 3, name: left_bottom, role: grid}
  - {index: 4, name: right_top, role: grid}
  - {index: 5, name: right_middle, role: grid}
  - {index: 6, name: right_bottom, role: grid}

capacitance:
  board: teensy-lc                # touchRead on the Teensy's touch pins
  port: /dev/ttyACM0
  baud: 115200
  line_format: skingrip-v1
  rate_hz: 10

control:
  rate_hz: 10
  window: 5
  step_m: 0.003                   # Delta_r = 3 mm per tick during Approach
  eta_s: 0.01                     # unused by the baseline (no Closure phase)
  approach_max_m: 0.12             # give up (safe stop) after lowering this far without contact
  closure_max_s: 30
  gains:
    # K_p^r (4x4 diagonal) on [x_r, z_r, alpha_r, gamma_r] (eq. 3-4); x, z in m; alpha, gamma in rad.
    # Signs follow the tool frame used by the simulator: see skingrip_cli/control/baseline.py.
    K_r:
      - [0.0005, 0.0, 0.0, 0.0]
      - [0.0, -0.0008, 0.0, 0.0]
      - [0.0, 0.0, 0.03, 0.0]
      - [0.0, 0.0, 0.0, 0.02]

safety:
  tight_contact_norm: 1.05
  tight_contact_max_s: 1.5
  stale_ticks: 3
  backoff_m: 0.08
  max_press_m: 0.015              # never deeper than this below where the approach touched the skin
