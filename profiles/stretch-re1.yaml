# Hello Robot Stretch RE1: base translation along the limb (y), lift (z), arm (x), wrist (alpha, gamma).
name: stretch-re1
model: stretch-re1
base_speed_max_m_s: 0.1           # stretch_body caps translate_by at 0.1 m/s unless stowed
lift_m: {min: 0.2, max: 1.1}
arm_m: {min: 0.0, max: 0.52}
wrist_roll_rad: {min: -1.2, max: 1.2}
wrist_yaw_rad: {min: -1.5, max: 1.5}
beta_rad: {min: -1.2, max: 1.2}   # rotation of the tool around the limb (+-60 deg used)
lift_speed_m_s: 0.05
arm_speed_m_s: 0.05
