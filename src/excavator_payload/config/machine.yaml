# The default machine: the contract's example (generic-14t), a plausible 14 t backhoe.
# ROS 2 parameter file (contract section 3); every node and offline tool reads this tree.
# SI units: lengths and diameters in m, points [x, z] in the named link's frame, angles in rad.
#
# Two numbers differ from the contract's example, so that the working range is sane
# (checked by test/test_cylinders.py over a grid of the limits below):
#   cylinders.boom.base   [0.20, -0.85] -> [0.20, -0.80]: the boom cylinder needed a
#                         stroke ratio lmax/lmin of 1.83 over the boom range; now 1.77.
#   linkage.rocker_pivot  [2.15, 0.12] -> [2.15, 0.08]: the bucket cylinder's lever arm
#                         fell to 0.094 m/rad at full curl (θ4 = -140°); now >= 0.105 m/rad
#                         over the whole range, and the rocker keeps farther from its toggle.
/**:
  ros__parameters:
    machine:
      name: generic-14t
      gravity: 9.80665
      slew_offset: 0.15                       # boom foot pin is this far ahead of the slew axis [m]
      boom:   {length: 4.60}                  # a2
      stick:  {length: 2.50}                  # a3
      bucket: {length: 1.40, mass_empty: 750.0}   # a4; mass of bucket + coupler, known
      pressure_scale: 1.0                     # raw pressure x this = Pa (1.0e5 for bar)
      cylinders:
        boom:   {base_link: cabin, base: [0.20, -0.80], rod_link: boom,   rod_end: [2.35, -0.30], bore: 0.115, rod: 0.080}
        stick:  {base_link: boom,  base: [2.35, 0.55],  rod_link: stick,  rod_end: [-0.60, 0.10], bore: 0.120, rod: 0.085}
        bucket: {base_link: stick, base: [0.25, 0.40],  rod_link: rocker, rod_end: [0.55, 0.0],  bore: 0.100, rod: 0.070}
      linkage:                                # the bucket cylinder drives a four-bar
        rocker_pivot: [2.15, 0.08]            # point of the stick frame
        rocker_length: 0.55
        link_length: 0.60
        bucket_pin: [-0.07, 0.40]             # the link's pin, a point of the bucket frame
        branch: -1                            # sign of (M - P) x (L - M)
      imus:
        cabin:  {link: cabin,  mount_angle: 0.0}
        boom:   {link: boom,   mount_angle: 0.0}
        stick:  {link: stick,  mount_angle: 0.0}
        bucket: {link: rocker, mount_angle: 0.0}  # or link: bucket
      limits:                                 # working ranges of θ2, θ3, θ4 [rad] (optional; these are the defaults)
        boom:   [-0.785398, 0.959931]         # -45° .. 55°
        stick:  [-2.705260, -0.610865]        # -155° .. -35°
        bucket: [-2.443461, 0.610865]         # -140° .. 35°
