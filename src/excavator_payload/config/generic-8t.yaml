# A midi excavator for the benchmark: the default machine's geometry scaled by 0.72
# (8 t class, ~0.3 m3 bucket, bucketfuls ~550 kg), bores 0.85x, pressures in bar, the
# bucket IMU on the rocker and IMUs mounted at an angle to their links.
/**:
  ros__parameters:
    machine:
      name: generic-8t
      gravity: 9.80665
      slew_offset: 0.12
      boom:   {length: 3.312}
      stick:  {length: 1.8}
      bucket: {length: 1.008, mass_empty: 260.0}
      pressure_scale: 1.0e5
      cylinders:
        boom:   {base_link: cabin, base: [0.144, -0.576], rod_link: boom,   rod_end: [1.692, -0.216], bore: 0.098, rod: 0.068}
        stick:  {base_link: boom,  base: [1.692, 0.396],  rod_link: stick,  rod_end: [-0.432, 0.072], bore: 0.102, rod: 0.072}
        bucket: {base_link: stick, base: [0.18, 0.288],  rod_link: rocker, rod_end: [0.396, 0.0],  bore: 0.085, rod: 0.06}
      linkage:
        rocker_pivot: [1.548, 0.058]
        rocker_length: 0.396
        link_length: 0.432
        bucket_pin: [-0.05, 0.288]
        branch: -1
      imus:
        cabin:  {link: cabin,  mount_angle: 0.0}
        boom:   {link: boom,   mount_angle: 0.10}
        stick:  {link: stick,  mount_angle: -0.05}
        bucket: {link: rocker, mount_angle: 0.30}
