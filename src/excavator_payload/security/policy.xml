<?xml version="1.0" encoding="UTF-8"?>
<!--
  DDS-Security policy of excavator_payload: who may publish, subscribe, serve and call what.

  The one description of the suite's permissions. `python -m excavator_payload.security` and
  tools/make_keystore turn it into each enclave's permissions.xml; test/test_security.py checks it
  against the publishers, subscriptions and services the running executables really create.
  Written in sros2's policy format (schemas/policy.xsd), so `ros2 security create_permission`
  reads it too (in the root namespace).

  Names are ROS names, resolved as rcl resolves them: "/x" is absolute and stays where it is;
  "x" is relative to the profile's namespace; "~/x" is private to the profile's node. The
  profiles sit in "/"; a ROS namespace given when generating (make_keystore namespace option)
  is prepended to every profile's namespace, so relative and private names move with it.
  /rosout, /parameter_events, /clock and /diagnostics are absolute in ROS and in the suite.

  Every rclpy node publishes /rosout and /parameter_events and serves its six parameter
  services; nodes created with the type description service on (monitor, replay) serve
  ~/get_type_description too. The suite's own nodes switch it off. ros_discovery_info (the rmw's
  graph topic) is added to every grant by the generator, as sros2 does.

  An enclave is one identity: one process (started with the enclave ROS argument), however many
  nodes it holds; the pipeline's enclave therefore holds the three nodes' profiles.
-->
<policy version="0.2.0">
  <enclaves>

    <!-- four IMUs + pressures (+ /clock in sim time) in; joint angles and rates out -->
    <enclave path="/excavator_payload/sensor_ingest">
      <profiles>
        <profile ns="/" node="sensor_ingest">
          <topics subscribe="ALLOW">
            <topic>excavator/imu/cabin</topic>
            <topic>excavator/imu/boom</topic>
            <topic>excavator/imu/stick</topic>
            <topic>excavator/imu/bucket</topic>
            <topic>excavator/hydraulics/pressures</topic>
            <topic>/clock</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>excavator/payload/joint_states</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <!-- joint states + pressures in; joint torques out -->
    <enclave path="/excavator_payload/torque_computation">
      <profiles>
        <profile ns="/" node="torque_computation">
          <topics subscribe="ALLOW">
            <topic>excavator/hydraulics/pressures</topic>
            <topic>excavator/payload/joint_states</topic>
            <topic>/clock</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>excavator/payload/joint_torques</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <!-- joint torques in; the weights out; serves reset_truck.
         lift_report, truck_status and state (contract section 5) are allowed ahead of the code
         that publishes them. -->
    <enclave path="/excavator_payload/payload_estimator">
      <profiles>
        <profile ns="/" node="payload_estimator">
          <topics subscribe="ALLOW">
            <topic>excavator/payload/joint_torques</topic>
            <topic>/clock</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>excavator/payload/mass</topic>
            <topic>excavator/payload/lift</topic>
            <topic>excavator/payload/truck_total</topic>
            <topic>excavator/payload/lift_report</topic>
            <topic>excavator/payload/truck_status</topic>
            <topic>excavator/payload/state</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>excavator/payload/reset_truck</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <!-- payload_pipeline: the three nodes above in one process, so one identity with the three
         profiles: those of the enclaves above less what the nodes hand each other in process
         (the torque node and the estimator subscribe to nothing; their /clock is the
         ingest's); the test checks both against the running executables -->
    <enclave path="/excavator_payload/payload_pipeline">
      <profiles>
        <profile ns="/" node="sensor_ingest">
          <topics subscribe="ALLOW">
            <topic>excavator/imu/cabin</topic>
            <topic>excavator/imu/boom</topic>
            <topic>excavator/imu/stick</topic>
            <topic>excavator/imu/bucket</topic>
            <topic>excavator/hydraulics/pressures</topic>
            <topic>/clock</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>excavator/payload/joint_states</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
        <profile ns="/" node="torque_computation">
          <topics publish="ALLOW">
            <topic>excavator/payload/joint_torques</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
        <profile ns="/" node="payload_estimator">
          <topics publish="ALLOW">
            <topic>excavator/payload/mass</topic>
            <topic>excavator/payload/lift</topic>
            <topic>excavator/payload/truck_total</topic>
            <topic>excavator/payload/lift_report</topic>
            <topic>excavator/payload/truck_status</topic>
            <topic>excavator/payload/state</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>excavator/payload/reset_truck</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <!-- `excavator-payload monitor`: the operator's view. It reads the outputs and publishes
         nothing of the suite's, so its key lets a display see the weights without being able to
         forge or reset anything. -->
    <enclave path="/excavator_payload/monitor">
      <profiles>
        <profile ns="/" node="excavator_payload_monitor">
          <topics subscribe="ALLOW">
            <topic>excavator/payload/mass</topic>
            <topic>excavator/payload/lift</topic>
            <topic>excavator/payload/truck_total</topic>
            <topic>/diagnostics</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

    <!-- `excavator-payload replay`: publishes the sensor topics and /clock, which is what a forger
         would do. For a bench or a test rig only: make_keystore makes this enclave only when
         asked (with-replay option); a machine's keystore leaves it out. -->
    <enclave path="/excavator_payload/replay">
      <profiles>
        <profile ns="/" node="excavator_payload_replay">
          <topics publish="ALLOW">
            <topic>excavator/imu/cabin</topic>
            <topic>excavator/imu/boom</topic>
            <topic>excavator/imu/stick</topic>
            <topic>excavator/imu/bucket</topic>
            <topic>excavator/hydraulics/pressures</topic>
            <topic>/clock</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/diagnostics</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>

  </enclaves>
</policy>
