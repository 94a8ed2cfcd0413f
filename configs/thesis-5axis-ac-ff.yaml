# DEMONSTRATION machine, not a real one: the thesis's five-axis A-C table machine
# (configs/thesis-5axis-ac.yaml: Okuda-Nesbit 2019, tables 4.1-4.3, same plant, PID gains and
# limits) with velocity feed-forward added to every loop, u = PID(e) + Kvff r'. The thesis
# machine ran without feed-forward; the gains below are B/K of each axis (K = Ka Kt rg) rounded
# down to three digits, where velocity feed-forward cancels the friction term of the tracking
# error (K2 = (B - K Kvff) / (K Ki) -> 0; see docs/feedforward.md). On a real machine tune
# Kvff (LinuxCNC's FF1) on the machine and identify the loop again (feedopt identify).
name: thesis-5axis-ac-ff
description: Okuda-Nesbit 2019 five-axis A-C table machine with velocity feed-forward (demonstration)
kinematics:
  type: ac-table          # A tilts the table about X, C turns on the tilted table (MODEL.md section 2)
  L_ac_z: 0.0             # mm, C-table surface to A axis; the thesis gives no value
  L_tya_z: 0.0            # mm, A axis to the X-Y table surface; the thesis gives no value
  # tilt_branch: auto     # (default) A's sign is chosen per segment and switched where the tool
  #                       # axis passes exactly through vertical, so C stays continuous there;
  #                       # positive / negative would fix it (C then turns 180 deg at such a
  #                       # crossing, slowly)
servo_period_s: 1.0e-4    # 10 kHz
axes:
  X:
    plant: {Ka: 6.57, Kt: 0.48, rg: 1.59, J: 7.00e-3, B: 2.36e-2}   # A/V, Nm/A, mm/rad, kg m^2, kg m^2/s
    pid: {Kp: 10, Ki: 50, Kd: 0.3, Kvff: 0.00470}   # Kvff: B/K = 0.0047066
    limits: {vmax: 250, amax: 2500, jmax: 50000}                      # mm/s, mm/s^2, mm/s^3
  Y:
    plant: {Ka: 6.23, Kt: 0.48, rg: 1.59, J: 8.19e-3, B: 4.30e-2}
    pid: {Kp: 12.344, Ki: 61.718, Kd: 0.3670, Kvff: 0.00900}   # Kvff: B/K = 0.0090436
    limits: {vmax: 250, amax: 2500, jmax: 50000}
  Z:
    plant: {Ka: 6.48, Kt: 0.48, rg: 1.27, J: 7.67e-3, B: 3.23e-2}
    pid: {Kp: 13.880, Ki: 69.4, Kd: 0.4147, Kvff: 0.00815}   # Kvff: B/K = 0.0081768
    limits: {vmax: 250, amax: 2500, jmax: 50000}
  A:
    plant: {Ka: 1.27, Kt: 0.33, rg: 5.60e-3, J: 8.11e-5, B: 1.10e-3}
    pid: {Kp: 245.55, Ki: 1227.7, Kd: 7.0147, Kvff: 0.468}   # Kvff: B/K = 0.46869
    limits: {vmax: 3, amax: 35, jmax: 450}                            # rad/s, rad/s^2, rad/s^3
    # travel_deg: not given (the thesis gives none), so A may tilt either way and both branches
    # are allowed; e.g. travel_deg: [0, 120] would forbid negative A, and a tool axis passing
    # through vertical would then need a slow 180 deg turn of C instead of A changing sign.
  C:
    plant: {Ka: 1.27, Kt: 0.33, rg: 1.11e-2, J: 2.21e-4, B: 2.90e-3}
    pid: {Kp: 335.03, Ki: 1675.1, Kd: 9.5925, Kvff: 0.623}   # Kvff: B/K = 0.62339
    limits: {vmax: 3, amax: 35, jmax: 450}
tangential: {vmax: 50, amax: 2500, jmax: 50000}                       # Table 4.3b, tooltip, mm based
contour:
  position_mm: 0.020      # Table 4.3c: 20 um
  orientation_rad: 1.0e-3 # Table 4.3c
