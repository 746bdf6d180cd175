"""The real Crazyflie firmware (its SITL build) on our physics core, behind cflib's UDP link.

:class:`~flightops.sim.crazyflie_firmware.bridge.FirmwareCrazyflie` is ``flightops sim crazyflie
--firmware PATH``: a lighter CrazySim (no Gazebo) that stock cflib connects to exactly as to the
imitation of :mod:`flightops.sim.crazyflie`, and the tests' second reference for the Crazyflie link.
:mod:`.wire` is the firmware's simulator socket as its source defines it; :mod:`.process` finds and
runs the binary.
"""
