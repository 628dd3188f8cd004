# A large excavator for the benchmark: the default machine's geometry scaled by 1.42
# (36 t class, ~1.9 m3 bucket, bucketfuls ~3 t), bores 1.6x, twin boom cylinders (2 x 150/105 mm)
# written as one equivalent cylinder (x sqrt 2: 212/148 mm, contract section 3), pressures in Pa,
# the bucket IMU on the bucket itself and IMUs mounted at an angle to their links.
/**:
  ros__parameters:
    machine:
      name: generic-36t
      gravity: 9.80665
      slew_offset: 0.35
      boom:   {length: 6.532}
      stick:  {length: 3.55}
      bucket: {length: 1.988, mass_empty: 1650.0}
      pressure_scale: 1.0
      cylinders:
        boom:   {base_link: cabin, base: [0.284, -1.136], rod_link: boom,   rod_end: [3.337, -0.426], bore: 0.212, rod: 0.148}
        stick:  {base_link: boom,  base: [3.337, 0.781],  rod_link: stick,  rod_end: [-0.852, 0.142], bore: 0.192, rod: 0.136}
        bucket: {base_link: stick, base: [0.355, 0.568],  rod_link: rocker, rod_end: [0.781, 0.0],  bore: 0.16, rod: 0.112}
      linkage:
        rocker_pivot: [3.053, 0.114]
        rocker_length: 0.781
        link_length: 0.852
        bucket_pin: [-0.099, 0.568]
        branch: -1
      imus:
        cabin:  {link: cabin,  mount_angle: -0.02}
        boom:   {link: boom,   mount_angle: -0.20}
        stick:  {link: stick,  mount_angle: 0.25}
        bucket: {link: bucket, mount_angle: -0.60}
