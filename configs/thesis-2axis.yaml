# Two-axis (X-Y) configuration of Okuda-Nesbit (2019), chapter 3: Fadal 2216 VMC,
# PID with friction compensation on a dSPACE 1103 at 1 kHz.
# Sources: Table 3.1 (plant), Table 3.2 (PID gains), Table 3.3a-b (limits).
# Units: mm, mm/s, mm/s^2, mm/s^3. Planar machine: the toolpath must keep Z constant.
name: thesis-2axis
description: Okuda-Nesbit 2019 two-axis X-Y configuration (tables 3.1-3.3)
kinematics: xy
servo_period_s: 1.0e-3    # 1 kHz
axes:
  X:
    plant: {Ka: 6.57, Kt: 0.48, rg: 1.59, J: 7.00e-3, B: 2.36e-2}   # A/V, Nm/A, mm/rad, kg m^2, kg m^2/s
    pid: {Kp: 25, Ki: 50, Kd: 0.3}
    limits: {vmax: 250, amax: 2500, jmax: 50000}
  Y:
    plant: {Ka: 6.23, Kt: 0.48, rg: 1.59, J: 8.19e-3, B: 4.30e-2}
    pid: {Kp: 30.8592, Ki: 61.718, Kd: 0.3670}
    limits: {vmax: 250, amax: 2500, jmax: 50000}
tangential: {vmax: 50, amax: 2500, jmax: 50000}                       # Table 3.3b
contour:
  position_mm: 0.020      # Table 3.3b: 20 um
  model: two-axis         # section 3.3: Dong's steady-circle model R (1 - |G(j f/R)|)
