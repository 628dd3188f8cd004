# A second machine for the benchmark: a plausible 20 t backhoe, the default machine's
# geometry scaled by 1.18, with larger bores, pressures in bar, the bucket IMU on the
# bucket itself (not the rocker) and IMUs mounted at an angle to their links.
/**:
  ros__parameters:
    machine:
      name: generic-20t
      gravity: 9.80665
      slew_offset: 0.20
      boom:   {length: 5.43}
      stick:  {length: 2.95}
      bucket: {length: 1.65, mass_empty: 1000.0}
      pressure_scale: 1.0e5                   # the pressure array is in bar
      cylinders:
        boom:   {base_link: cabin, base: [0.236, -0.944], rod_link: boom,   rod_end: [2.773, -0.354], bore: 0.140, rod: 0.095}
        stick:  {base_link: boom,  base: [2.773, 0.649],  rod_link: stick,  rod_end: [-0.708, 0.118], bore: 0.145, rod: 0.100}
        bucket: {base_link: stick, base: [0.295, 0.472],  rod_link: rocker, rod_end: [0.649, 0.0],    bore: 0.125, rod: 0.085}
      linkage:
        rocker_pivot: [2.537, 0.094]
        rocker_length: 0.649
        link_length: 0.708
        bucket_pin: [-0.083, 0.472]
        branch: -1
      imus:
        cabin:  {link: cabin,  mount_angle: 0.02}
        boom:   {link: boom,   mount_angle: 0.35}
        stick:  {link: stick,  mount_angle: -0.15}
        bucket: {link: bucket, mount_angle: 1.2}
