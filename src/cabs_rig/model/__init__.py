"""The physics of the C-ABS rig, one module per subsystem, pure functions, SI units.

Every function here is compiled with numba (``njit``) so that the same code serves a
single stop in the real-time loop (plain floats, well under a microsecond a call) and a
batch of parameter sets integrated in compiled loops. Nothing here touches CAN, files or
clocks. The split follows the rig's physical boundary:

- rig side (:mod:`.rig`): wheel, tyre contact (the road motor emulates it), brakes 1 and 2,
  gearbox and CBD, e-ABS modulator, hydraulics, lining temperature;
- host side (:mod:`.vehicle`): the vehicle as a flywheel, stepped from the tyre force.

Only the tyre force (rig to host, mean over a step) and the vehicle speed (host to rig)
couple the two, beside the lever force and the road.
"""
