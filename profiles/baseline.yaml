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

washcloth:                        # the simulator's washcloth (skingrip_cli/sim/washcloth.py; README "Simulated cleaning")
  drape_m: 0.13                    # cloth dragged on the skin past the contact's two edges; 0.13 puts the leg's bottom at the paper's (README)
  drape_strength: 0.52              # its wiping strength there, share of the tool's contact strength
  capacity_cm2: 2000              # cream load (cm2 at full cover) that halves what the cloth still takes up

safety:
  tight_contact_norm: 1.05
  tight_contact_max_s: 1.5
  stale_ticks: 3
  backoff_m: 0.08
  max_press_m: 0.015              # never deeper than this below where the approach touched the skin

calibration:                      # skingrip calibrate: refusals and the operator's step sizes
  open_air_samples: 30            # C_min and noise from 3 s in open air at 10 Hz
  noise_max_counts: 8             # open-air SD (spikes left out) above this: the electrode is noisy
  drift_max_counts: 6             # open-air change over the window (slope x duration) above this: drifting
  dead_sd_counts: 0.05            # a flat line (SD at or below this) is no signal: dead electrode
  floor_counts: 5                 # open-air mean at or below this is no signal: dead electrode
  spike_sigma: 8                  # samples this many robust SDs from the median are spikes, not noise
  spikes_max_fraction: 0.1        # more spikes than this share of the samples: noisy
  margin_sigma: 20                # C_max must exceed C_min by this many noise SDs
  threshold_sigma: 3              # a threshold must sit this many noise SDs inside (C_min, C_max)
  jog_z_m: 0.001                  # up/down arrows move the tool 1 mm (PgUp/PgDn 5 mm)
  jog_x_m: 0.005                  # left/right arrows slide the tool 5 mm across the limb
  rock_max_m: 0.03                # at most 3 cm from the centre
