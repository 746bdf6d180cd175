"""Real PX4 (its SITL build) on our physics core, behind the same MAVLink UDP port as the imitation.

:class:`~flightops.sim.px4_firmware.bridge.FirmwarePx4` is ``flightops sim px4 --firmware BUILD``: PX4's
own estimator, controllers, commander and failsafes flying a Table I vehicle of ours through PX4's
external-simulator interface (HIL_SENSOR, HIL_GPS, HIL_ACTUATOR_CONTROLS over TCP 4560), as jMAVSim and
Gazebo do. :mod:`.sensors` makes the sensor readings, :mod:`.ground_link` carries the ground station's
link with the fault plan on it, :mod:`.process` finds and runs the build.
"""
