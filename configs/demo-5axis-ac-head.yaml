# Five-axis head-head (fork head) machine: C turns the head about Z, A tilts the spindle
# about X in the fork; the part stands still and X Y Z move the head (bridge / gantry mills;
# LinuxCNC's 5axiskins is the B-C variant). Tool axis O = Rz(C) Rx(A) e_z; docs/kinematics.md.
# DEMONSTRATION machine: the geometry is made up and the servo loops, limits and contour
# limits are copied from configs/thesis-5axis-ac.yaml (Okuda-Nesbit 2019, tables 4.1-4.3),
# A's loop on the tilt axis and C's on the spin axis. It is not a real machine: use it to try
# the kinematics, not to post for a shop floor.
# Units: linear axes mm, mm/s, mm/s^2, mm/s^3; rotary axes rad, rad/s, rad/s^2, rad/s^3.
name: demo-5axis-ac-head
description: DEMONSTRATION head-head A-C machine (thesis servo loops)
kinematics:
  type: ac-head
  rot_point_mm: [0, 0, 0]   # the pivot (where A and C meet) relative to the spindle nose
  tool_length_mm: 120       # pivot to tooltip along the tool: the lever the head swings
  # axis_offset_mm: [0, 0, 0]  # offset of the A axis from the C axis (none on this head)
servo_period_s: 1.0e-4    # 10 kHz, as the thesis machine
axes:
  X:
    plant: {Ka: 6.57, Kt: 0.48, rg: 1.59, J: 7.00e-3, B: 2.36e-2}   # A/V, Nm/A, mm/rad, kg m^2, kg m^2/s
    pid: {Kp: 10, Ki: 50, Kd: 0.3}
    limits: {vmax: 250, amax: 2500, jmax: 50000}                      # mm/s, mm/s^2, mm/s^3
  Y:
    plant: {Ka: 6.23, Kt: 0.48, rg: 1.59, J: 8.19e-3, B: 4.30e-2}
    pid: {Kp: 12.344, Ki: 61.718, Kd: 0.3670}
    limits: {vmax: 250, amax: 2500, jmax: 50000}
  Z:
    plant: {Ka: 6.48, Kt: 0.48, rg: 1.27, J: 7.67e-3, B: 3.23e-2}
    pid: {Kp: 13.880, Ki: 69.4, Kd: 0.4147}
    limits: {vmax: 250, amax: 2500, jmax: 50000}
  A:                       # the thesis's A loop
    plant: {Ka: 1.27, Kt: 0.33, rg: 5.60e-3, J: 8.11e-5, B: 1.10e-3}
    pid: {Kp: 245.55, Ki: 1227.7, Kd: 7.0147}
    limits: {vmax: 3, amax: 35, jmax: 450}                            # rad/s, rad/s^2, rad/s^3
    travel_deg: [-110, 110]
  C:                       # the thesis's C loop
    plant: {Ka: 1.27, Kt: 0.33, rg: 1.11e-2, J: 2.21e-4, B: 2.90e-3}
    pid: {Kp: 335.03, Ki: 1675.1, Kd: 9.5925}
    limits: {vmax: 3, amax: 35, jmax: 450}
tangential: {vmax: 50, amax: 2500, jmax: 50000}                       # Table 4.3b, tooltip, mm based
contour:
  position_mm: 0.020      # Table 4.3c: 20 um
  orientation_rad: 1.0e-3 # Table 4.3c
