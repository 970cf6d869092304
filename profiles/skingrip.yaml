# SkinGrip: two tendon-driven soft fingers, 8 capacitive electrodes (paper Fig. 2c, Section III-B).
name: skingrip
effector: skingrip

electrodes:                       # numbering and roles as in the paper's Fig. 2(c)
  - {index: 1, name: left_top, role: finger}
  - {index: 2, name: left_middle, role: finger}
  - {index: 3, name: left_bottom, role: finger}
  - {index: 4, name: right_top, role: finger}
  - {index: 5, name: right_middle, role: finger}
  - {index: 6, name: right_bottom, role: finger}
  - {index: 7, name: left_inner, role: inner}     # C_th^{s2}: contact along the approach axis
  - {index: 8, name: right_inner, role: inner}    # C_th^{s3}: with 7, the roll gamma

capacitance:
  board: arduino-nano             # CapacitiveSensor, 5 MOhm send resistor
  port: /dev/ttyUSB0
  baud: 115200
  line_format: skingrip-v1
  rate_hz: 10

motors:
  model: XM430-W350-T
  model_number: 1020
  port: /dev/ttyUSB1              # U2D2
  baud: 57600
  protocol: 2.0
  ids: {left: 1, right: 2}
  operating_mode: current_based_position   # position control with a current ceiling
  spool_radius_m: 0.01            # tendon displacement = theta x spool radius
  open_position: 2048             # motor units with the fingers open (theta = 0)
  close_direction: {left: 1, right: -1}   # mirrored motors: right pulls its tendon going negative
  theta_max_rad: 9.0              # tendon limit: 90 mm of tendon
  current_limit_ma: 900
  profile_velocity: 200

control:
  rate_hz: 10                     # capacitance arrives at 10 Hz
  window: 5                       # mean of C_{t-4:t}
  step_m: 0.003                   # Delta_s = 3 mm per tick during Approach
  eta_s: 0.01                     # Closure ends once ||e_s|| < eta_s
  approach_max_m: 0.12             # give up (safe stop) after lowering this far without contact
  closure_max_s: 30
  # Eq. (1) moves each finger's goal at most 0.2 rad (2 mm of tendon) per tick. It acts on the
  # mean of the last 5 readings, about 0.2 s late at 10 Hz: unlimited, its first closure steps
  # (0.5 rad a tick) had the fingers a whole radian past full contact before the mean said so,
  # and tight thresholds then ended trials at the motors' 900 mA current limit.
  theta_step_max_rad: 0.2
  gains:
    # K_p^theta (2x6): theta_t = theta_{t-1} + K_p^theta e_s, e_s = C_th^{s1} - C_norm(1..6).
    # Positive: too little contact (e_s > 0) pulls the tendon, closing that finger.
    # Left motor serves electrodes 1-3, right motor 4-6.
    K_theta:
      - [0.2, 0.2, 0.2, 0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0, 0.2, 0.2, 0.2]
    # K_p^s (2x2 diagonal): [z, gamma]_t = [z, gamma]_{t-1} + K_p^s [z_s, gamma_s].
    # z_s = C_norm7 - C_th^{s2} (> 0 when the tool presses too hard); z grows away from the limb,
    # so a positive gain backs off when electrode 7 reads above its threshold.
    # gamma_s = (C_norm7 - C_th^{s2}) - (C_norm8 - C_th^{s3}); gamma > 0 lifts the right side
    # (electrode 8) off the skin, so the roll gain is negative.
    K_s:
      - [0.004, 0.0]
      - [0.0, -0.1]

washcloth:                        # the simulator's washcloth (skingrip_cli/sim/washcloth.py; README "Simulated cleaning")
  drape_m: 0.05                    # cloth dragged on the skin past the contact's two edges
  drape_strength: 0.8              # its wiping strength there, share of the tool's contact strength
  capacity_cm2: 2000              # cream load (cm2 at full cover) that halves what the cloth still takes up

safety:
  tight_contact_norm: 1.05        # normalized reading that counts as pressing into the skin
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
  finger_step_rad: 0.1            # +/- tighten/loosen both fingers by 0.1 rad (1 mm of tendon)
  close_step_rad: 0.1             # tight contact: close 0.1 rad per tick until capacitance stops rising
  plateau_fraction: 0.01          # "stopped rising": < 1% of the rise over the last plateau_ticks ticks
  plateau_ticks: 5
  current_stop_fraction: 0.75     # stop closing/tightening at 75% of current_limit_ma
  hold_samples: 10                # hold tight contact 10 samples, then open
